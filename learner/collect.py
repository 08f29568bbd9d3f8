"""The learner's side of `lanebus collect`: count and check what the actors record, hold them to the budget.

A :class:`CollectTrainer` takes the place of a rollout algorithm's trainer in the learner role: it
never updates and has no network, its credit admits exactly the step budget (so the actors stop
there), and at the budget the learner announces FINISHED without a checkpoint. Everything the
learner counts per actor (``ingest/rollouts/<id>``) is what the launcher checks the archive
against, as in a training run.
"""

from __future__ import annotations

__all__ = ["CollectTrainer"]


class CollectTrainer:
    algo = "collect"
    version = 0
    updates = 0
    network = None  # nothing is learned: no weights to broadcast, select or checkpoint

    @classmethod
    def from_run(cls, cfg, obs_shape, n_actions: int) -> "CollectTrainer":
        return cls(cfg.steps)

    def __init__(self, budget: int):
        self.budget, self.inserted = budget, 0

    def observe(self, msg, arrays) -> None:
        self.inserted += len(arrays["actions"])

    def refill(self, msg, arrays) -> None:
        """Nothing to refill: collecting keeps no replay."""

    def train(self, max_updates: int = 64) -> int:
        return 0

    def insert_limit(self) -> int:
        return self.budget

    def state_dict(self) -> dict:
        return {}

    def save_state(self, state) -> None:
        state.meta["trainer"] = {"inserted": self.inserted}

    def load_state(self, state) -> None:
        self.inserted = int(state.meta["trainer"]["inserted"])

    def metrics(self) -> dict[str, float]:
        return {"collect/steps": float(self.inserted)}
