"""The learned model as the OSCAR controller sees it: batched M(q), c(q, qd), g(q).

The controller's `DynamicsSource` protocol has no latent argument, so this adapter holds the
extrinsics latent z of the current policy step: the env calls `condition(window)` with the
state-action history before asking for torques; z = encoder(window) is computed once, and H, c
and g are evaluated in one pass (`DynamicsModel.dynamics`) at the first query and served to
the following ones until the next `condition`. (H and g depend on q only; c is recomputed if it
is asked for after a query without qd.) Everything runs under no_grad in the model's precision
and is returned in the caller's.
"""

from __future__ import annotations

import torch

from oscar.dynamics.extrinsics import check_history_length
from oscar.dynamics.model import DynamicsModel, DynamicsTerms


class ConditionedDynamics:
    """A learned `DynamicsModel` presented as the controller's `DynamicsSource`."""

    def __init__(self, model: DynamicsModel, history_length: int | None = None):
        """Args:
        model: the learned model.
        history_length: T of the windows `condition` will be given; checked against the
          model's encoder here, at construction (None: not checked).
        """
        if history_length is not None:
            check_history_length(model.encoder, history_length, "the env")
        self.model = model
        self._z: torch.Tensor | None = None
        self._terms: DynamicsTerms | None = None
        self._with_velocity = False

    def condition(self, window: torch.Tensor | None) -> None:
        """Start a policy step: the history window (N, T, 28) before it (unused without
        extrinsics). Clears the cached terms."""
        self._terms, self._with_velocity = None, False
        self._z = None
        if window is not None and self.model.uses_extrinsics:
            with torch.no_grad():
                self._z = self.model.encode(window.to(self.model.dtype))

    def _at(self, q: torch.Tensor, qd: torch.Tensor | None) -> DynamicsTerms:
        if self._terms is None or (qd is not None and not self._with_velocity):
            dt = self.model.dtype
            vel = torch.zeros_like(q) if qd is None else qd
            with torch.no_grad():
                self._terms = self.model.dynamics(q.to(dt), vel.to(dt), self._z)
            self._with_velocity = qd is not None
        return self._terms

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7, 7) kg m^2."""
        return self._at(q, None).H.to(q.dtype)

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m."""
        return self._at(q, qd).c.to(q.dtype)

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m."""
        return self._at(q, None).g.to(q.dtype)
