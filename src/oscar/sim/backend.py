"""The batched simulator interface that controllers and tasks read the robot through.

A backend owns N copies of one scene and exposes, batch first, live torch views of what the
controllers and tasks need. All quantities are in the world frame, SI units, quaternions
(w, x, y, z); views are float64 (the simulator's precision) and are refreshed by `step`,
`reset` and `forward`: read them after the call, not before.

Two implementations share this interface: `MujocoCpuBackend` (threaded C MuJoCo through
`mujoco.batch.Batch`) and, later, a MuJoCo Warp backend for GPUs.
"""

from __future__ import annotations

import abc

import torch


class SimBackend(abc.ABC):
    """N envs of one scene with a 7-joint arm."""

    num_envs: int
    """Number of envs N."""
    num_joints: int = 7
    """Arm joints (the first 7 dofs of the scene)."""
    timestep: float
    """Physics timestep (s); a policy step lasts `substeps * timestep`."""
    device: torch.device
    """Where the views live."""

    # -- driving ----------------------------------------------------------------------------
    @abc.abstractmethod
    def step(self, ctrl: torch.Tensor, substeps: int = 4) -> None:
        """Apply `ctrl` (N, 7), held constant, for `substeps` physics steps.

        `ctrl` is joint torques (N m) for a torque-actuated arm, joint targets (rad) for a
        position-servo arm. Envs whose state became non-finite or diverged are reset to the
        home pose and flagged in `diverged`.
        """

    @abc.abstractmethod
    def reset(
        self,
        env_ids: torch.Tensor,
        qpos: torch.Tensor,
        qvel: torch.Tensor | None = None,
        free_bodies: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> None:
        """Reset envs `env_ids` (n,) to the scene's defaults, then set the arm state.

        Args:
          env_ids: int64 env indices, unique.
          qpos: (n, 7) rad arm joint positions.
          qvel: (n, 7) rad/s arm joint velocities, zero if None.
          free_bodies: body name -> (pos (n, 3) m, quat (n, 4)) for free-floating bodies.
        """

    @abc.abstractmethod
    def set_free_body(
        self, env_ids: torch.Tensor, name: str, pos: torch.Tensor, quat: torch.Tensor
    ) -> None:
        """Place a free body (pos (n, 3) m, quat (n, 4)) at rest in envs `env_ids`."""

    @abc.abstractmethod
    def forward(self, env_ids: torch.Tensor | None = None) -> None:
        """Recompute the views from the current state (after writing state by hand)."""

    # -- state views ------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def q(self) -> torch.Tensor:
        """(N, 7) rad arm joint positions."""

    @property
    @abc.abstractmethod
    def qd(self) -> torch.Tensor:
        """(N, 7) rad/s arm joint velocities."""

    @property
    @abc.abstractmethod
    def ee_pos(self) -> torch.Tensor:
        """(N, 3) m end-effector site position."""

    @property
    @abc.abstractmethod
    def ee_quat(self) -> torch.Tensor:
        """(N, 4) end-effector site orientation (w, x, y, z)."""

    @property
    @abc.abstractmethod
    def jacobian(self) -> torch.Tensor:
        """(N, 6, 7) end-effector Jacobian, rows [linear (m/rad); angular (rad/rad)]."""

    @property
    @abc.abstractmethod
    def ee_vel(self) -> torch.Tensor:
        """(N, 6) end-effector twist [linear m/s; angular rad/s] = J qd."""

    @property
    @abc.abstractmethod
    def mass_matrix(self) -> torch.Tensor:
        """(N, 7, 7) kg m^2 arm block of the joint-space inertia matrix (armature included)."""

    @property
    @abc.abstractmethod
    def gravity(self) -> torch.Tensor:
        """(N, 7) N m joint torques that hold the arm (and what is welded to it) against gravity."""

    @property
    @abc.abstractmethod
    def bias(self) -> torch.Tensor:
        """(N, 7) N m full bias torques: Coriolis, centrifugal and gravity (MuJoCo qfrc_bias)."""

    @property
    @abc.abstractmethod
    def applied_torque(self) -> torch.Tensor:
        """(N, 7) N m joint torques the actuators applied in the last substep."""

    @property
    @abc.abstractmethod
    def diverged(self) -> torch.Tensor:
        """(N,) bool: envs that blew up during the last `step` and were reset to the home pose."""

    @abc.abstractmethod
    def body_pos(self, name: str) -> torch.Tensor:
        """(N, 3) m world position of a named body's frame."""

    @abc.abstractmethod
    def body_quat(self, name: str) -> torch.Tensor:
        """(N, 4) world orientation (w, x, y, z) of a named body's frame."""

    @abc.abstractmethod
    def contact_force(self, name: str) -> torch.Tensor:
        """(N, 3) N net contact force acting on a named body, world frame."""
