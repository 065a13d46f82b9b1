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
MuJoCo through `mujoco.batch.Batch`) and `MujocoWarpBackend` (MuJoCo Warp, for GPUs; the `gpu`
extra). Both take their state views from `oscar.sim.views.MujocoViews`.

`SimBackend` is a template: its public methods that drive the envs or write the model are
concrete here, and do what every backend does the same way (the scene's preparation,
`oscar.sim.scene.prepare_scene`; the validation of env ids, rows and names; the ordering rule's
bookkeeping), then call the small primitive a backend implements (`_step`, `_reset`,
`_place_free_body`, `_forward`, `_field_array`, `_commit`, `_load_state`), in the backend's
own arrays (numpy for the CPU backend, torch on the device for the Warp backend; `_native_ids`
and `_values`). A backend never calls the ordering rule's guard itself.

Validity flags: every `step` also says, per env, whether a constraint the arm's rigid-body
dynamics do not contain acted on the arm in any of its substeps: `arm_limit_hit` (an arm joint
pushed by its limit) and `arm_world_contact` (an arm body touching the static world), from
sensors the backend adds to the scene (`oscar.sim.scene.validity_bodies` says which bodies are
which, `oscar.sim.scene.add_validity_sensors` adds the sensors); the task's own contacts (the
ball in the pitcher, the puck under the pusher weight) never set a flag.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import torch

from oscar.sim.scene import named_id, prepare_scene

DOF_FIELDS = ("dof_damping", "dof_frictionloss", "dof_armature")
"""The per-joint model fields `set_dof_params` writes."""

Ids = Any
"""Validated env ids in a backend's own form: (n,) int64, a numpy array (CPU backend) or a
torch tensor on the device (Warp backend)."""
Rows = Any
"""(n, ...) float64 values in a backend's own form (numpy, or torch on the device)."""


def _broadcast(array: Rows, shape: tuple[int, ...]) -> Rows:
    """A broadcast view of a numpy array or torch tensor."""
    if isinstance(array, torch.Tensor):
        return array.expand(*shape)
    return np.broadcast_to(array, shape)


def _unit_rows(quat: Rows) -> Rows:
    """(n, 4) quaternions scaled to unit norm, numpy or torch."""
    if isinstance(quat, torch.Tensor):
        return quat / quat.norm(dim=1, keepdim=True)
    return quat / np.linalg.norm(quat, axis=1, keepdims=True)


