"""lanebus ground floor: schema, key expressions, bus wiring, envs, networks, configs, archives.

Nothing here imports from ``actors``, ``learner`` or ``deploy``.
"""
