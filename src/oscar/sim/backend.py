"""The batched simulator interface: everything controllers, tasks, randomization and rendering
read or write the simulation through.

A backend owns N copies of one scene and exposes, batch first, live torch views of what the
controllers and tasks need. All quantities are in the world frame, SI units, quaternions
(w, x, y, z); views are float64 (the simulator's precision), live on `device`, and are
refreshed by `step`, `reset` and `forward`: read them after the call, not before.

Per-env model parameters (domain randomization, per-env geometry) are written through the
setters (`set_dof_params`, `set_body_mass`, `set_geom_friction`) or `model_field`. MuJoCo
derives constants from some of them (`mj_setConst`: subtree masses, inverse weights,
`actuator_acc0`, ... from masses, inertias, armature, body poses), so the interface has one
ordering rule:

    write model parameters of envs E  ->  commit_model(E)  ->  step / reset / forward /
                                                              set_free_body

`commit_model(E)` recomputes the derived constants of E if a field they depend on was written,
and clears the pending writes. Every setter call and every `model_field` call marks its field
pending; while any is pending, `step`, `reset`, `forward` and `set_free_body` raise a
`RuntimeError` that names the fields. mj_setConst of one env depends only on that env's model,
so one commit after all of a reset's writes gives the same model as a commit after each.

Backends are chosen by name (`oscar.sim.registry.make_backend`): `MujocoCpuBackend` (threaded C
MuJoCo through `mujoco.batch.Batch`) and, later, a MuJoCo Warp backend for GPUs.
"""

from __future__ import annotations

import abc
from typing import Any

import mujoco
import torch


