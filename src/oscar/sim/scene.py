"""The scene a MuJoCo backend simulates, prepared the same way for every backend: the sensors it
adds (net contact forces, the validity flags'), the compiled model, the arm in it, and which
model fields MuJoCo derives constants from.

`prepare_scene` is the first step of every backend's constructor: it copies the caller's spec,
adds the sensors, compiles it and finds the arm the views describe (`SceneArm`).

The validity flags (`oscar.sim.backend`'s docstring says what they mean) come from sensors added
here: which bodies are which comes from the scene (`validity_bodies`):

- static: the bodies without a joint on their path to the world (the world's own geoms: floor,
  stand, table; the robot base link0; static bodies such as the push tiles);
- arm: link1 .. link7 and every body welded below them, except the declared payloads
  (`payload_bodies`: the pitcher, the pusher weight) and what is welded below those;

so the task's own contacts (the ball in the pitcher, the particles, the puck under the weight)
never set a flag. `add_validity_sensors` adds one `jointlimitfrc` per limited arm joint and one
`contact` sensor (the largest force, world frame) per (arm body, static body) pair whose geoms
can collide; a flag is set where one of them read non-zero in a substep.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from oscar.robot.panda import JOINT_NAMES, LINK_NAMES

# contact sensor intprm[0..2]: data = force (bit 1); reduce = maxforce (2) or netforce (3); one
# result
_CONTACT_FORCE, _REDUCE_MAXFORCE, _REDUCE_NETFORCE = 2, 2, 3

VALIDITY_PREFIX = "validity_"
"""Name prefix of the sensors `add_validity_sensors` adds."""

SETCONST_INPUTS = frozenset(getattr(mujoco.MjModel, "_setconst_inputs", ()))
"""The model fields mj_setConst reads, as MuJoCo lists them (`Batch.expand`'s documentation);
empty where this MuJoCo does not list them (then every field counts as one)."""


def is_setconst_input(name: str) -> bool:
    """Whether mj_setConst reads model field `name`, so that a commit reruns it after a write:
    the fields in `SETCONST_INPUTS` and the MjOption fields ("opt.<name>")."""
    return name.startswith("opt.") or not SETCONST_INPUTS or name in SETCONST_INPUTS


# -- net contact forces ---------------------------------------------------------------------------
def add_contact_sensors(spec: mujoco.MjSpec, bodies: Sequence[str]) -> None:
    """Add to `spec` (in place) the net-contact-force sensor `contact_<body>` that
    `MujocoViews.contact_force` reads, on each of `bodies`.

    Raises:
      KeyError: a body that is not in the scene (the message lists the bodies).
    """
    body_names = {b.name for b in spec.bodies}
    for name in bodies:
        if name not in body_names:
            raise KeyError(
                f"contact body {name!r} is not in the scene; bodies: {sorted(body_names - {''})}"
            )
        sensor = spec.add_sensor(
            name=f"contact_{name}",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=name,
        )
        sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = _CONTACT_FORCE, _REDUCE_NETFORCE, 1


# -- the validity flags' sensors ------------------------------------------------------------------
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
        raise KeyError(
            f"payload bodies {unknown} are not in the scene; bodies: {[n for n in names if n]}"
        )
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
    explicit = {
        frozenset((int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])))
        for g1, g2 in zip(m.pair_geom1, m.pair_geom2, strict=True)
    }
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


# -- the scene's names and its arm ----------------------------------------------------------------
def named_id(model: mujoco.MjModel, kind: str, plural: str, name: str) -> int:
    """Id of the model's `kind` ("site", "body", "sensor") named `name`.

    Raises:
      KeyError: there is none (the message lists the `plural` there are).
    """
    lookup = getattr(model, kind)
    try:
        return lookup(name).id
    except KeyError:
        names = [lookup(i).name for i in range(getattr(model, f"n{kind}"))]
        raise KeyError(f"no {kind} named {name!r}; {plural}: {names}") from None


def in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether `body` is `root` or welded/jointed somewhere below it."""
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return root == 0


@dataclass(frozen=True)
class SceneArm:
    """The arm in a compiled scene, as the views need it."""

    joint_ids: np.ndarray
    """(7,) int64 ids of the arm's joints, JOINT_NAMES order (the scene's first 7 qpos and
    dofs)."""
    link_ids: np.ndarray
    """(7,) int64 ids of the bodies the joints move (link1 .. link7)."""
    ee: int
    """Id of the end-effector site (on link7 or a body welded below it)."""
    home_qpos: np.ndarray
    """(7,) rad float64 pose a diverged env is reset to."""


def find_arm(model: mujoco.MjModel, ee_site: str, home_qpos: np.ndarray | None) -> SceneArm:
    """Check that `model` has the arm the views describe and find it (`home_qpos`: the model's
    qpos0 if None).

    Raises:
      ValueError: the arm's joints are not the first 7 qpos and dofs, the scene has fewer than
        7 actuators, the site is not on link7 or below it, or `home_qpos` is not (7,).
      KeyError: no site named `ee_site`.
    """
    m = model
    joint_ids = np.array([m.joint(n).id for n in JOINT_NAMES])
    if not (
        np.array_equal(m.jnt_qposadr[joint_ids], np.arange(7))
        and np.array_equal(m.jnt_dofadr[joint_ids], np.arange(7))
    ):
        raise ValueError("the arm's joints must be the scene's first 7 qpos and dofs")
    if m.nu < 7:
        raise ValueError(f"the scene needs the arm's 7 actuators, it has {m.nu}")
    link_ids = np.array([m.body(n).id for n in LINK_NAMES[1:]])  # body of joint i
    ee = named_id(m, "site", "sites", ee_site)
    if not in_subtree(m, int(m.site_bodyid[ee]), int(link_ids[-1])):
        raise ValueError(f"ee site {ee_site!r} must be on link7 or a body welded below it")
    home = np.array(m.qpos0[:7] if home_qpos is None else home_qpos, dtype=np.float64)
    if home.shape != (7,):
        raise ValueError(f"home_qpos must have shape (7,), got {home.shape}")
    return SceneArm(joint_ids, link_ids, ee, home)


@dataclass(frozen=True)
class PreparedScene:
    """What `prepare_scene` made of a caller's spec."""

    spec: mujoco.MjSpec
    """The backend's own copy of the spec, with the added sensors."""
    model: mujoco.MjModel
    """`spec` compiled: the nominal model."""
    contact_bodies: tuple[str, ...]
    """The bodies `add_contact_sensors` put a sensor on."""
    validity: ValiditySensors
    """The validity flags' sensors."""
    arm: SceneArm
    """The arm in `model`."""


def prepare_scene(
    spec: mujoco.MjSpec,
    ee_site: str,
    contact_bodies: Sequence[str],
    payload_bodies: Sequence[str],
    home_qpos: np.ndarray | None,
    nsample: int = 0,
) -> PreparedScene:
    """Copy `spec` (the caller's is not modified), add the contact sensors of `contact_bodies`
    and the validity sensors (`nsample` history samples each; `add_validity_sensors`), compile
    it and find the arm (`find_arm`).

    Raises:
      KeyError: a contact or payload body, or the ee site, that is not in the scene.
      ValueError: the scene lacks the arm the views describe (`find_arm`).
    """
    spec = spec.copy()
    contact_bodies = tuple(contact_bodies)
    add_contact_sensors(spec, contact_bodies)
    validity = add_validity_sensors(spec, payload_bodies, nsample=nsample)
    model = spec.compile()
    return PreparedScene(spec, model, contact_bodies, validity, find_arm(model, ee_site, home_qpos))
