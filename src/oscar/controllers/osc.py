"""Operational space control: OSC with fixed impedance ("OSC (no VICES)"), with variable
impedance (VICES), and OSCAR (the same law on a learned dynamics model).

The control law (Khatib 1987), batched over N envs, for the end-effector Jacobian J (6 x 7),
joint inertia M (7 x 7), goal pose (p_d, R_d) and measured pose (p, R) and twist v = J qd:

    e        = [p_d - p; log(R_d R^T)]                         pose error (m; rad), shortest path
    a_task   = kp * e - kd * v,      kd = 2 zeta sqrt(kp)       per task axis (1/s^2, 1/s)
    Lambda   = (J M^-1 J^T)^-1                                  full coupled 6 x 6 (kg; kg m^2)
    F        = Lambda a_task                                    task wrench (N; N m)
    a_null   = kp_null wrap(q_rest - q) - kd_null qd            posture acceleration (rad/s^2)
    tau_null = N^T M a_null,  N^T = I - J^T Lambda J M^-1       dynamically consistent projection
    tau      = clip(J^T F + tau_null + tau_comp, -tau_limit, tau_limit)

with tau_comp the gravity g(q), the full bias c(q, qd) + g(q), or nothing. The gains act on
accelerations (the wrench is Lambda times them): with exact bias compensation the arm's task
acceleration is J qdd = kp e - kd v on every axis, decoupled, whatever its inertia (the
velocity-product term Jdot qd is not cancelled, as in the original and robosuite). The posture
term's task-space wrench J_bar^T tau_null (J_bar^T = Lambda J M^-1) is zero, so it cannot
disturb the task. The code evaluates the same torque as
tau = J^T Lambda (a_task - J a_null) + M a_null + tau_comp, which needs no M^-1 beyond the one
inside Lambda. Non-finite torques (a broken learned model) are zeroed before the clip.

Singularities: Lambda^-1 = J M^-1 J^T loses rank where J does, and its inverse blows up along
the lost direction. Its eigenvalues are floored at `inverse_inertia_floor` (1/kg): the
exact inverse wherever the smallest eigenvalue is above the floor (found with a Cholesky test
of Lambda^-1 - floor I, so only ill-conditioned envs pay for an eigendecomposition), and
Lambda = U diag(1 / max(s_i, floor)) U^T elsewhere. That caps the task inertia at 1 / floor
(100 kg by default; the Panda's heaviest task direction is ~12 kg at the default pose and at
most ~40 kg within +-0.25 rad of it), is continuous at the threshold, and leaves the torque
J^T F bounded, because J^T has vanishing gain along exactly the directions being capped. Near
a singularity the projector is approximate only along the capped directions.

What each variant is given: OSC and OSC (no VICES) read the simulator's exact M and, as the
paper gives its baselines, the gravity of the arm's own links, what the flange carries
excluded (`GravityModel` "links"; the original's index-shifted sum is not copied), or with
`gravity="exact"` the simulator's gravity of the arm and its payload; OSCAR reads only kinematics
(q, qd, pose, twist, J) from the state and M, c, g from its `DynamicsSource`. With the oracle
model (`TrueDynamics`) OSCAR is exactly OSC with compensation="bias".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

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
from oscar.controllers.rotations import orientation_error, quat_from_rotvec, quat_mul
from oscar.robot.panda import DEFAULT_QPOS, TORQUE_LIMIT

_COMPENSATIONS = ("gravity", "bias", "none")


@dataclass
class OSCConfig:
    """Operational space control; the variants are `osc_fixed_config`, `osc_config` and
    `oscar_config`."""

    impedance: Literal["fixed", "variable"] = "variable"
    """"fixed": the command is the 6-D delta pose, the gains are `kp`/`damping_ratio` (the
    paper's "OSC (no VICES)"). "variable": VICES, an 18-D command [delta pose (6), kp (6),
    damping ratio (6)]."""
    model: Literal["true", "given"] = "true"
    """Where M, c and g come from: "true" the state's simulator values (the OSC baselines),
    "given" the model passed as the `dynamics` argument of `control` (OSCAR, osc_nominal)."""
    compensation: Compensation = "gravity"
    """Torque added to the OSC torque: "gravity" g(q) (the baselines, as in the paper), "bias"
    c(q, qd) + g(q) (OSCAR adds its model's c and g), "none"."""
    gravity: GravityModel = "exact"
    """With model="true": whose g(q) the compensation holds, the state's exact one or the links'
    alone (the paper's baselines, which a task env builds from `EnvConfig.baseline_gravity`;
    read from the `dynamics` argument): `GravityModel`. Ignored with model="given" (the given
    model's g)."""
    max_delta_pos: float = 0.1
    """m position delta of the normalized command +-1, per axis (the original's +-0.1)."""
    max_delta_rot: float = 0.5
    """rad axis-angle delta of the normalized command +-1, per axis (the original's +-0.5)."""
    kp: float | tuple[float, ...] = 150.0
    """1/s^2 task stiffness per axis [x y z rx ry rz] for impedance="fixed", and the gains a
    variable-impedance env holds before its first command (the original's 150)."""
    damping_ratio: float | tuple[float, ...] = 1.0
    """Task damping ratio per axis; kd = 2 zeta sqrt(kp) (1 = critical, the original's)."""
    kp_range: tuple[float, float] = (10.0, 300.0)
    """1/s^2 stiffness of the normalized command -1 and +1, impedance="variable" (original)."""
    damping_ratio_range: tuple[float, float] = (0.0, 2.0)
    """Damping ratio of the normalized command -1 and +1, impedance="variable" (original)."""
    kp_null: float = 10.0
    """1/s^2 stiffness of the null-space posture term (the original's 10)."""
    damping_ratio_null: float = 1.0
    """Damping ratio of the posture term (1: kd_null = 2 sqrt(10), the original's)."""
    rest_qpos: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_QPOS["trace"]))
    """(7,) rad posture the null-space term pulls toward: the task's default pose."""
    nullspace: bool = True
    """Add the null-space posture term."""
    inverse_inertia_floor: float = 0.01
    """1/kg floor on the eigenvalues of Lambda^-1 = J M^-1 J^T (singularity regularization, see
    the module docstring); 0 disables it (exact inverse everywhere)."""
    torque_limit: tuple[float, ...] = field(default_factory=lambda: tuple(TORQUE_LIMIT))
    """(7,) N m the output is clipped to +- these (the Panda's 87/12)."""


