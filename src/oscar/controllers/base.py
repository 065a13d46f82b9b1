"""What every controller shares: the robot state it reads, the dynamics-model interface, the
normalized command space and the per-env reset bookkeeping.

One policy step, for every controller:

1. ``set_command(command, state)`` once: the policy's normalized command (N, A) in [-1, 1] is
   clipped and mapped affinely onto the physical ranges,
   ``x = low + (u + 1) / 2 * (high - low)``, and turned into the controller's goal (a joint
   target, a goal pose, gains) using the state at the start of the step.
2. ``torques(state, dynamics)`` once per control step (the original OSCAR: once per policy step,
   then held for the 4 physics substeps): joint torques (N, 7) in N m for the torque family, or
   joint targets (N, 7) in rad for the position-servo family, as `output` says.

Each controller declares which arm it drives (`actuation`: torque motors or position servos) and
whether the arm must have MuJoCo gravity compensation (`gravcomp`), so a task can build the
matching `oscar.robot.panda.PandaConfig`.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, ClassVar, Literal, Protocol, runtime_checkable

import torch

if TYPE_CHECKING:
    from oscar.sim.backend import SimBackend

NUM_JOINTS = 7


@dataclass(frozen=True)
class RobotState:
    """The arm's state at one instant, batch first (N envs), world frame, SI units.

    Controllers read only the fields their docstrings name: the baselines get the simulator's
    exact mass matrix and gravity (as the paper gives them the analytical model), OSCAR gets
    only kinematics here and its dynamics from a learned model.
    """

    q: torch.Tensor
    """(N, 7) rad joint positions."""
    qd: torch.Tensor
    """(N, 7) rad/s joint velocities."""
    ee_pos: torch.Tensor
    """(N, 3) m end-effector position."""
    ee_quat: torch.Tensor
    """(N, 4) end-effector orientation, unit quaternion (w, x, y, z)."""
    ee_vel: torch.Tensor
    """(N, 6) end-effector twist [linear m/s; angular rad/s] = J qd."""
    jacobian: torch.Tensor
    """(N, 6, 7) end-effector Jacobian, rows [linear (m/rad); angular (rad/rad)]."""
    mass_matrix: torch.Tensor
    """(N, 7, 7) kg m^2 true joint-space inertia (armature included)."""
    gravity: torch.Tensor
    """(N, 7) N m true joint torques that hold the arm and its payload against gravity."""
    bias: torch.Tensor
    """(N, 7) N m true Coriolis, centrifugal and gravity torques (MuJoCo qfrc_bias)."""

    @classmethod
    def from_backend(cls, backend: SimBackend, clone: bool = True) -> RobotState:
        """Snapshot of a backend's views.

        Args:
          backend: any `oscar.sim.backend.SimBackend`.
          clone: copy the tensors (the backend's views change at its next step/reset/forward);
            False shares them, which is cheaper when the state is used before the next step.
        """
        grab = (lambda t: t.clone()) if clone else (lambda t: t)
        return cls(
            q=grab(backend.q),
            qd=grab(backend.qd),
            ee_pos=grab(backend.ee_pos),
            ee_quat=grab(backend.ee_quat),
            ee_vel=grab(backend.ee_vel),
            jacobian=grab(backend.jacobian),
            mass_matrix=grab(backend.mass_matrix),
            gravity=grab(backend.gravity),
            bias=grab(backend.bias),
        )

    @property
    def num_envs(self) -> int:
        """N."""
        return self.q.shape[0]

    def select(self, env_ids: torch.Tensor) -> RobotState:
        """The state of some envs (n, ...)."""
        return RobotState(**{f.name: getattr(self, f.name)[env_ids] for f in fields(self)})


Compensation = Literal["gravity", "bias", "none"]
"""Which model torques a controller adds to its law: gravity g(q), the full bias c + g, or none."""

GravityModel = Literal["links", "exact"]
"""Whose gravity the torque baselines (osc, osc_fixed, joint_torque) compensate:

- "links": the arm's own links alone, what the flange carries (pitcher, weight, payload)
  excluded, as the paper gives its baselines (the original's `calculate_gravity_torques`, without
  its index offset between masses and Jacobians). The randomization changes no link's mass or
  centre of mass, so this is the bare Panda's g(q), read from the dynamics source the env
  passes (`oscar.dynamics.nominal.NominalDynamics`);
- "exact": MuJoCo's gravity torques of the arm and everything welded to it (the state's
  `gravity`): a stronger baseline than the paper's."""