class SimBackend(abc.ABC):
    """N envs of one scene with a 7-joint arm.

    An implementation enforces the ordering rule with the helpers at the end: it calls
    `super().__init__()`, `_mark_pending(field)` at every model write and `model_field` call,
    `_require_committed(name)` first in `step`, `reset`, `forward` and `set_free_body`, and
    `_take_pending()` in `commit_model` and `load_state_dict`.
    """

    num_envs: int
    """Number of envs N."""
    num_joints: int = 7
    """Arm joints (the first 7 dofs of the scene)."""
    timestep: float
    """Physics timestep (s); a policy step lasts `substeps * timestep`."""
    device: torch.device
    """Where the views live."""
    model: mujoco.MjModel
    """The compiled nominal model: ids, names, sizes and the unrandomized values. Never
    written; per-env values are in `model_field` and `env_model`."""

    def __init__(self) -> None:
        self._pending: dict[str, None] = {}  # model fields written since the last commit, in order

    # -- driving ----------------------------------------------------------------------------
    @abc.abstractmethod
    def step(self, ctrl: torch.Tensor, substeps: int = 4) -> None:
        """Apply `ctrl` (N, 7), held constant, for `substeps` physics steps.

        `ctrl` is joint torques (N m) for a torque-actuated arm, joint targets (rad) for a
        position-servo arm. Envs whose state became non-finite or diverged are reset to the
        home pose and flagged in `diverged`.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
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

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """

    @abc.abstractmethod
    def set_free_body(
        self, env_ids: torch.Tensor, name: str, pos: torch.Tensor, quat: torch.Tensor
    ) -> None:
        """Place a free body (pos (n, 3) m, quat (n, 4)) at rest in envs `env_ids`, then
        recompute their views.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """

    @abc.abstractmethod
    def forward(self, env_ids: torch.Tensor | None = None) -> None:
        """Recompute the views of `env_ids` (all if None) from the current state, after writing
        state (`qpos`, `qvel`) by hand.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """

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
    def qpos(self) -> torch.Tensor:
        """(N, nq) the whole scene's positions (writable; call `forward` after writing)."""

    @property
    @abc.abstractmethod
    def qvel(self) -> torch.Tensor:
        """(N, nv) the whole scene's velocities (writable; call `forward` after writing)."""

    @property
    @abc.abstractmethod
    def mocap_pos(self) -> torch.Tensor:
        """(N, nmocap, 3) m positions of mocap bodies (writable; markers for videos)."""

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

    @property
    @abc.abstractmethod
    def time(self) -> torch.Tensor:
        """(N,) s simulated time of each env since its last reset."""

    @abc.abstractmethod
    def body_pos(self, name: str) -> torch.Tensor:
        """(N, 3) m world position of a named body's frame."""

    @abc.abstractmethod
    def body_quat(self, name: str) -> torch.Tensor:
        """(N, 4) world orientation (w, x, y, z) of a named body's frame."""

    @abc.abstractmethod
    def site_pos(self, name: str) -> torch.Tensor:
        """(N, 3) m world position of a named site."""

    @abc.abstractmethod
    def contact_force(self, name: str) -> torch.Tensor:
        """(N, 3) N net contact force acting on a named body, world frame."""

    @abc.abstractmethod
    def sensor(self, name: str) -> torch.Tensor:
        """(N, dim) values of a sensor the scene's spec defines itself, as MuJoCo writes them
        (acceleration-stage sensors: from the last substep)."""

    @abc.abstractmethod
    def body_mass(self, name: str) -> torch.Tensor:
        """(N,) kg a named body's mass in each env (a copy: write through `set_body_mass`)."""

    # -- per-env model parameters (domain randomization); each marks its field pending -----
    @abc.abstractmethod
    def set_dof_params(self, field: str, env_ids: torch.Tensor, values: torch.Tensor) -> None:
        """Set a per-joint parameter of the arm for some envs; `commit_model` before stepping.

        Args:
          field: "dof_damping" (N m s/rad), "dof_frictionloss" (N m) or "dof_armature" (kg m^2).
          env_ids: (n,) env indices.
          values: (n, 7) or (7,) values.
        """

    @abc.abstractmethod
    def set_body_mass(
        self, env_ids: torch.Tensor, body: str, mass: torch.Tensor, scale_inertia: bool = True
    ) -> None:
        """Set a body's mass (n,) kg for some envs; with `scale_inertia` its inertia is scaled by
        the same factor (same shape and density). `commit_model` before stepping."""

    @abc.abstractmethod
    def set_geom_friction(self, env_ids: torch.Tensor, geom: str, friction: torch.Tensor) -> None:
        """Set a geom's sliding friction (n,) for some envs (torsional and rolling kept);
        `commit_model` before stepping."""

    @abc.abstractmethod
    def model_field(self, name: str) -> torch.Tensor:
        """(N, ...) the live, writable, zero-copy per-env values of an MjModel field (named as
        in MjModel; MjOption fields as "opt.<name>"), on `device`, for what the setters do not
        cover. Write torch values into it (`field[env_ids, index] = tensor`), then
        `commit_model(env_ids)`. Every call marks the field pending, also a read."""

    @abc.abstractmethod
    def commit_model(self, env_ids: torch.Tensor | None = None) -> None:
        """Make the model writes since the last commit take effect in envs `env_ids` (all if
        None): recompute the constants MuJoCo derives from the written fields (mj_setConst),
        where one of them is an input of it, and clear the pending writes.

        Call it once after writing per-env model parameters of `env_ids`, before the next
        `step`, `reset`, `forward` or `set_free_body`; pass every env that was written.
        """

    # -- checkpoints ------------------------------------------------------------------------
    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """The integration state of every env and the per-env model parameters written so far."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict` of a backend of the same scene and size (its model parameters
        committed, pending writes cleared)."""

    # -- one env as plain MuJoCo objects (rendering, tests) -----------------------------------
    @abc.abstractmethod
    def env_model(self, env: int, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
        """Env `env`'s model with its per-env parameters (for rendering or any mj_ function);
        written into `model` if given, else a new one."""

    @abc.abstractmethod
    def env_data(self, env: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Env `env`'s whole MjData, current after the last step/reset/forward; written into
        `data` if given, else a new one."""

    # -- the ordering rule, shared by every backend -------------------------------------------
    def _mark_pending(self, field: str) -> None:
        """Record a write (or a writable view handed out) of model field `field`."""
        self._pending[field] = None

    def _take_pending(self) -> tuple[str, ...]:
        """The pending fields, in the order first written; clears them."""
        fields = tuple(self._pending)
        self._pending.clear()
        return fields

    def _require_committed(self, call: str) -> None:
        """Raise if model writes are pending: `call` would run on constants that do not follow
        them."""
        if self._pending:
            raise RuntimeError(
                f"{call}() with uncommitted model writes to {list(self._pending)}: call "
                "commit_model(env_ids) after writing per-env model parameters, before step, "
                "reset, forward or set_free_body"
            )
