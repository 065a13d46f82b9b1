"""Latent extrinsics: an MLP encoder over a state-action history window, and the window buffer.

Per time step the history holds [cos q, sin q, qd, tau / tau_max] (4n values): the state at
which a torque was applied and that torque (N m) divided by the torque limits. At policy step t
the window holds steps t-T .. t-1 (oldest first), never the current state q_t; the encoder maps
the window, flattened time-major (T * 4n = 700 for the Panda and T = 25), to a latent z (8). The
dynamics model treats z as independent of the current q (dz/dq = 0, paper III-A), which is
consistent with the window holding only past states.

Normalization by tau_max happens once, on a new tensor, when a step is pushed (the original
divided a shared minibatch view in place, so later mini-epochs saw the torque divided by
tau_max^2, tau_max^3, ...).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from torch import nn

DEFAULT_HISTORY_LENGTH = 25
"""T, past steps in the history window (the original's 25): the one default of the env's
window (`EnvConfig.history_length`), the buffer and the encoder. The env and the model it feeds
must agree (checked where they meet: `ConditionedDynamics`, `OscarPPO`)."""


@dataclass
class ExtrinsicsConfig:
    """The extrinsics encoder (defaults: the original's task-phase configuration)."""

    history_length: int = DEFAULT_HISTORY_LENGTH
    """T, number of past steps in the window (original 25)."""
    hidden: tuple[int, ...] = field(default=(512, 256, 128))
    """Hidden layer widths of the MLP (original 700 -> 512 -> 256 -> 128 -> latent)."""
    latent_dim: int = 8
    """Size of the latent z (original 8)."""
    gain_hidden: float = 1.41
    """Xavier-normal gain of the hidden layers (original 1.41)."""
    bias_init: float = 1e-4
    """Constant initial bias (original 1e-4)."""

    def validate(self) -> None:
        if self.history_length < 1:
            raise ValueError(f"history_length must be >= 1, got {self.history_length}")
        if self.latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must be non-empty positive widths, got {self.hidden}")


def history_features(q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor, tau_max: torch.Tensor):
    """One history step [cos q, sin q, qd, tau / tau_max], (N, 4n), as a new tensor."""
    return torch.cat((torch.cos(q), torch.sin(q), qd, tau / tau_max), dim=-1)


class ExtrinsicsEncoder(nn.Module):
    """Flat MLP: window (B, T, 4n) -> z (B, latent_dim); ReLU hidden layers, linear output."""

    def __init__(self, num_joints: int = 7, config: ExtrinsicsConfig | None = None):
        super().__init__()
        cfg = config or ExtrinsicsConfig()
        cfg.validate()
        self.config = cfg
        self.step_dim = 4 * num_joints
        self.input_dim = cfg.history_length * self.step_dim
        sizes = (self.input_dim, *cfg.hidden)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            linear = nn.Linear(a, b)
            nn.init.xavier_normal_(linear.weight, gain=cfg.gain_hidden)
            nn.init.constant_(linear.bias, cfg.bias_init)
            layers += [linear, nn.ReLU()]
        out = nn.Linear(sizes[-1], cfg.latent_dim)
        nn.init.xavier_normal_(out.weight, gain=1.0)
        nn.init.constant_(out.bias, cfg.bias_init)
        self.net = nn.Sequential(*layers, out)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """(B, T, 4n) history window -> (B, latent_dim) latent."""
        expected = (self.config.history_length, self.step_dim)
        if window.ndim != 3 or tuple(window.shape[1:]) != expected:
            raise ValueError(
                f"history window must have shape (B, {expected[0]}, {expected[1]}), "
                f"got {tuple(window.shape)}"
            )
        return self.net(window.flatten(1))


def check_history_length(encoder: ExtrinsicsEncoder | None, history_length: int, where: str):
    """Raise a ValueError naming both lengths unless `encoder` (None: a model without
    extrinsics, which reads no window) reads windows of `history_length` steps, the length
    `where` records."""
    if encoder is not None and encoder.config.history_length != history_length:
        raise ValueError(
            f"{where} records history windows of {history_length} steps, but the dynamics "
            f"model's extrinsics encoder reads {encoder.config.history_length} "
            "(DynamicsModelConfig.extrinsics.history_length): they must be equal"
        )


class HistoryBuffer:
    """Per-env window of the last T steps of [cos q, sin q, qd, tau / tau_max].

    Call `push(q, qd, tau)` once per policy step with the state at which tau was applied and
    tau itself (N m); then `window` holds steps t-T .. t-1, oldest first, zeros before the first
    push and after a reset. `reset(env_ids)` clears those envs' windows and leaves the others
    untouched. Storage is a doubled ring buffer, so `window` is a zero-copy view (clone it to
    keep it past the next push).
    """

    checkpoint_state: ClassVar[tuple[str, ...]] = (
        "tau_max",
        "num_envs",
        "length",
        "num_joints",
        "_buf",
        "_head",
    )
    """The attributes a checkpoint holds (`oscar.tasks.checkpoint`): the window's ring buffer
    and its head, and its sizes."""

    def __init__(
        self,
        num_envs: int,
        length: int = DEFAULT_HISTORY_LENGTH,
        torque_limit: Sequence[float] | np.ndarray | torch.Tensor | None = None,
        num_joints: int = 7,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ):
        if num_envs < 1 or length < 1:
            raise ValueError(f"need num_envs >= 1 and length >= 1, got {num_envs}, {length}")
        if torque_limit is None:
            from oscar.robot.panda import TORQUE_LIMIT

            torque_limit = TORQUE_LIMIT
        self.tau_max = torch.as_tensor(np.asarray(torque_limit), dtype=dtype, device=device)
        if self.tau_max.shape != (num_joints,) or (self.tau_max <= 0).any():
            raise ValueError(
                f"torque_limit must be ({num_joints},) positive, got {tuple(self.tau_max.shape)}"
            )
        self.num_envs, self.length, self.num_joints = num_envs, length, num_joints
        self._buf = torch.zeros(num_envs, 2 * length, 4 * num_joints, dtype=dtype, device=device)
        self._head = 0  # the next write goes to slots head and head + T

    @property
    def window(self) -> torch.Tensor:
        """(N, T, 4n) steps t-T .. t-1, oldest first (a view)."""
        return self._buf[:, self._head : self._head + self.length]

    def push(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> None:
        """Append one step for all envs: q, qd (N, n) and the torque applied there (N, n)."""
        shape = (self.num_envs, self.num_joints)
        for name, t in (("q", q), ("qd", qd), ("tau", tau)):
            if tuple(t.shape) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {tuple(t.shape)}")
        step = history_features(q, qd, tau, self.tau_max).to(self._buf.dtype)
        self._buf[:, self._head] = step
        self._buf[:, self._head + self.length] = step
        self._head = (self._head + 1) % self.length

    def reset(self, env_ids: torch.Tensor | Sequence[int] | None = None) -> None:
        """Zero the windows of env_ids (all envs if None)."""
        if env_ids is None:
            self._buf.zero_()
            return
        ids = torch.as_tensor(env_ids, dtype=torch.long, device=self._buf.device)
        if ids.numel() and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise IndexError(f"env ids must be in [0, {self.num_envs}), got {ids.tolist()}")
        self._buf[ids] = 0.0
