"""Policy gradient: REINFORCE with a baseline and PPO.

    onpolicy    what both share: freshness of data (staleness rules), pieces joined into episodes
    returns     returns, advantages and importance ratios: pure functions of tensors
    reinforce   REINFORCE with a value baseline on whole episodes
    ppo         PPO: clipped surrogate, GAE, value loss, entropy bonus
"""
