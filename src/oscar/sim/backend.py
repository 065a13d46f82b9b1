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

Validity flags: every `step` also says, per env, whether a constraint the arm's rigid-body
dynamics do not contain acted on the arm in any of its substeps: `arm_limit_hit` (an arm joint
pushed by its limit) and `arm_world_contact` (an arm body touching the static world). Which
bodies are which comes from the scene (`validity_bodies`):

- static: the bodies without a joint on their path to the world (the world's own geoms: floor,
  stand, table; the robot base link0; static bodies such as the push tiles);
- arm: link1 .. link7 and every body welded below them, except the declared payloads
  (`payload_bodies`: the pitcher, the pusher weight) and what is welded below those;

so the task's own contacts (the ball in the pitcher, the particles, the puck under the weight)
never set a flag. Both flags come from sensors the backend adds to the scene
(`add_validity_sensors`): one `jointlimitfrc` per limited arm joint and one `contact` sensor
(the largest force, world frame) per (arm body, static body) pair whose geoms can collide; a
flag is set where one of them read non-zero in a substep.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch

from oscar.robot.panda import JOINT_NAMES, LINK_NAMES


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


# -- the validity flags' sensors, shared by every backend -----------------------------------------
# contact sensor intprm: data = force (bit 1), reduce = maxforce (2), one result
_CONTACT_FORCE, _REDUCE_MAXFORCE = 2, 2

VALIDITY_PREFIX = "validity_"
"""Name prefix of the sensors `add_validity_sensors` adds."""


@dataclass(frozen=True)
class ValidityBodies:
    """Which bodies of a scene the validity flags look at (`validity_bodies`), by body id."""

    arm: tuple[int, ...]
    """link1 .. link7 and the bodies welded below them, without the payloads."""
    static: tuple[int, ...]
    """Bodies without a joint on their path to the world (the world body 0 included)."""
    pairs: tuple[tuple[int, int], ...]
    """(arm body, static body) pairs with geoms that can collide (contype/conaffinity, or an
    explicit contact pair)."""
    limited_joints: tuple[int, ...]
    """Joint ids of the arm joints that have limits."""


def validity_bodies(model: mujoco.MjModel, payload_bodies: Sequence[str] = ()) -> ValidityBodies:
    """The arm bodies, the static bodies and the pairs of them that can touch, in `model`.

    Args:
      model: a scene built around the Panda (`oscar.robot.panda.build_panda`).
      payload_bodies: bodies welded to the arm that are part of the task (payloads), excluded
        from the arm with every body welded below them.

    Raises:
      KeyError: a payload body that is not in the scene (the message lists the bodies).
    """
    m = model
    names = [m.body(i).name for i in range(m.nbody)]
    unknown = [name for name in payload_bodies if name not in names]
    if unknown:
        raise KeyError(f"payload bodies {unknown} are not in the scene; bodies: "
                       f"{[n for n in names if n]}")  # fmt: skip
    payloads = {names.index(name) for name in payload_bodies}
    links = {m.body(name).id for name in LINK_NAMES[1:]}

    static, arm = [], []
    for body in range(m.nbody):
        chain = [body]  # the body and its ancestors, up to the world
        while chain[-1] > 0:
            chain.append(int(m.body_parentid[chain[-1]]))
        if not any(m.body_jntnum[b] for b in chain):
            static.append(body)
            continue
        link = next((i for i, b in enumerate(chain) if b in links), None)
        if link is None:
            continue
        welded = chain[:link]  # the body and its ancestors below the link
        if not any(m.body_jntnum[b] for b in welded) and not payloads & set(welded):
            arm.append(body)
    geoms = {b: np.flatnonzero(m.geom_bodyid == b) for b in (*arm, *static)}
    explicit = {frozenset((int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])))
                for g1, g2 in zip(m.pair_geom1, m.pair_geom2, strict=True)}  # fmt: skip
    pairs = []
    for a in arm:
        for s in static:
            ga, gs = geoms[a], geoms[s]
            if not ga.size or not gs.size:
                continue
            touch = (m.geom_contype[ga][:, None] & m.geom_conaffinity[gs][None, :]) | (
                m.geom_contype[gs][None, :] & m.geom_conaffinity[ga][:, None]
            )
            if touch.any() or frozenset((a, s)) in explicit:
                pairs.append((a, s))
    joints = tuple(m.joint(name).id for name in JOINT_NAMES if m.jnt_limited[m.joint(name).id])
    return ValidityBodies(tuple(arm), tuple(static), tuple(pairs), joints)


@dataclass(frozen=True)
class ValiditySensors:
    """The sensors `add_validity_sensors` added, by name."""

    limits: tuple[str, ...]
    """One `jointlimitfrc` sensor per limited arm joint (N m, dim 1)."""
    contacts: tuple[str, ...]
    """One `contact` sensor per (arm body, static body) pair: the force of the pair's contact
    with the largest normal force (N, world frame, dim 3), zero without one."""


def add_validity_sensors(
    spec: mujoco.MjSpec, payload_bodies: Sequence[str] = (), nsample: int = 0
) -> ValiditySensors:
    """Add the sensors of the validity flags to `spec` (see the module docstring).

    Args:
      spec: the scene, modified in place (a backend's own copy). Bodies of a pair without a
        name are named `validity_body<id>`.
      payload_bodies: see `validity_bodies`.
      nsample: samples of each sensor's MuJoCo history buffer (0: none): a backend that steps
        several substeps in one call reads the values of each substep from it.
    """
    model = spec.compile()
    found = validity_bodies(model, payload_bodies)
    by_id = {body.id: body for body in spec.bodies}  # ids of the compiled model

    def name(body: int) -> str:
        if not by_id[body].name:
            by_id[body].name = f"{VALIDITY_PREFIX}body{body}"
        return by_id[body].name

    limits, contacts = [], []
    for joint in found.limited_joints:
        sensor = spec.add_sensor(
            name=f"{VALIDITY_PREFIX}limit_{model.joint(joint).name}",
            type=mujoco.mjtSensor.mjSENS_JOINTLIMITFRC,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=model.joint(joint).name,
        )
        sensor.nsample = nsample
        limits.append(sensor.name)
    for arm, static in found.pairs:
        sensor = spec.add_sensor(
            name=f"{VALIDITY_PREFIX}contact_{name(arm)}_{name(static)}",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=name(arm),
            reftype=mujoco.mjtObj.mjOBJ_BODY,
            refname=name(static),
        )
        sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = _CONTACT_FORCE, _REDUCE_MAXFORCE, 1
        sensor.nsample = nsample
        contacts.append(sensor.name)
    return ValiditySensors(tuple(limits), tuple(contacts))
