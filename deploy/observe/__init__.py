"""Watching a run, live or afterwards; every tool here only listens.

    monitor          the monitor's model: a run as its bus messages show it
    monitor_view     `lanebus monitor`: the terminal dashboard
    plot             `lanebus plot`: learning curves from archives
    inspect_archive  `lanebus inspect`: what an archive holds, at a glance
    foxglove_bridge  `lanebus foxglove`: a live run in Foxglove
"""
