"""Judging a policy: fixed seeds, every reference beside it, and a video of it driving.

    evaluate   the greedy policy and the references played on the same seeds (paired comparison)
    table      the evaluation table: marks, each policy's share of the way to the planner, comparisons
    expert     the rule-based lane-switching expert (gap acceptance over the cruise control)
    rules      hand-written lane-switching rules that leave safety to the env's guard
    planner    a lookahead planner on copies of the true simulator: the ceiling
    reference_store  the references' episodes kept per task and seed, and those shipped for the default task
    intervals  bootstrap confidence intervals and the IQM over training seeds (bench/learning.py)
    video      one episode rendered into an animated GIF
"""