GRAVITY_MODELS = ("links", "exact")


@runtime_checkable
class DynamicsSource(Protocol):
    """A (learned or analytical) rigid-body model of the arm, batched over envs.

    The equations of motion it describes are M(q) qdd + c(q, qd) + g(q) = tau. OSCAR's learned
    model (DeLaN with residual and extrinsics, `oscar.dynamics`) satisfies this interface; any
    per-env context it needs (the extrinsics latent) is its own business, set before the call.
    Inputs come in the state's dtype (float64 from the simulator) and device; a model may
    compute in its own precision, and controllers cast its outputs to theirs.
    """

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7, 7) kg m^2 symmetric positive-definite inertia at q (N, 7) rad."""
        ...

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m Coriolis and centrifugal torques c(q, qd)."""
        ...

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m gravity torques g(q) (the torque that holds the arm still)."""
        ...


class TrueDynamics:
    """The oracle model: serves the simulator's exact M, c = bias - gravity and g.

    It can only answer at the state its source currently holds, so it checks that the q (and qd)
    it is asked about are the source's and raises otherwise. With it, OSCAR's control law is
    exactly OSC with full bias compensation.
    """

    def __init__(self, source: SimBackend | RobotState, check: bool = True):
        """Args:
        source: a backend (live values) or a `RobotState` snapshot.
        check: verify that queries are at the source's state (cheap; keep it on in tests).
        """
        self.source = source
        self.check = check

    def _check(self, what: str, given: torch.Tensor, have: torch.Tensor) -> None:
        if self.check and not torch.equal(given, have):
            raise ValueError(
                f"TrueDynamics was asked at a {what} that is not its source's current {what}; "
                "it can only serve the simulator's values at the current state"
            )

    def condition(self, window: torch.Tensor | None) -> None:
        """Start a policy step (`oscar.tasks.dynamics_source.StepDynamics`): nothing to do, the
        simulator's values need no history."""

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        self._check("q", q, self.source.q)
        return self.source.mass_matrix

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        self._check("q", q, self.source.q)
        self._check("qd", qd, self.source.qd)
        return self.source.bias - self.source.gravity

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        self._check("q", q, self.source.q)
        return self.source.gravity


def reads_link_gravity(compensation: Compensation, gravity: GravityModel) -> bool:
    """Whether a controller on the state's true model compensates the links' gravity, which
    it reads from the dynamics source the env passes (`GravityModel`)."""
    return compensation in ("gravity", "bias") and gravity == "links"


def compensation_torque(
    state: RobotState,
    compensation: Compensation,
    gravity: GravityModel = "exact",
    dynamics: DynamicsSource | None = None,
) -> torch.Tensor | None:
    """(N, 7) N m the compensation torques of a controller on the state's true model, or None
    for "none": g(q) for "gravity", c(q, qd) + g(q) for "bias" (c the state's exact Coriolis,
    bias - gravity), with g the links' alone (`dynamics.gravity`) or the state's exact one, as
    `gravity` says (`GravityModel`)."""
    if compensation == "none":
        return None
    if compensation not in ("gravity", "bias"):
        raise ValueError(f"unknown compensation {compensation!r}; valid: 'gravity', 'bias', 'none'")
    if gravity == "exact":
        return state.gravity if compensation == "gravity" else state.bias
    if gravity != "links":
        raise ValueError(f"unknown gravity {gravity!r}; valid: {list(GRAVITY_MODELS)}")
    if dynamics is None:
        raise ValueError(
            "gravity='links' reads the links' gravity from a dynamics source (the bare arm's "
            "model, `NominalDynamics`): pass it as control(state, dynamics)"
        )
    links = dynamics.gravity(state.q).to(state.gravity.dtype)
    return links if compensation == "gravity" else state.bias - state.gravity + links


