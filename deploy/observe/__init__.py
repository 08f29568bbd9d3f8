"""Watching a run, live or afterwards; every tool here only listens.

    monitor             the monitor's model, in one import: a run as its bus messages show it
    monitor_model       RunView and Process: what the monitor knows of one run and of each role in it
    monitor_state       MonitorState: every run heard, fed sample by sample, and which one is shown
    monitor_decode      what each kind of message changes in the run it belongs to
    monitor_feed        the monitor's options and its bus session (MonitorConfig, MonitorFeed)
    monitor_frame       one frame of the dashboard: the header and the tables
    monitor_chart       the dashboard's text plot of return against env steps
    monitor_view        `lanebus monitor`: the terminal dashboard's flags and live loop
    plot                `lanebus plot`: learning curves from archives
    inspect_archive     `lanebus inspect`: what an archive holds, at a glance
    foxglove_bridge     `lanebus foxglove`: a live run in Foxglove
    tensorboard_export  `lanebus tensorboard`: event files from archives or a live run
    tensorboard_events  a run's event file: its steps, tags, the evaluation and config as text
"""
