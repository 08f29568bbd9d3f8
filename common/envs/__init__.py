"""The lane-switching simulator and the env factory.

    factory         make_env: lanebus/LaneSwitch-v0 or any gymnasium id, registered with gymnasium
    lane_switch     the 3-lane highway whose ego car only chooses its lane (left, stay, right)
    lane_safety     whether a lane is clear enough to move into (the guard and the expert share it)
    fast_sim        highway-env's highway on the faster road, cars and observation below
    fast_road       highway-env's road and lanes with cheaper arithmetic, the same numbers
    fast_vehicles   highway-env's IDM/MOBIL car in cheaper Python, the same floats
    fast_observation  the Kinematics observation without pandas, bit for bit
"""