def osc_fixed_config(**overrides: object) -> OSCConfig:
    """The paper's "OSC (no VICES)": 6-D delta pose, kp 150, critically damped, true model."""
    return OSCConfig(**{"impedance": "fixed", **overrides})


def osc_config(**overrides: object) -> OSCConfig:
    """The paper's OSC: VICES (18-D), true model, gravity compensation."""
    return OSCConfig(**{"impedance": "variable", **overrides})


def oscar_config(**overrides: object) -> OSCConfig:
    """OSCAR: VICES (18-D) on the learned model, compensating its c and g."""
    return OSCConfig(
        **{"impedance": "variable", "model": "given", "compensation": "bias", **overrides}
    )


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """Angles (rad) mapped into [-pi, pi)."""
    return torch.remainder(x + math.pi, 2.0 * math.pi) - math.pi


def _positive_definite(m: torch.Tensor) -> torch.Tensor:
    """Symmetric matrices (n, k, k) with their eigenvalues floored at 1e-6 of the largest (and
    non-finite entries zeroed): the fallback for a broken learned mass matrix."""
    m = torch.nan_to_num(0.5 * (m + m.transpose(-1, -2)), nan=0.0, posinf=0.0, neginf=0.0)
    s, u = torch.linalg.eigh(m)
    s = s.clamp(min=1e-6 * s[..., -1:].clamp(min=1e-6))
    return (u * s.unsqueeze(-2)) @ u.transpose(-1, -2)


