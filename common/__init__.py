"""lanebus.common, the ground floor: what every process of a run shares.

    config/     the typed run configs, their TOML and flag forms, and the algorithm registry
    envs/       the lane-switching simulator (highway-env, and its faster twin) and the env factory
    bus/        the bus and its protocol: Zenoh sessions, key expressions, the wire schema, access, credentials
    archive/    MCAP archives: writing, reading, pieces and the run folder
    networks    the MLPs that actors and learners share
    perturbation  seeded parameter perturbations for policy search
    threads     one thread per process for numpy's BLAS and torch

Nothing here imports from ``lanebus.actors``, ``lanebus.learner`` or ``lanebus.deploy``.
"""
