"""PPO with online dynamics learning: rsl_rl's PPO plus one dynamics-model step per minibatch.

The original OSCAR trains its DeLaN beside the policy on the same rollouts: after each PPO
minibatch step, one step of the dynamics learner (its own Adam) on that minibatch's samples.
Here the env's `dynamics` observation group rides along in rsl_rl's rollout storage with every
transition, so `OscarPPO.update` runs PPO's own update unchanged and interleaves
`update_dynamics(batch)` after each of its minibatches (by wrapping the storage's minibatch
generator: control returns to the wrapper exactly when PPO asks for the next minibatch). The
dynamics model and its optimizer are in every checkpoint.

The rollouts use the same model object (through the env's oscar controller) under no-grad.
Without a learner (the baselines, or a frozen model) this is plain PPO.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import torch
from rsl_rl.algorithms import PPO

from oscar.dynamics.learner import DynamicsLearner
from oscar.tasks.base import split_dynamics


class OscarPPO(PPO):
    """rsl_rl PPO that also trains a dynamics model on every minibatch."""

    dynamics_learner: DynamicsLearner | None = None
    """Set by `construct_algorithm` from the env (`env.dynamics_learner`), or None."""
    history_length: int = 25
    """Steps in the dynamics group's history window."""

    @staticmethod
    def construct_algorithm(obs, env, cfg: dict, device: str) -> OscarPPO:
        alg = PPO.construct_algorithm(obs, env, cfg, device)
        alg.dynamics_learner = getattr(env, "dynamics_learner", None)
        alg.history_length = env.cfg.history_length
        return alg

    def update(self) -> dict[str, float]:
        if self.dynamics_learner is None:
            return super().update()
        totals: dict[str, float] = {}
        count = [0]
        generator = self.storage.mini_batch_generator

        def with_dynamics(*args: Any, **kwargs: Any) -> Iterator[Any]:
            for batch in generator(*args, **kwargs):
                yield batch
                # PPO has stepped on this minibatch: now the dynamics model does
                for key, value in self.update_dynamics(batch.observations["dynamics"]).items():
                    totals[key] = totals.get(key, 0.0) + value
                count[0] += 1

        self.storage.mini_batch_generator = with_dynamics  # type: ignore[method-assign]
        try:
            losses = super().update()
        finally:
            del self.storage.mini_batch_generator  # back to the class's method
        losses.update({f"dynamics_{k}": v / max(count[0], 1) for k, v in totals.items()})
        return losses

    def update_dynamics(self, flat: torch.Tensor) -> dict[str, float]:
        """One dynamics-learner step on a minibatch's flat `dynamics` observations (B, D)."""
        assert self.dynamics_learner is not None
        with torch.inference_mode(False), torch.enable_grad():
            batch = split_dynamics(flat.clone(), self.history_length)
            return self.dynamics_learner.update(batch)

    def save(self) -> dict:
        saved = super().save()
        if self.dynamics_learner is not None:
            saved["dynamics_learner"] = self.dynamics_learner.state_dict()
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        iteration = super().load(loaded_dict, load_cfg, strict)
        learner_state = loaded_dict.get("dynamics_learner")
        if self.dynamics_learner is not None and learner_state is not None:
            if load_cfg is None or load_cfg.get("dynamics", True):
                self.dynamics_learner.load_state_dict(learner_state)
        return iteration