class SimBackend(abc.ABC):
    """N envs of one scene with a 7-joint arm.

    The public methods that drive the envs and write the model are concrete (the module
    docstring): an implementation provides the primitives marked abstract below and the views.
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
    spec: mujoco.MjSpec
    """The backend's copy of the scene, with the sensors it added."""
    ee_site: str
    """The site whose pose, twist and Jacobian are the end effector's."""
    home_qpos: np.ndarray
    """(7,) rad pose a diverged env is reset to."""
    max_joint_speed: float
    """rad/s; an env whose arm exceeds it is treated as diverged."""
    num_diverged_total: int
    """Diverged envs since construction, summed over steps."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        num_envs: int,
        ee_site: str,
        contact_bodies: Sequence[str],
        payload_bodies: Sequence[str],
        home_qpos: np.ndarray | None,
        max_joint_speed: float,
        nsample: int = 0,
    ) -> None:
        """Prepare the scene (`oscar.sim.scene.prepare_scene`) and set what every backend holds.

        Args (every backend's constructor takes these, with the defaults of `MujocoCpuBackend`):
          spec: the scene; copied, not modified.
          num_envs: N, at least 1.
          ee_site: the site whose pose, twist and Jacobian are the end effector's.
          contact_bodies: bodies whose net contact force `contact_force` reports.
          payload_bodies: bodies welded to the arm that belong to the task (the pitcher, the
            pusher weight): their contacts set no validity flag
            (`oscar.sim.scene.validity_bodies`).
          home_qpos: (7,) rad pose a diverged env is reset to; the model's qpos0 if None.
          max_joint_speed: rad/s; an env whose arm exceeds it is treated as diverged.
          nsample: history samples per validity sensor (`add_validity_sensors`), the backend's
            own choice.

        Raises:
          ValueError: `num_envs` below 1, or a scene without the arm (`find_arm`).
          KeyError: a contact or payload body, or the ee site, that is not in the scene.
        """
        self._pending: dict[str, None] = {}  # model fields written since the last commit, in order
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        scene = prepare_scene(spec, ee_site, contact_bodies, payload_bodies, home_qpos, nsample)
        self.spec, self.model = scene.spec, scene.model
        self.num_envs = num_envs
        self.timestep = float(scene.model.opt.timestep)
        self.max_joint_speed = max_joint_speed
        self.ee_site = ee_site
        self.home_qpos = scene.arm.home_qpos
        self.num_diverged_total = 0
        self._arm = scene.arm
        self._ee = scene.arm.ee
        self._contact_bodies = scene.contact_bodies
        self._validity = scene.validity
        self._written: set[str] = set()  # model fields given per-env values (for checkpoints)

    # -- driving ----------------------------------------------------------------------------
    def step(self, ctrl: torch.Tensor, substeps: int = 4) -> None:
        """Apply `ctrl` (N, 7), held constant, for `substeps` physics steps.

        `ctrl` is joint torques (N m) for a torque-actuated arm, joint targets (rad) for a
        position-servo arm. Envs whose state became non-finite or diverged are reset to the
        home pose and flagged in `diverged`.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """
        if ctrl.shape != (self.num_envs, 7):
            raise ValueError(f"ctrl must have shape ({self.num_envs}, 7), got {tuple(ctrl.shape)}")
        if substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {substeps}")
        self._require_committed("step")
        self._step(ctrl, substeps)

    def reset(
        self,
        env_ids: torch.Tensor | np.ndarray,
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
        self._require_committed("reset")
        ids = self._ids(env_ids)
        n = len(ids)
        qpos_rows = self._rows(qpos, n, (7,), "qpos")
        qvel_rows = None if qvel is None else self._rows(qvel, n, (7,), "qvel")
        placements = []
        for name, (pos, quat) in (free_bodies or {}).items():
            adr = int(self.model.jnt_qposadr[self._free_joint(name)])
            placements.append(
                (
                    adr,
                    self._rows(pos, n, (3,), f"{name} pos"),
                    self._rows(quat, n, (4,), f"{name} quat"),
                )
            )
        if n == 0:
            return
        placements = [(adr, pos, _unit_rows(quat)) for adr, pos, quat in placements]
        self._reset(ids, qpos_rows, qvel_rows, placements)

    def set_free_body(
        self, env_ids: torch.Tensor | np.ndarray, name: str, pos: torch.Tensor, quat: torch.Tensor
    ) -> None:
        """Place a free body (pos (n, 3) m, quat (n, 4)) at rest in envs `env_ids`, then
        recompute their views.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """
        self._require_committed("set_free_body")
        ids = self._ids(env_ids)
        joint = self._free_joint(name)
        adr, dof = int(self.model.jnt_qposadr[joint]), int(self.model.jnt_dofadr[joint])
        pos_rows = self._rows(pos, len(ids), (3,), f"{name} pos")
        quat_rows = self._rows(quat, len(ids), (4,), f"{name} quat")
        self._place_free_body(ids, adr, dof, pos_rows, _unit_rows(quat_rows))

    def forward(self, env_ids: torch.Tensor | np.ndarray | None = None) -> None:
        """Recompute the views of `env_ids` (all if None) from the current state, after writing
        state (`qpos`, `qvel`) by hand.

        Raises:
          RuntimeError: model writes are pending (call `commit_model` first).
        """
        self._require_committed("forward")
        self._forward(None if env_ids is None else self._ids(env_ids))

    # -- the primitives of driving ------------------------------------------------------------
    @abc.abstractmethod
    def _step(self, ctrl: torch.Tensor, substeps: int) -> None:
        """`step` on validated arguments, committed."""

    @abc.abstractmethod
    def _reset(
        self,
        ids: Ids,
        qpos: Rows,
        qvel: Rows | None,
        placements: list[tuple[int, Rows, Rows]],
    ) -> None:
        """`reset` of n >= 1 envs `ids`: qpos (n, 7), qvel (n, 7) or None; `placements`: the
        free bodies, (qpos address, pos (n, 3), unit quat (n, 4))."""

    @abc.abstractmethod
    def _place_free_body(self, ids: Ids, adr: int, dof: int, pos: Rows, quat: Rows) -> None:
        """`set_free_body` of the free joint at qpos address `adr` and dof address `dof`:
        pos (n, 3), unit quat (n, 4)."""

    @abc.abstractmethod
    def _forward(self, ids: Ids | None) -> None:
        """`forward` of validated `ids` (all if None)."""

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
    def arm_limit_hit(self) -> torch.Tensor:
        """(N,) bool: envs in which the limit of an arm joint acted (a joint-limit constraint
        with non-zero force) in any substep of the last `step`; False before the first."""

    @property
    @abc.abstractmethod
    def arm_world_contact(self) -> torch.Tensor:
        """(N,) bool: envs in which an arm body touched a static body (a contact with non-zero
        force) in any substep of the last `step` (`validity_bodies` says which bodies are
        which); False before the first."""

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
    def set_dof_params(
        self, field: str, env_ids: torch.Tensor | np.ndarray, values: torch.Tensor
    ) -> None:
        """Set a per-joint parameter of the arm for some envs; `commit_model` before stepping.

        Args:
          field: "dof_damping" (N m s/rad), "dof_frictionloss" (N m) or "dof_armature" (kg m^2).
          env_ids: (n,) env indices.
          values: (n, 7) or (7,) values.
        """
        if field not in DOF_FIELDS:
            raise ValueError(f"unknown dof field {field!r}; valid: {list(DOF_FIELDS)}")
        ids = self._ids(env_ids)
        rows = self._rows(values, len(ids), (7,), field)
        self._writable(field)[ids, :7] = rows

    def set_body_mass(
        self,
        env_ids: torch.Tensor | np.ndarray,
        body: str,
        mass: torch.Tensor,
        scale_inertia: bool = True,
    ) -> None:
        """Set a body's mass (n,) kg for some envs; with `scale_inertia` its inertia is scaled by
        the same factor (same shape and density). `commit_model` before stepping."""
        ids = self._ids(env_ids)
        new = self._rows(mass, len(ids), (), f"{body} mass")
        if bool((new <= 0).any()):
            raise ValueError(f"{body} mass must be positive")
        bid = self._body_id(body)
        masses = self._writable("body_mass")
        if scale_inertia:
            inertia = self._writable("body_inertia")
            inertia[ids, bid] *= (new / masses[ids, bid])[:, None]
        masses[ids, bid] = new
        self._masses_written(ids)

    def set_geom_friction(
        self, env_ids: torch.Tensor | np.ndarray, geom: str, friction: torch.Tensor
    ) -> None:
        """Set a geom's sliding friction (n,) for some envs (torsional and rolling kept);
        `commit_model` before stepping."""
        ids = self._ids(env_ids)
        try:
            gid = self.model.geom(geom).id
        except KeyError:
            raise KeyError(f"no geom named {geom!r}") from None
        values = self._rows(friction, len(ids), (), f"{geom} friction")
        if bool((values < 0).any()):
            raise ValueError(f"{geom} friction must be non-negative")
        self._writable("geom_friction")[ids, gid, 0] = values

    def model_field(self, name: str) -> torch.Tensor:
        """(N, ...) the live, writable per-env values of an MjModel field (named as in MjModel;
        MjOption fields as "opt.<name>"), on `device`, for what the setters do not cover (each
        backend's `_field_array` says what it holds and refuses). Write torch values into it
        (`field[env_ids, index] = tensor`), then `commit_model(env_ids)`. Every call marks the
        field pending, also a read."""
        values = self._writable(name)
        return values if isinstance(values, torch.Tensor) else torch.from_numpy(values)

    def commit_model(self, env_ids: torch.Tensor | np.ndarray | None = None) -> None:
        """Make the model writes since the last commit take effect in envs `env_ids` (all if
        None): recompute the constants MuJoCo derives from the written fields (mj_setConst),
        where one of them is an input of it, and clear the pending writes.

        Call it once after writing per-env model parameters of `env_ids`, before the next
        `step`, `reset`, `forward` or `set_free_body`; pass every env that was written.
        """
        ids = None if env_ids is None else self._ids(env_ids)
        self._commit(ids, self._take_pending())

    # -- the primitives of model writes -------------------------------------------------------
    @abc.abstractmethod
    def _field_array(self, name: str) -> Rows:
        """(N, ...) the writable per-env values of model field `name` in the backend's own
        storage, made per-env on first use.

        Raises:
          ValueError: a field the backend cannot give per-env values (the message says why).
        """

    def _masses_written(self, ids: Ids) -> None:
        """Called after `set_body_mass` wrote the masses of envs `ids`; nothing by default."""
        del ids

    @abc.abstractmethod
    def _commit(self, ids: Ids | None, pending: tuple[str, ...]) -> None:
        """`commit_model` of validated `ids` (all if None) and the `pending` fields, in the
        order first written (already cleared)."""

    # -- checkpoints ------------------------------------------------------------------------
    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """The integration state of every env and the per-env model parameters written so far."""

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict` of a backend of the same scene and size (its model parameters
        committed, pending writes cleared)."""
        self._load_state(state)
        self._take_pending()

    @abc.abstractmethod
    def _load_state(self, state: dict[str, Any]) -> None:
        """`load_state_dict`; the fields pending before it are in `_pending` (cleared after)."""

    # -- one env as plain MuJoCo objects (rendering, tests) -----------------------------------
    @abc.abstractmethod
    def env_model(self, env: int, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
        """Env `env`'s model with its per-env parameters (for rendering or any mj_ function);
        written into `model` if given, else a new one."""

    @abc.abstractmethod
    def env_data(self, env: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Env `env`'s whole MjData, current after the last step/reset/forward; written into
        `data` if given, else a new one."""

    # -- ids, rows and names --------------------------------------------------------------------
    def _ids(self, env_ids: torch.Tensor | np.ndarray | Sequence[int]) -> Ids:
        """Validated int64 env ids (any order, unique), in the backend's form (`_native_ids`).

        Raises:
          ValueError: not a 1-D integer array, or ids repeated.
          IndexError: an id outside [0, N).
        """
        ids = torch.as_tensor(
            np.asarray(env_ids) if not isinstance(env_ids, torch.Tensor) else env_ids
        )
        if ids.ndim != 1 or (ids.numel() and (ids.is_floating_point() or ids.dtype == torch.bool)):
            dtype = str(ids.dtype).removeprefix("torch.")
            raise ValueError(
                f"env_ids must be a 1-D integer array, got shape {tuple(ids.shape)} {dtype}"
            )
        if ids.numel():
            if ids.min() < 0 or ids.max() >= self.num_envs:
                bad = ids[(ids < 0) | (ids >= self.num_envs)][0]
                raise IndexError(f"env id {int(bad)} out of range [0, {self.num_envs})")
            if torch.unique(ids).numel() != ids.numel():
                raise ValueError("env_ids must be unique")
        return self._native_ids(ids)

    def _rows(
        self, values: torch.Tensor | np.ndarray, n: int, shape: tuple[int, ...], what: str
    ) -> Rows:
        """`values` as (n, *shape) float64 rows in the backend's form (`_values`); values of
        `shape` alone are broadcast to every row.

        Raises:
          ValueError: another shape (the message names `what`).
        """
        array = self._values(values)
        if tuple(array.shape) == shape:
            array = _broadcast(array, (n, *shape))
        if tuple(array.shape) != (n, *shape):
            raise ValueError(
                f"{what} must have shape ({n}, {', '.join(map(str, shape))}), "
                f"got {tuple(array.shape)}"
            )
        return array

    @abc.abstractmethod
    def _native_ids(self, ids: torch.Tensor) -> Ids:
        """Validated (n,) integer ids (a torch tensor where the caller's were) in the backend's
        form: int64, numpy or on the device."""

    @abc.abstractmethod
    def _values(self, values: torch.Tensor | np.ndarray) -> Rows:
        """`values` as float64 in the backend's form (numpy, or torch on the device)."""

    def _site_id(self, name: str) -> int:
        return named_id(self.model, "site", "sites", name)

    def _body_id(self, name: str) -> int:
        return named_id(self.model, "body", "bodies", name)

    def _free_joint(self, name: str) -> int:
        """Id of the free joint of body `name`."""
        body = self._body_id(name)
        m = self.model
        for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                return j
        raise ValueError(f"body {name!r} has no free joint")

    # -- the ordering rule ----------------------------------------------------------------------
    def _writable(self, name: str) -> Rows:
        """The per-env values of model field `name` (`_field_array`), marked written (for
        checkpoints) and pending."""
        values = self._field_array(name)
        self._written.add(name)
        self._mark_pending(name)
        return values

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
