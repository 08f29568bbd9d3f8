"""MCAP archives of the bus: every message of a run, readable again.

    mcap_file    ArchiveWriter and the readers: one .mcap file, schemas registered, streamed
    pieces       a run's archive in pieces, their index, and reading them back as one
    run_folder   the run folder's layout, in one place
"""
