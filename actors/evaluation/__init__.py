"""Judging a policy: fixed seeds, every reference beside it, and a video of it driving.

    evaluate   the evaluation table: the greedy policy and the references on the same seeds, paired
    expert     the rule-based lane-switching expert (gap acceptance over the cruise control)
    rules      hand-written lane-switching rules that leave safety to the env's guard
    planner    a lookahead planner on copies of the true simulator: the ceiling (bench/planner_room.py)
    reference_store  the references' results kept by key, and those shipped for the default task
    video      one episode rendered into an animated GIF
"""
