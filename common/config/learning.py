"""The hyperparameters of each learning algorithm: DQN, REINFORCE, PPO, their on-policy rules, policy search."""

from __future__ import annotations

from dataclasses import dataclass

from lanebus.common.config.options import check_ranges, option

__all__ = ["DQNConfig", "OnPolicyConfig", "ReinforceConfig", "PPOConfig", "SearchConfig"]


@dataclass(frozen=True)
class DQNConfig:
    """DQN's hyperparameters (``--dqn.*``; docs/algorithms.md).

    >>> DQNConfig(double=True, n_step=3, hidden=(128, 128)).n_step
    3
    """
    hidden: tuple[int, ...] = option((256, 256), "hidden layer sizes of the Q-network MLP", at_least=1)
    lr: float = option(5e-4, "Adam learning rate", above=0)
    lr_end_fraction: float = option(1.0, "the learning rate decays linearly to lr*this at the end of the budget "
                                         "(1: constant)", at_least=0, at_most=1)
    gamma: float = option(0.8, "discount factor", at_least=0, at_most=1)
    batch_size: int = option(32, "mini-batch size of each SGD update", at_least=1)
    buffer_size: int = option(15000, "replay buffer capacity, in transitions", at_least=1)
    learning_starts: int = option(200, "transitions in the buffer before the first update", at_least=0)
    updates_per_step: float = option(1.0, "SGD updates per env step inserted (the samples-per-insert knob)", above=0)
    target_update_interval: int = option(50, "updates between target-network refreshes (tau=1: hard copy)", at_least=1)
    tau: float = option(1.0, "target refresh: theta_old <- tau*theta + (1-tau)*theta_old", above=0, at_most=1)
    n_step: int = option(1, "n-step returns: each target sums up to n rewards of its piece and bootstraps "
                            "from gamma^k * Q(x_{t+k}) (1: the seed's one-step target)", at_least=1)
    double: bool = option(False, "Double DQN: the online net picks a', the target net scores it")
    dueling: bool = option(False, "dueling Q-network: the last hidden layer feeds a value head V(x) and an "
                                  "advantage head A(x,a), Q = V + A - mean_a A")
    loss: str = option("huber", "TD loss", choices=("huber", "mse"))
    prioritized: bool = option(False, "prioritized replay (Schaul et al. 2016, proportional): draw transition i "
                                      "with probability ~ (|TD error_i| + 0.001)^priority_alpha, weighted by "
                                      "(N P(i))^-beta to undo the bias (false: uniform replay)")
    priority_alpha: float = option(0.6, "prioritized: how strongly priorities shape sampling (0: uniform)",
                                   at_least=0, at_most=1)
    priority_beta: float = option(0.4, "prioritized: the importance-weight exponent at the start; it anneals "
                                       "linearly to 1 at the end of the budget", at_least=0, at_most=1)
    max_grad_norm: float = option(10.0, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    exploration: str = option("auto", "epsilon schedule of the actors: 'decay' = every actor decays linearly "
                              "from epsilon_start to epsilon_final over exploration_fraction of its share of the "
                              "budget; 'apex' = Ape-X's fixed eps_i = apex_epsilon^(1 + apex_alpha*i/(N-1)); "
                              "'auto' = decay below apex_min_actors actors, else apex",
                              choices=("auto", "decay", "apex"))
    epsilon_start: float = option(1.0, "'decay': initial exploration epsilon", at_least=0, at_most=1)
    epsilon_final: float = option(0.05, "'decay': final exploration epsilon", at_least=0, at_most=1)
    exploration_fraction: float = option(0.1, "'decay': fraction of the budget over which epsilon decays", above=0, at_most=1)
    apex_epsilon: float = option(0.4, "'apex': base epsilon, eps_i = eps^(1 + alpha*i/(N-1))", at_least=0, at_most=1)
    apex_alpha: float = option(7.0, "'apex': alpha", at_least=0)
    apex_min_actors: int = option(8, "'auto': this many actors or more use the Ape-X spread", at_least=1)
    unroll: int = option(8, "transitions per rollout message (short pieces: low latency)", at_least=1)
    weights_every: int = option(50, "publish weights every this many updates", at_least=1)
    credit_slack: int = option(1000, "env steps actors may run ahead of the update ratio before they wait", at_least=0)

    def __post_init__(self):
        check_ranges(self, "dqn.")


@dataclass(frozen=True)
class OnPolicyConfig:
    """What REINFORCE and PPO share: data freshness and the acting side."""

    max_lag: int = option(0, "data more than this many policy versions behind the learner is stale", at_least=0)
    stale: str = option("correct", "stale data (judged when a piece arrives and again when REINFORCE uses an "
                        "episode that waited): 'drop' it and count it; 'correct' keep it, and REINFORCE weights "
                        "its steps by truncated importance ratios (V-trace style); PPO always takes its clipped "
                        "ratio against the behaviour log-probabilities, which is its correction, so for PPO "
                        "'correct' means keep", choices=("drop", "correct"))
    rho_clip: float = option(1.0, "REINFORCE, 'correct': importance ratios pi/mu are truncated at this value "
                                  "(PPO clips its ratio at ppo.clip instead)", above=0)
    unroll: int = option(0, "transitions per rollout message (0: whole episodes)", at_least=0)

    def __post_init__(self):
        check_ranges(self, "onpolicy.")


@dataclass(frozen=True)
class ReinforceConfig:
    """REINFORCE's hyperparameters (``--reinforce.*``; docs/algorithms.md).

    >>> ReinforceConfig(lr=1e-3).lr
    0.001
    """
    hidden: tuple[int, ...] = option((64, 64), "hidden layer sizes of the policy (and value) MLP", at_least=1)
    lr: float = option(1e-3, "Adam learning rate of the policy", above=0)
    value_lr: float = option(1e-3, "Adam learning rate of the value baseline", above=0)
    gamma: float = option(0.9, "discount factor of the return-to-go (lane switching: 40-step episodes)", at_least=0, at_most=1)
    baseline: str = option("value", "what is subtracted from the return-to-go",
                           choices=("value", "mean", "none"))
    entropy_coef: float = option(0.0, "entropy bonus weight", at_least=0)
    episodes_per_update: int = option(8, "N trajectories per policy update (each update bumps the version)", at_least=1)
    value_epochs: int = option(4, "value-network passes over each batch", at_least=0)
    max_grad_norm: float = option(1.0, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    normalize_advantages: bool = option(True, "scale advantages to unit variance per batch")

    def __post_init__(self):
        check_ranges(self, "reinforce.")


@dataclass(frozen=True)
class PPOConfig:
    """PPO's hyperparameters (``--ppo.*``; docs/algorithms.md).

    >>> PPOConfig(epochs=4).epochs
    4
    """
    # highway-env's published PPO recipe: MLP 256-256, lr 5e-4, gamma 0.8, batch 64, 10 epochs
    hidden: tuple[int, ...] = option((256, 256), "hidden layer sizes of the policy and value MLPs", at_least=1)
    lr: float = option(5e-4, "Adam learning rate (policy and value)", above=0)
    gamma: float = option(0.8, "discount factor (lane switching: 40-step episodes)", at_least=0, at_most=1)
    gae_lambda: float = option(0.95, "GAE lambda", at_least=0, at_most=1)
    clip: float = option(0.2, "clipped surrogate: ratio kept in [1-clip, 1+clip]", above=0)
    epochs: int = option(10, "passes over each batch", at_least=1)
    minibatch_size: int = option(64, "transitions per SGD mini-batch", at_least=1)
    steps_per_update: int = option(512, "transitions per batch (whole pieces; each update bumps the version)", at_least=1)
    value_coef: float = option(0.5, "value loss weight", at_least=0)
    entropy_coef: float = option(0.0, "entropy bonus weight", at_least=0)
    max_grad_norm: float = option(0.5, "clip the gradient's global norm to this (0: no clipping)", at_least=0)
    lr_end_fraction: float = option(1.0, "the learning rate decays linearly, once per update, to lr*this at the "
                                         "end of the budget (0..1; 1: constant, 0: annealed to zero)",
                                    at_least=0, at_most=1)
    orthogonal_init: bool = option(False, "orthogonal weights, zero biases: hidden layers gain sqrt(2), the value "
                                          "head 1, the policy head ppo.policy-head-gain (false: torch's default)")
    policy_head_gain: float = option(0.01, "orthogonal_init: gain of the policy's last layer (> 0, e.g. 0.01: "
                                           "near-uniform initial policy; 1: as large as the hidden layers)",
                                     above=0, at_most=10)

    def __post_init__(self):
        check_ranges(self, "ppo.")


@dataclass(frozen=True)
class SearchConfig:
    """Gradient-free policy search: hill-climbing and evolution strategies (``--search.*``).

    >>> SearchConfig(population=16).population
    16
    """

    hidden: tuple[int, ...] = option((16,), "hidden layer sizes of the policy MLP", at_least=1)
    sigma: float = option(0.1, "perturbation scale: candidates are theta +- sigma * eps", above=0)
    lr: float = option(0.05, "ES step size alpha: theta += alpha/(n*sigma) * sum_k w_k eps_k", above=0)
    population: int = option(16, "perturbations per generation (ES: each evaluated at +eps and -eps)", at_least=1)
    episodes_per_candidate: int = option(1, "episodes averaged into each candidate's score", at_least=1)
    weight_decay: float = option(0.0, "ES: theta shrinks by lr*weight_decay*theta per generation", at_least=0)
    antithetic: bool = option(True, "evaluate every perturbation at +eps and -eps (mirrored sampling)")
    generation_timeout: float = option(120.0, "seconds the learner waits for a generation's missing scores "
                                              "before it moves on without them (and logs who was missing)", above=0)

    def __post_init__(self):
        check_ranges(self, "search.")

