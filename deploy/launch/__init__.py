"""Runs on hosts: `lanebus train` and what it stands on.

    launcher       train() and its steps: pre-flight, the router, the run folder, the coordinator, the ordered
                   start and stop, the abort path, the summary and evaluation
    processes      the role processes here: starting one (its credentials, Zenoh config file, cores), ending them
    supervision    what the launcher sees on the bus, waiting for roles, restarting crashed ones, the progress bar
    summary        summary.json and the lines printed at the end of a run
    coordinator    the run's config and actor ids on the bus, for roles started by hand
    placement      which cores each process gets (--cores)
    router         `lanebus router`: a Zenoh router on its own
    zenoh_configs  the Zenoh config files of deploy/zenoh/, generated from common/bus/access.py
"""
