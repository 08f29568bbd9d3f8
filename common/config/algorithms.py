"""Every learning algorithm of lanebus, one entry each: the only place that knows them all.

An entry says which config section holds its hyperparameters, how its actors act,
how long a rollout piece is and what a policy version counts. ``--algo``'s choices
and help are made from it. Its update logic is the learner's business: the table of
trainers in learner/trainers.py has one entry per name here (a test holds them equal).

    >>> ALGORITHMS["dqn"].section, ALGORITHMS["es"].search
    ('dqn', True)
    >>> from lanebus.common.config import RunConfig
    >>> hidden_sizes(RunConfig(algo="ppo"))
    (256, 256)

Adding an algorithm: its config dataclass in common/config/learning.py, one entry
here, and its trainer (or search rule) in learner/trainers.py's table.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Algorithm", "ALGORITHMS", "algorithm", "hidden_sizes", "unroll", "algo_help"]


@dataclass(frozen=True)
class Algorithm:
    name: str
    summary: str        # one line for --help
    section: str        # the RunConfig field that holds its hyperparameters (and `hidden`)
    acting: str         # the actors' policy: 'epsilon-greedy' Q, 'softmax' sample, 'argmax' of logits
    version: str        # what one policy version counts
    unroll_from: str    # 'section.field' of the rollout piece length ('' : no rollouts)
    scores_center: bool = False  # search: each generation also scores the incumbent theta

    @property
    def search(self) -> bool:
        """Gradient-free: generations of seeds and scores cross the bus, not rollouts."""
        return not self.unroll_from


ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (
    Algorithm("dqn", "DQN: replay, a target network, mini-batch SGD on the TD loss", "dqn", "epsilon-greedy",
              "+1 every dqn.weights_every SGD updates", "dqn.unroll"),
    Algorithm("reinforce", "REINFORCE with a value baseline", "reinforce", "softmax",
              "+1 per policy update (reinforce.episodes_per_update episodes)", "onpolicy.unroll"),
    Algorithm("ppo", "PPO: clipped surrogate, GAE", "ppo", "softmax",
              "+1 per batch of ppo.steps_per_update transitions (ppo.epochs passes)", "onpolicy.unroll"),
    Algorithm("hillclimb", "hill-climbing: keep the best perturbation if it beats the incumbent", "search",
              "argmax", "the generation number", "", scores_center=True),
    Algorithm("es", "evolution strategies (Salimans et al. 2017), antithetic, centered ranks", "search", "argmax",
              "the generation number", ""),
)}


def algorithm(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"algo={name!r} is not valid; choose one of {list(ALGORITHMS)}") from None


def _field(cfg, dotted: str):
    section, name = dotted.split(".")
    return getattr(getattr(cfg, section), name)


def hidden_sizes(cfg) -> tuple[int, ...]:
    """The hidden sizes of ``cfg.algo``'s acting network."""
    return getattr(cfg, algorithm(cfg.algo).section).hidden


def unroll(cfg) -> int:
    """Transitions per rollout message of ``cfg.algo`` (0: whole episodes)."""
    alg = algorithm(cfg.algo)
    if alg.search:
        raise ValueError(f"algo={cfg.algo!r} sends no rollouts")
    return int(_field(cfg, alg.unroll_from))


def algo_help() -> str:
    return "learning algorithm: " + "; ".join(f"'{a.name}' {a.summary} (policy version: {a.version})"
                                              for a in ALGORITHMS.values())

