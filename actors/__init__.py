"""lanebus.actors: processes that drive envs with the newest policy and say what happened.

    actor_role    what every actor role shares: when it stops, its env, how it asks for weights
    rollout/      the rollout actor: its loop, behaviour policies, exploration, and the role on the bus
    search        the policy-search actor: rebuilds candidates from seeds and reports their scores
    collect       the `lanebus collect` actor: a fixed policy drives only so the run is recorded
    evaluation/   evaluation over fixed seeds, the rule-based expert, videos of a policy driving

Built on ``lanebus.common`` only; never imports ``lanebus.learner``.
"""
