"""Joint-space baselines: joint position, joint velocity (both on position servos) and joint
torque (on motors).

What each is given (baseline fairness, as the paper and the original code):

- joint_position and joint_velocity drive the position-servo arm
  (``PandaConfig(actuation="position", gravcomp=True)``: kp 400 N m/rad, critically damped)
  with gravity cancelled by MuJoCo on the arm and everything attached to it, as the original
  disables gravity on the robot for these baselines. They read only q from the state.
- joint_torque drives the motor arm with gravity on, and adds the gravity torques of the arm's
  own links, the payload excluded, as the paper's baselines have them (`GravityModel` "links";
  the original's sum J_i^T m_i g pairs each mass with the next body's Jacobian, a bug we do not
  copy, docs/oscar-original.md section 10), or with `gravity="exact"` the simulator's exact
  gravity torques of the arm and its payload.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from oscar.controllers.base import (
    GRAVITY_MODELS,
    NUM_JOINTS,
    Compensation,
    Controller,
    DynamicsSource,
    GravityModel,
    RobotState,
    as_vector,
    compensation_torque,
    reads_link_gravity,
)
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER, TORQUE_LIMIT


def _joint_limits(
    lower: tuple[float, ...], upper: tuple[float, ...], device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    lo = as_vector(lower, NUM_JOINTS, "joint_lower", device, dtype)
    hi = as_vector(upper, NUM_JOINTS, "joint_upper", device, dtype)
    if not (hi > lo).all():
        raise ValueError(f"joint limits must satisfy upper > lower, got {lo} and {hi}")
    return lo, hi


@dataclass
class JointPositionConfig:
    """Absolute joint targets over the joint range."""

    joint_lower: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_LOWER))
    """(7,) rad joint target of the normalized command -1 (the Panda's lower limits)."""
    joint_upper: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_UPPER))
    """(7,) rad joint target of the normalized command +1 (the Panda's upper limits)."""


class JointPositionController(Controller):
    """joint_position: the command is an absolute joint target, tracked by position servos.

    Command (7): u in [-1, 1] per joint; target q* = lower + (u + 1)/2 (upper - lower), i.e. the
    middle of the range plus half the range times u (the original's `use_delta: False`).
    Output: q* (N, 7) rad for the servos, which apply tau = kp (q* - q) - kv qd (MuJoCo
    `position` actuators, force-limited to the torque limits) with gravity compensated by
    MuJoCo. Reads nothing from the state.
    """

    name = "joint_position"
    output = "position"
    gravcomp = True

    checkpoint_state = (*Controller.checkpoint_state, "target")
    """The base's and the joint targets."""

    def __init__(
        self,
        config: JointPositionConfig | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        self.config = config or JointPositionConfig()
        lo, hi = _joint_limits(
            self.config.joint_lower, self.config.joint_upper, torch.device(device), dtype
        )
        super().__init__(num_envs, lo, hi, device, dtype)
        self.target = torch.zeros(num_envs, NUM_JOINTS, dtype=dtype, device=self.device)
        """(N, 7) rad current servo targets."""

    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:
        self.target[env_ids] = state.q[env_ids].to(self.dtype)

    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        self.target = command.clone()

    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        return self.target.clone()


@dataclass
class JointVelocityConfig:
    """Joint velocity commands integrated into servo targets."""

    max_velocity: float | tuple[float, ...] = 1.0
    """rad/s joint velocity of the normalized command +-1 (the original's +-1 rad/s on every
    joint; the Panda's own limits are 2.6-3.1 rad/s)."""
    policy_dt: float = 0.02
    """s time one command lasts (4 substeps of 5 ms): the integration step."""
    max_lead: float = 0.25
    """rad how far a servo target may run ahead of the measured joint (anti-windup): when the
    arm is blocked or saturated the target stops there instead of drifting away. The servo's
    steady-state lag while tracking 1 rad/s is at most ~0.1 rad (shoulder), so free motion never
    reaches the bound."""
    joint_lower: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_LOWER))
    """(7,) rad lower bound of the servo targets."""
    joint_upper: tuple[float, ...] = field(default_factory=lambda: tuple(JOINT_UPPER))
    """(7,) rad upper bound of the servo targets."""


