"""DQN and its relatives, in one place.

    trainer        the TD losses, QNetworks (theta, theta_old, Adam) and DQNTrainer for the learner role
    td_grad        the TD loss's gradient written out by hand (no autograd on the hot path)
    flat_adam      Adam over one flat parameter buffer
    replay_buffer  uniform n-step experience replay
    prioritized    prioritized experience replay (proportional)
    offline        offline DQN and CQL from archived rollouts
"""