def task_space_inertia(
    jacobian: torch.Tensor, mass_matrix: torch.Tensor, floor: float = 0.01
) -> torch.Tensor:
    """(N, 6, 6) regularized operational-space inertia Lambda = (J M^-1 J^T)^-1.

    Args:
      jacobian: (N, 6, 7) end-effector Jacobian.
      mass_matrix: (N, 7, 7) symmetric positive-definite joint inertia (an env whose matrix is
        singular or not finite is solved with a positive-definite repair of it instead).
      floor: 1/kg floor on the eigenvalues of J M^-1 J^T; envs above it get the exact inverse.
    """
    jt = jacobian.transpose(-1, -2)
    x, info = torch.linalg.solve_ex(mass_matrix, jt)  # (N, 7, 6) M^-1 J^T
    bad_m = (info != 0) | ~torch.isfinite(x.sum(dim=(-2, -1)))
    if bad_m.any():
        x[bad_m] = torch.linalg.solve(_positive_definite(mass_matrix[bad_m]), jt[bad_m])
    inv = jacobian @ x
    inv = 0.5 * (inv + inv.transpose(-1, -2))  # (N, 6, 6) Lambda^-1, symmetric
    lam, info = torch.linalg.inv_ex(inv)
    if floor > 0:  # shifted-Cholesky test: Lambda^-1 - floor I is PD iff its smallest eig > floor
        eye = torch.eye(6, dtype=inv.dtype, device=inv.device)
        bad = torch.linalg.cholesky_ex(inv - floor * eye)[1] != 0
    else:
        bad = (info != 0) | (torch.linalg.cholesky_ex(inv)[1] != 0)
    if bad.any():
        s, u = torch.linalg.eigh(inv[bad])
        s = s.clamp(min=max(floor, 1e-12))
        lam[bad] = (u / s.unsqueeze(-2)) @ u.transpose(-1, -2)
    return lam


def nullspace_projector(
    jacobian: torch.Tensor, mass_matrix: torch.Tensor, task_inertia: torch.Tensor
) -> torch.Tensor:
    """(N, 7, 7) N^T = I - J^T Lambda J M^-1, the dynamically consistent torque projector.

    For any tau, J_bar^T N^T tau = 0 with J_bar^T = Lambda J M^-1: a projected torque adds no
    task-space wrench (exactly so where Lambda is the exact inverse).
    """
    jbar_t = task_inertia @ torch.linalg.solve(mass_matrix, jacobian.transpose(-1, -2)).transpose(
        -1, -2
    )
    eye = torch.eye(jacobian.shape[-1], dtype=jacobian.dtype, device=jacobian.device)
    return eye - jacobian.transpose(-1, -2) @ jbar_t


def osc_torque(
    error: torch.Tensor,
    twist: torch.Tensor,
    kp: torch.Tensor,
    kd: torch.Tensor,
    jacobian: torch.Tensor,
    mass_matrix: torch.Tensor,
    task_inertia: torch.Tensor,
    null_accel: torch.Tensor | None = None,
) -> torch.Tensor:
    """(N, 7) N m the OSC torque J^T Lambda (kp e - kd v) + N^T M a_null, unclipped, without
    compensation.

    Args:
      error: (N, 6) pose error [m; rad].
      twist: (N, 6) end-effector twist [m/s; rad/s].
      kp, kd: (N, 6) or (6,) gains (1/s^2, 1/s).
      jacobian: (N, 6, 7); mass_matrix: (N, 7, 7); task_inertia: (N, 6, 6) Lambda.
      null_accel: (N, 7) rad/s^2 posture acceleration a_null, or None for no posture term.
    """
    accel = kp * error - kd * twist  # (N, 6)
    jt = jacobian.transpose(-1, -2)
    if null_accel is None:
        return (jt @ (task_inertia @ accel.unsqueeze(-1))).squeeze(-1)
    # J^T Lambda a + (I - J^T Lambda J M^-1) M a_null = J^T Lambda (a - J a_null) + M a_null
    task = accel - (jacobian @ null_accel.unsqueeze(-1)).squeeze(-1)
    tau = jt @ (task_inertia @ task.unsqueeze(-1)) + mass_matrix @ null_accel.unsqueeze(-1)
    return tau.squeeze(-1)


