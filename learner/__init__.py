"""lanebus.learner: the process that turns experience into weights and broadcasts them.

    role          Learner: ingest -> trainer -> versioned weights, credits, metrics, checkpoint
    trainers      the Trainer interface and the table of every algorithm's trainer
    ingest        every Rollout checked, sequence numbers tracked, then queued
    catch_up      a resumed learner reads what it missed from the archive
    resume        the resume state: everything a learner needs to come back, in one safetensors file
    selection     checkpoint selection by periodic greedy evaluation
    collect       the `lanebus collect` trainer: counts and checks, never updates
    dqn/          DQN: its trainer, TD loss and gradient, replay buffers, optimizer, offline DQN/CQL
    policy_gradient/  REINFORCE and PPO: returns, advantages, staleness
    search/       hill-climbing and ES: the search learner role, its update rules, the fitness inbox

Built on ``lanebus.common`` only; never imports ``lanebus.actors``.
"""
