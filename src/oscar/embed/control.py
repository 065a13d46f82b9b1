"""OSC and OSCAR toward a goal pose with given gains: the project's controllers without a policy.

In the tasks a policy sets the goal as a delta pose and (VICES) the gains once per step;
here the caller gives them directly, as absolute world-frame values, and gets the torques back.
The law is `oscar.controllers.osc.OSCController`'s, unchanged (its module docstring has it):
the goal and gains are written into the controller's `goal_pos`, `goal_quat`, `kp` and `kd`
and its `control` computes the torque. The variants differ only in where M, c and g come from:

    osc          the state's true M and gravity (MuJoCo's, from `PandaArm.state`: the arm and
                 whatever the scene welds to it), gravity compensation; with
                 `OSCConfig(gravity="links")` the bare links' gravity only, as the paper gives
                 its OSC baseline (read from `NominalDynamics`)
    osc_nominal  the bare Panda's nominal M and g (`oscar.dynamics.nominal.NominalDynamics`),
                 gravity compensation: what a user without a learned model has
    oscar        a dynamics model's M, c and g, bias compensation: the learned model of a released
                 OSCAR policy (`oscar.embed.released`), fed the caller's state-action history;
                 with `dynamics="true"`, MuJoCo's own (`TrueDynamics`), the exact reference
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from oscar.controllers.base import DynamicsSource, RobotState, TrueDynamics
from oscar.controllers.osc import OSCConfig, OSCController
from oscar.controllers.registry import default_config
from oscar.dynamics.conditioned import ConditionedDynamics
from oscar.dynamics.extrinsics import HistoryBuffer, check_history_length
from oscar.dynamics.model import DynamicsModel

POSE_CONTROLLERS = ("osc", "osc_nominal", "oscar")
"""The controllers a `PoseController` runs (the OSC family of `oscar.controllers.CONTROLLERS`;
osc_fixed is osc here, since the gains are given)."""

Gains = float | Sequence[float] | np.ndarray | torch.Tensor


class PoseController:
    """Batched OSC / OSCAR: goal pose and gains in, joint torques out (module docstring).

    Per control step: read the state (`PandaArm.state`), call `torques`, apply them for the
    control period (`PandaArm.apply_torques`, then `mj_step` as often as the period needs), and
    for oscar with a learned model push the step into the history buffer
    (`history.push(state.q, state.qd, tau)`).
    """

    def __init__(
        self,
        controller: str = "osc",
        num_envs: int = 1,
        dynamics: DynamicsModel | DynamicsSource | str | None = None,
        config: OSCConfig | None = None,
        rest_qpos: Sequence[float] | None = None,
    ):
        """Args:
        controller: one of `POSE_CONTROLLERS`.
        num_envs: N, the number of scenes it controls at once.
        dynamics: oscar's model: a learned `DynamicsModel` (`load_released_dynamics(...).model`),
          "true" for MuJoCo's own M, c and g (the reference), or any `DynamicsSource`; None
          for osc and osc_nominal.
        config: the OSC settings (null-space posture gains, singularity floor, torque limits;
          the gravity osc compensates; see `OSCConfig`); the controller's default if None.
          Its impedance, model, compensation, kp and damping ratio fields are the variant's
          and the call's.
        rest_qpos: (7,) rad the posture the null-space term pulls toward (default
          `config.rest_qpos`, the tasks' tool-down pose).

        Raises:
          ValueError: an unknown controller (the message lists the valid ones), oscar without
            a model, or a model given to osc / osc_nominal.
        """
        if controller not in POSE_CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; valid: {list(POSE_CONTROLLERS)}")
        if controller == "oscar" and dynamics is None:
            raise ValueError(
                "oscar needs its dynamics: a learned model "
                "(oscar.embed.load_released_dynamics(path).model) or 'true'"
            )
        if controller != "oscar" and dynamics is not None:
            raise ValueError(f"{controller} reads no dynamics model; only oscar does")
        if isinstance(dynamics, str) and dynamics != "true":
            raise ValueError(f"unknown dynamics {dynamics!r}; valid: a model, or 'true'")
        variant = default_config(controller)
        cfg = config or variant
        overrides: dict[str, Any] = {
            k: getattr(variant, k) for k in ("impedance", "model", "compensation")
        }
        if rest_qpos is not None:
            overrides["rest_qpos"] = tuple(float(x) for x in rest_qpos)
        cfg = dataclasses.replace(cfg, **overrides)
        self.name = controller
        self.num_envs = num_envs
        self.osc = OSCController(cfg, num_envs, name=controller)
        """The project's controller that evaluates the law."""
        self._learned: ConditionedDynamics | None = None
        self._true = isinstance(dynamics, str) and dynamics == "true"
        self._source: DynamicsSource | None = None
        if controller == "osc_nominal" or (controller == "osc" and cfg.gravity == "links"):
            from oscar.dynamics.nominal import NominalDynamics

            self._source = NominalDynamics(num_envs, nthread=1)
        elif isinstance(dynamics, DynamicsModel):
            self._learned = ConditionedDynamics(dynamics)
            self._source = self._learned
        elif not self._true:
            self._source = dynamics
        self.history_length = (
            dynamics.encoder.config.history_length
            if isinstance(dynamics, DynamicsModel) and dynamics.uses_extrinsics
            else None
        )
        """T of the history windows the learned model reads; None where it reads none."""

    def new_history(self) -> HistoryBuffer:
        """An empty `HistoryBuffer` of the length the learned model reads, for N envs."""
        return HistoryBuffer(self.num_envs, self.history_length or 1)

    def _gains(self, value: Gains, what: str) -> torch.Tensor:
        t = torch.as_tensor(np.asarray(value, dtype=np.float64))
        if t.ndim == 0 or t.shape == (6,):
            t = t.expand(self.num_envs, 6)
        if t.shape != (self.num_envs, 6):
            raise ValueError(
                f"{what} must be a scalar, (6,) or ({self.num_envs}, 6), got shape {tuple(t.shape)}"
            )
        if (t < 0).any():
            raise ValueError(f"{what} must be >= 0")
        return t.clone()

    def _pose(self, value: Any, size: int, what: str) -> torch.Tensor:
        t = torch.as_tensor(np.asarray(value, dtype=np.float64))
        if t.shape == (size,):
            t = t.expand(self.num_envs, size)
        if t.shape != (self.num_envs, size):
            raise ValueError(
                f"{what} must be ({size},) or ({self.num_envs}, {size}), got shape {tuple(t.shape)}"
            )
        return t.clone()

    def torques(
        self,
        state: RobotState,
        goal_pos: Any,
        goal_quat: Any,
        kp: Gains = 150.0,
        damping_ratio: Gains = 1.0,
        history: HistoryBuffer | torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(N, 7) N m joint torques toward the goal pose, clipped to the torque limits.

        Args:
          state: the arms' state (`PandaArm.state`), N envs.
          goal_pos: (3,) or (N, 3) m goal position of the end-effector frame, world frame.
          goal_quat: (4,) or (N, 4) goal orientation (w, x, y, z), world frame.
          kp: 1/s^2 stiffness per task axis [x y z rx ry rz]: a scalar, (6,) or (N, 6). The
            gains act on accelerations: with exact compensation the end effector's error obeys
            e'' = -kp e - kd e' on every axis, whatever the arm's inertia.
          damping_ratio: kd = 2 damping_ratio sqrt(kp) (1 = critical): a scalar, (6,) or (N, 6).
          history: for oscar with a learned model that reads one, the state-action history
            before this step (a `HistoryBuffer`, or its (N, T, 28) window), pushed once per
            control step with the state the torque was computed at and the torque applied.

        Torch runs single-threaded inside the call (its tensors are small) and the caller's
        thread count is restored after.

        Raises:
          ValueError: shapes that do not fit N, negative gains, or a learned model with
            extrinsics and no history (or a history of another length than the model's).
        """
        if state.num_envs != self.num_envs:
            raise ValueError(f"the state has {state.num_envs} envs, the controller {self.num_envs}")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # small tensors: as in `TaskEnv.step`, no OpenMP workers
        try:
            return self._torques(state, goal_pos, goal_quat, kp, damping_ratio, history)
        finally:
            torch.set_num_threads(threads)

    def _torques(self, state, goal_pos, goal_quat, kp, damping_ratio, history) -> torch.Tensor:
        self.osc.reset(state=state)  # no goal left pending: the ones set here are used
        kp_t = self._gains(kp, "kp")
        self.osc.goal_pos = self._pose(goal_pos, 3, "goal_pos")
        quat = self._pose(goal_quat, 4, "goal_quat")
        self.osc.goal_quat = quat / quat.norm(dim=-1, keepdim=True)
        self.osc.kp = kp_t
        self.osc.kd = 2.0 * self._gains(damping_ratio, "damping_ratio") * kp_t.sqrt()
        source = TrueDynamics(state) if self._true else self._source
        if self._learned is not None:
            self._learned.condition(self._window(history))
        return self.osc.control(state, source)

    def _window(self, history: HistoryBuffer | torch.Tensor | None) -> torch.Tensor | None:
        if self.history_length is None:
            return None
        if history is None:
            raise ValueError(
                "this learned model reads the state-action history (extrinsics): "
                "pass history= (a HistoryBuffer, e.g. controller.new_history())"
            )
        window = history.window if isinstance(history, HistoryBuffer) else history
        check_history_length(self._learned.model.encoder, window.shape[1], "the history given")
        if window.shape[0] != self.num_envs:
            raise ValueError(
                f"the history has {window.shape[0]} envs, the controller {self.num_envs}"
            )
        return window

    def __repr__(self) -> str:
        return f"PoseController({self.name!r}, num_envs={self.num_envs})"
