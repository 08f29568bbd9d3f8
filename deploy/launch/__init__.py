"""Runs on hosts: `lanebus train` and what it stands on.

    launcher       train(): the run folder, the router, the coordinator, roles as processes, their supervision
    coordinator    the run's config and actor ids on the bus, for roles started by hand
    placement      which cores each process gets (--cores)
    router         `lanebus router`: a Zenoh router on its own
    zenoh_configs  the Zenoh config files of deploy/zenoh/, generated from common/bus/access.py
"""