def as_vector(
    value: float | Sequence[float] | torch.Tensor,
    size: int,
    what: str,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """A config value (a scalar broadcast to all entries, or `size` entries) as a (size,) tensor."""
    t = torch.as_tensor(value, dtype=dtype, device=device)
    if t.ndim == 0:
        t = t.expand(size).clone()
    if t.shape != (size,):
        raise ValueError(
            f"{what} must be a scalar or have {size} entries, got shape {tuple(t.shape)}"
        )
    return t


class Controller(abc.ABC):
    """A batched controller with a normalized command space.

    Subclasses set the class attributes, call ``super().__init__`` with their physical command
    bounds, and implement `_set_goal`, `_compute` and, if they keep per-env goals, `_init_envs`.
    """

    name: str
    """Registry name (the OSC family sets it per instance: osc_fixed, osc or oscar)."""
    output: ClassVar[Literal["torque", "position"]]
    """What `control` returns: joint torques (N m) or joint position targets (rad)."""
    gravcomp: ClassVar[bool] = False
    """Whether the arm must be built with MuJoCo gravity compensation (`PandaConfig.gravcomp`)."""
    uses_dynamics_model: bool = False
    """Whether `control` reads its dynamics from the `dynamics` argument (OSCAR's model, the
    nominal model, or the links' gravity of a "links" baseline) instead of the state's true
    model; the others ignore the argument."""

    checkpoint_state: ClassVar[tuple[str, ...]] = (
        "num_envs",
        "command_low",
        "command_high",
        "_pending",
    )
    """The attributes a checkpoint holds (`oscar.tasks.checkpoint`): the command bounds and the
    envs whose goals are pending; subclasses add their goals, gains and limits."""

    def __init__(
        self,
        num_envs: int,
        command_low: torch.Tensor,
        command_high: torch.Tensor,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        """Args:
        num_envs: N, at least 1.
        command_low, command_high: (A,) physical values of the normalized command -1 and +1.
        device, dtype: where and in what precision the controller computes (the state's).
        """
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        low = torch.as_tensor(command_low, dtype=dtype, device=device)
        high = torch.as_tensor(command_high, dtype=dtype, device=device)
        if low.ndim != 1 or low.shape != high.shape:
            raise ValueError(
                f"command bounds must be two (A,) vectors, got {low.shape}, {high.shape}"
            )
        if not (high > low).all():
            raise ValueError(f"command bounds must satisfy high > low, got {low} and {high}")
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.dtype = dtype
        self.command_low = low
        """(A,) physical value of the normalized command -1 (units per controller)."""
        self.command_high = high
        """(A,) physical value of the normalized command +1."""
        self._pending = torch.ones(num_envs, dtype=torch.bool, device=self.device)

    # -- command space ----------------------------------------------------------------------
    @property
    def command_dim(self) -> int:
        """A, the policy's action dimension."""
        return self.command_low.shape[0]

    def scale_command(self, command: torch.Tensor) -> torch.Tensor:
        """(N, A) physical command: clip the normalized one to [-1, 1], map it affinely.

        NaNs are read as 0 (the middle of the range) so that one bad action cannot poison the
        controller's state.
        """
        u = torch.nan_to_num(command.to(self.dtype), nan=0.0).clamp(-1.0, 1.0)
        return self.command_low + 0.5 * (u + 1.0) * (self.command_high - self.command_low)

    def normalize_command(self, physical: torch.Tensor) -> torch.Tensor:
        """(N, A) normalized command of a physical one (the inverse of `scale_command`, clipped)."""
        u = (
            2.0
            * (physical.to(self.dtype) - self.command_low)
            / (self.command_high - self.command_low)
        )
        return (u - 1.0).clamp(-1.0, 1.0)

    # -- episode bookkeeping ----------------------------------------------------------------
    def reset(
        self, env_ids: torch.Tensor | Sequence[int] | None = None, state: RobotState | None = None
    ) -> None:
        """Forget the goals of some envs (ids or a boolean mask; all if None) after their
        episodes reset.

        Their goal becomes "hold the state they are in": taken from `state` now if given (the
        full-batch state after the reset), else from the state of the next `set_command` or
        `control` call.
        """
        ids = self._ids(env_ids)
        self._pending[ids] = True
        if state is not None:
            self._sync(state)

    def _ids(self, env_ids: torch.Tensor | Sequence[int] | None) -> torch.Tensor:
        if env_ids is None:
            return torch.arange(self.num_envs, device=self.device)
        ids = torch.as_tensor(env_ids, device=self.device)
        if ids.dtype == torch.bool:
            if ids.shape != (self.num_envs,):
                raise ValueError(f"a boolean env mask must have shape ({self.num_envs},)")
            return ids.nonzero().squeeze(-1)
        if ids.ndim != 1 or (ids.numel() and ids.dtype in (torch.float32, torch.float64)):
            raise ValueError(
                f"env_ids must be a 1-D integer tensor, got {tuple(ids.shape)} {ids.dtype}"
            )
        if ids.numel() and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise IndexError(f"env ids must be in [0, {self.num_envs}), got {ids.tolist()}")
        return ids.long()

    def _sync(self, state: RobotState) -> None:
        """Initialize the goals of envs reset since the last call from `state`."""
        self._check_state(state)
        if self._pending.any():
            ids = self._pending.nonzero().squeeze(-1)
            self._init_envs(ids, state)
            self._pending[ids] = False

    def _check_state(self, state: RobotState) -> None:
        if state.q.shape != (self.num_envs, NUM_JOINTS):
            raise ValueError(
                f"state.q must have shape ({self.num_envs}, {NUM_JOINTS}), "
                f"got {tuple(state.q.shape)}"
            )

    # -- the policy step --------------------------------------------------------------------
    def set_command(self, command: torch.Tensor, state: RobotState) -> None:
        """Take the policy's normalized command (N, A) in [-1, 1] at the start of a policy step."""
        if command.shape != (self.num_envs, self.command_dim):
            raise ValueError(
                f"{self.name} command must have shape ({self.num_envs}, {self.command_dim}), "
                f"got {tuple(command.shape)}"
            )
        self._sync(state)
        self._set_goal(self.scale_command(command), state)

    def control(self, state: RobotState, dynamics: DynamicsSource | None = None) -> torch.Tensor:
        """(N, 7) joint torques (N m) or joint targets (rad), as `output` says.

        Args:
          state: the current state.
          dynamics: the learned model, read only by controllers with `uses_dynamics_model`.
        """
        self._sync(state)
        return self._compute(state, dynamics)

    # -- for subclasses ---------------------------------------------------------------------
    def _init_envs(self, env_ids: torch.Tensor, state: RobotState) -> None:  # noqa: B027
        """Set the goals of `env_ids` to hold `state` (full batch). Stateless controllers skip."""

    @abc.abstractmethod
    def _set_goal(self, command: torch.Tensor, state: RobotState) -> None:
        """Store the goal for the physical command (N, A)."""

    @abc.abstractmethod
    def _compute(self, state: RobotState, dynamics: DynamicsSource | None) -> torch.Tensor:
        """(N, 7) control output at `state` toward the stored goal."""

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(name={self.name!r}, num_envs={self.num_envs}, "
            f"command_dim={self.command_dim})"
        )
