"""What a run leaves behind and what can be done with it.

    recorder       the recorder role: every message of a run into its MCAP archive
    replay         `lanebus replay`: archived messages back onto the bus, at their recorded pace
    learn_offline  `lanebus learn --from`: offline DQN / CQL from archives, then the evaluation
"""