class JointVelocityController(Controller):
    """joint_velocity: a joint velocity command, integrated into position-servo targets.

    Command (7): v in [-v_max, v_max] rad/s per joint. Each policy step the servo target is
    integrated from the previous target, not from the measured q:

        q*_{k+1} = clip(q*_k + v dt, q - max_lead, q + max_lead, lower, upper),   q*_0 = q

    so the servo (a type-1 loop) follows the ramp q*(t) and the joint moves at exactly v in
    steady state, whatever the joint's inertia. The original set q* = q + v dt from the measured
    q, which makes the achieved speed depend on the servo stiffness and the link inertia
    (roughly 0.2 v at the shoulder, 2 v at the wrist with kp 400). A zero command holds the
    target. Output: q* (N, 7) rad. Reads q from the state.
    """

    name = "joint_velocity"
    output = "position"
    gravcomp = True

    checkpoint_state = (*Controller.checkpoint_state, "_lower", "_upper", "target")
    """The base's, the joint limits and the joint targets."""

    def __init__(
        self,
        config: JointVelocityConfig | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        self.config = cfg = config or JointVelocityConfig()
        if cfg.policy_dt <= 0 or cfg.max_lead <= 0:
            raise ValueError("policy_dt and max_lead must be positive")
        vmax = as_vector(cfg.max_velocity, NUM_JOINTS, "max_velocity", device, dtype)
        if not (vmax > 0).all():
            raise ValueError(f"max_velocity must be positive, got {vmax}")
        super().__init__(num_envs, -vmax, vmax, device, dtype)
        self._lower, self._upper = _joint_limits(
            cfg.joint_lower, cfg.joint_upper, self.device, dtype
        )
        self.target = torch.zeros(num_envs, NUM_JOINTS, dtype=dtype, device=self.device)
        """(N, 7) rad current servo targets."""

    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:
        self.target[env_ids] = state.q[env_ids].to(self.dtype)

    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        q = state.q.to(self.dtype)
        lead = self.config.max_lead
        target = self.target + command * self.config.policy_dt
        target = torch.minimum(torch.maximum(target, q - lead), q + lead)
        self.target = torch.minimum(torch.maximum(target, self._lower), self._upper)

    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        return self.target.clone()


@dataclass
class JointTorqueConfig:
    """Absolute joint torques plus compensation."""

    max_torque: tuple[float, ...] = (50.0, 50.0, 50.0, 50.0, 12.0, 12.0, 12.0)
    """(7,) N m torque of the normalized command +-1 (the original's +-50 shoulder and elbow,
    +-12 wrist)."""
    compensation: Compensation = "gravity"
    """Added to the command: "gravity" g(q) (the paper's baselines), "bias" the true Coriolis +
    g(q), "none"."""
    gravity: GravityModel = "exact"
    """Whose g(q): the state's exact one, or the links' alone (the paper's baselines, which a
    task env builds from `EnvConfig.baseline_gravity`; read from the `dynamics` argument):
    `GravityModel`."""
    torque_limit: tuple[float, ...] = field(default_factory=lambda: tuple(TORQUE_LIMIT))
    """(7,) N m the output is clipped to +- these (the Panda's 87/12)."""


class JointTorqueController(Controller):
    """joint_torque: absolute joint torques plus gravity compensation, on the motor arm.

    Command (7): tau_cmd in [-tau_max, tau_max] N m. Output:

        tau = clip(tau_cmd + g(q), -tau_limit, tau_limit)

    with g the links' gravity torques (from the `dynamics` argument) or the simulator's exact
    ones (state.gravity), as `gravity` says; or the full bias, or nothing, as `compensation`
    says.
    """

    name = "joint_torque"
    output = "torque"
    gravcomp = False

    checkpoint_state = (*Controller.checkpoint_state, "_limit", "command_torque")
    """The base's, the torque limits and the commanded torques."""

    def __init__(
        self,
        config: JointTorqueConfig | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        self.config = cfg = config or JointTorqueConfig()
        if cfg.compensation not in ("gravity", "bias", "none"):
            raise ValueError(
                f"unknown compensation {cfg.compensation!r}; valid: 'gravity', 'bias', 'none'"
            )
        if cfg.gravity not in GRAVITY_MODELS:
            raise ValueError(f"unknown gravity {cfg.gravity!r}; valid: {list(GRAVITY_MODELS)}")
        tmax = as_vector(cfg.max_torque, NUM_JOINTS, "max_torque", device, dtype)
        if not (tmax > 0).all():
            raise ValueError(f"max_torque must be positive, got {tmax}")
        super().__init__(num_envs, -tmax, tmax, device, dtype)
        self._limit = as_vector(cfg.torque_limit, NUM_JOINTS, "torque_limit", device, dtype)
        self.command_torque = torch.zeros(num_envs, NUM_JOINTS, dtype=dtype, device=self.device)
        """(N, 7) N m the commanded torque (before compensation)."""
        self.uses_dynamics_model = reads_link_gravity(cfg.compensation, cfg.gravity)

    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:
        self.command_torque[env_ids] = 0.0

    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        self.command_torque = command.clone()

    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        tau = self.command_torque
        cfg = self.config
        comp = compensation_torque(state, cfg.compensation, cfg.gravity, dynamics)
        if comp is not None:
            tau = tau + comp.to(self.dtype)
        return torch.minimum(torch.maximum(tau, -self._limit), self._limit)
