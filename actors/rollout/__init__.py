"""The rollout actor: an env stepped by a behaviour policy, cut into Rollout messages.

    loop          Actor: the loop, written once against small interfaces
    policies      behaviour policies (epsilon-greedy Q, softmax, argmax) and how they load weights
    exploration   epsilon schedules
    role          RolloutActor: the loop wired to the bus (weights in, credits, rollouts out)
"""
