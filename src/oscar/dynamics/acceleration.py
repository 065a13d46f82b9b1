"""Joint-acceleration estimate used as the dynamics model's training target.

The simulator gives q and qd at the policy rate (dt = 20 ms); the acceleration over the last
interval is estimated by an exponentially smoothed finite difference (the original's, with
smoothing 1/2):

    a_t = (qd_t - qd_{t-1}) / dt                  finite difference, the interval's mean qdd
    qdd_t = alpha a_t + (1 - alpha) qdd_{t-1}     EMA, alpha = `smoothing`

Batched over envs, with resets: after `reset(env_ids, qd)` those envs difference against the
new qd, and their first estimate is the first difference itself (the filter state starts there,
not at zero, so there is no start-up bias). `steps` counts updates since each env's reset, so a
learner can mask the first samples after a reset (the original did not).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import torch


class AccelerationEstimator:
    """EMA-filtered finite difference of qd, (N, n), with per-env reset."""

    checkpoint_state: ClassVar[tuple[str, ...]] = (
        "dt",
        "alpha",
        "num_envs",
        "num_joints",
        "_prev",
        "_est",
        "steps",
    )
    """The attributes a checkpoint holds (`oscar.tasks.checkpoint`): the previous velocity, the
    estimate and the steps since each reset, and the settings."""

    def __init__(
        self,
        num_envs: int,
        num_joints: int = 7,
        dt: float = 0.02,
        smoothing: float = 0.5,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ):
        """
        Args:
          num_envs: N.
          num_joints: n.
          dt: s between updates (the policy step: 4 x 5 ms by default).
          smoothing: alpha in (0, 1], the weight of the new difference (1: no filtering).
        """
        if not 0.0 < smoothing <= 1.0:
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.dt, self.alpha = dt, smoothing
        self.num_envs, self.num_joints = num_envs, num_joints
        self._prev = torch.zeros(num_envs, num_joints, dtype=dtype, device=device)
        self._est = torch.zeros_like(self._prev)
        self.steps = torch.full((num_envs,), -1, dtype=torch.long, device=device)
        """(N,) updates since each env's reset; -1 while it has no previous qd."""

    @property
    def estimate(self) -> torch.Tensor:
        """(N, n) rad/s^2 the current estimate (a view)."""
        return self._est

    def reset(self, env_ids: torch.Tensor | Sequence[int] | None, qd: torch.Tensor | None = None):
        """Restart env_ids (all if None): difference against qd (n_ids, n) from the next update
        on, or, if qd is None, take the next update's qd as the starting point."""
        ids = (
            torch.arange(self.num_envs, device=self._prev.device)
            if env_ids is None
            else torch.as_tensor(env_ids, dtype=torch.long, device=self._prev.device)
        )
        self._est[ids] = 0.0
        if qd is None:
            self.steps[ids] = -1
        else:
            if tuple(qd.shape) != (ids.numel(), self.num_joints):
                raise ValueError(
                    f"qd must have shape ({ids.numel()}, {self.num_joints}), got {tuple(qd.shape)}"
                )
            self._prev[ids] = qd.to(self._prev.dtype)
            self.steps[ids] = 0

    def update(self, qd: torch.Tensor) -> torch.Tensor:
        """Take the new qd (N, n) rad/s and return the new estimate (N, n) rad/s^2 (a copy)."""
        if tuple(qd.shape) != (self.num_envs, self.num_joints):
            raise ValueError(
                f"qd must have shape ({self.num_envs}, {self.num_joints}), got {tuple(qd.shape)}"
            )
        qd = qd.to(self._prev.dtype)
        fresh = (self.steps < 0).unsqueeze(-1)
        prev = torch.where(fresh, qd, self._prev)
        diff = (qd - prev) / self.dt
        first = (self.steps <= 0).unsqueeze(-1)  # the first difference seeds the filter
        est = torch.where(first, diff, self.alpha * diff + (1.0 - self.alpha) * self._est)
        self._est = torch.where(fresh, torch.zeros_like(est), est)
        self._prev = qd.clone()
        self.steps = self.steps + 1
        return self._est.clone()