class OSCController(Controller):
    """osc_fixed / osc / oscar: operational space control toward a delta-pose goal.

    Command: [dp (3) m in +-0.1, dr (3) rad axis-angle in +-0.5] and, for impedance="variable",
    [kp (6) in [10, 300] 1/s^2, zeta (6) in [0, 2]], order [x y z rx ry rz] for the gains. At
    `set_command` the goal becomes p_d = p + dp, R_d = R(dr) R (world frame, on the left) with
    the state at the start of the policy step; `control` then applies the law of the module
    docstring at whatever state it is given, toward that fixed goal (zero goal velocity).
    Output: torques (N, 7) N m.
    """

    name = "osc"
    output = "torque"
    gravcomp = False

    checkpoint_state = (
        *Controller.checkpoint_state,
        *("_kp0", "_kd0", "_rest", "_kd_null", "_limit", "goal_pos", "goal_quat", "kp", "kd"),
    )
    """The base's, the default gains, posture and limits, and the goal and gains of the step."""

    def __init__(
        self,
        config: OSCConfig | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
        name: str | None = None,
    ):
        self.config = cfg = config or OSCConfig()
        if cfg.impedance not in ("fixed", "variable"):
            raise ValueError(f"unknown impedance {cfg.impedance!r}; valid: 'fixed', 'variable'")
        if cfg.model not in ("true", "given"):
            raise ValueError(f"unknown model {cfg.model!r}; valid: 'true', 'learned'")
        if cfg.compensation not in _COMPENSATIONS:
            raise ValueError(
                f"unknown compensation {cfg.compensation!r}; valid: {list(_COMPENSATIONS)}"
            )
        if cfg.gravity not in GRAVITY_MODELS:
            raise ValueError(f"unknown gravity {cfg.gravity!r}; valid: {list(GRAVITY_MODELS)}")
        if cfg.max_delta_pos <= 0 or cfg.max_delta_rot <= 0:
            raise ValueError("max_delta_pos and max_delta_rot must be positive")
        if not (0 <= cfg.kp_range[0] < cfg.kp_range[1]):
            raise ValueError(
                f"kp_range must be (low, high) with 0 <= low < high, got {cfg.kp_range}"
            )
        if not (0 <= cfg.damping_ratio_range[0] < cfg.damping_ratio_range[1]):
            raise ValueError(
                f"damping_ratio_range must be 0 <= low < high, got {cfg.damping_ratio_range}"
            )
        if cfg.kp_null < 0 or cfg.damping_ratio_null < 0 or cfg.inverse_inertia_floor < 0:
            raise ValueError("kp_null, damping_ratio_null and inverse_inertia_floor must be >= 0")
        self.name = name or {
            ("fixed", "true"): "osc_fixed",
            ("variable", "true"): "osc",
        }.get((cfg.impedance, cfg.model), "oscar")
        self.uses_dynamics_model = cfg.model == "given" or reads_link_gravity(
            cfg.compensation, cfg.gravity
        )
        dev = torch.device(device)
        delta = [cfg.max_delta_pos] * 3 + [cfg.max_delta_rot] * 3
        low, high = [-d for d in delta], list(delta)
        if cfg.impedance == "variable":
            low += [cfg.kp_range[0]] * 6 + [cfg.damping_ratio_range[0]] * 6
            high += [cfg.kp_range[1]] * 6 + [cfg.damping_ratio_range[1]] * 6
        super().__init__(num_envs, torch.tensor(low), torch.tensor(high), dev, dtype)

        kp0 = as_vector(cfg.kp, 6, "kp", dev, dtype)
        zeta0 = as_vector(cfg.damping_ratio, 6, "damping_ratio", dev, dtype)
        if (kp0 < 0).any() or (zeta0 < 0).any():
            raise ValueError("kp and damping_ratio must be >= 0")
        self._kp0, self._kd0 = kp0, 2.0 * zeta0 * kp0.sqrt()
        self._rest = as_vector(cfg.rest_qpos, NUM_JOINTS, "rest_qpos", dev, dtype)
        self._kd_null = 2.0 * cfg.damping_ratio_null * math.sqrt(cfg.kp_null)
        self._limit = as_vector(cfg.torque_limit, NUM_JOINTS, "torque_limit", dev, dtype)
        zeros = lambda *shape: torch.zeros(num_envs, *shape, dtype=dtype, device=dev)  # noqa: E731
        self.goal_pos = zeros(3)
        """(N, 3) m goal position."""
        self.goal_quat = zeros(4)
        """(N, 4) goal orientation (w, x, y, z)."""
        self.kp = kp0.expand(num_envs, 6).clone()
        """(N, 6) 1/s^2 current stiffness per task axis."""
        self.kd = self._kd0.expand(num_envs, 6).clone()
        """(N, 6) 1/s current damping per task axis."""

    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:
        self.goal_pos[env_ids] = state.ee_pos[env_ids].to(self.dtype)
        self.goal_quat[env_ids] = state.ee_quat[env_ids].to(self.dtype)
        self.kp[env_ids] = self._kp0
        self.kd[env_ids] = self._kd0

    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        pos, quat = state.ee_pos.to(self.dtype), state.ee_quat.to(self.dtype)
        self.goal_pos = pos + command[:, :3]
        self.goal_quat = quat_mul(quat_from_rotvec(command[:, 3:6]), quat)
        if self.config.impedance == "variable":
            self.kp = command[:, 6:12].clone()
            self.kd = 2.0 * command[:, 12:18] * self.kp.sqrt()

    def _model(
        self, state: RobotState, dynamics: DynamicsSource | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The mass matrix (N, 7, 7) and compensation torque (N, 7) or None, from the source
        this variant is given."""
        comp = self.config.compensation
        if self.config.model == "true":
            return state.mass_matrix, compensation_torque(
                state, comp, self.config.gravity, dynamics
            )
        if dynamics is None:
            raise ValueError(f"{self.name} needs a dynamics model: pass torques(state, dynamics)")
        q = state.q
        tau = None
        if comp == "gravity":
            tau = dynamics.gravity(q)
        elif comp == "bias":
            tau = dynamics.coriolis(q, state.qd) + dynamics.gravity(q)
        return dynamics.mass_matrix(q), tau

    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        dt = self.dtype
        mass, comp = self._model(state, dynamics)
        mass = mass.to(dt)
        jac = state.jacobian.to(dt)
        error = torch.cat(
            (
                self.goal_pos - state.ee_pos.to(dt),
                orientation_error(self.goal_quat, state.ee_quat.to(dt)),
            ),
            dim=-1,
        )
        lam = task_space_inertia(jac, mass, self.config.inverse_inertia_floor)
        null = None
        if self.config.nullspace:
            q, qd = state.q.to(dt), state.qd.to(dt)
            null = self.config.kp_null * wrap_angle(self._rest - q) - self._kd_null * qd
        tau = osc_torque(error, state.ee_vel.to(dt), self.kp, self.kd, jac, mass, lam, null)
        if comp is not None:
            tau = tau + comp.to(dt)
        tau = torch.nan_to_num(tau, nan=0.0, posinf=0.0, neginf=0.0)
        return torch.minimum(torch.maximum(tau, -self._limit), self._limit)
