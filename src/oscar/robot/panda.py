"""The Franka Emika Panda, built in code as a `mujoco.MjSpec`.

Kinematics and identified inertials are Menagerie's `franka_emika_panda` values, limits are
Franka's datasheet values as the original OSCAR used them (`docs/panda.md`). No meshes:
each link gets primitive capsules roughly the size of the real link, which both collide and
render. No fingers (the original OSCAR arm has none).

Frames: every joint is a hinge about its body's local z axis. The flange body sits 0.107 m along
link7's z axis, yawed as the Franka hand mount; the end-effector site ``ee`` is on the flange.
Tools and payloads hang off the flange (see `oscar.robot.payloads`).

Collision filtering: the arm never collides with itself; it collides with everything built with
`ENV_CONTYPE` / `ENV_CONAFFINITY` (tables, pucks, cups, particles).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

NUM_JOINTS = 7
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, NUM_JOINTS + 1))
LINK_NAMES = tuple(f"link{i}" for i in range(NUM_JOINTS + 1))
FLANGE = "flange"
EE_SITE = "ee"

# contype/conaffinity bits: arm geoms (contype 2, conaffinity 1) never touch each other
# ((2 & 1) == 0) but touch world objects (contype 1, conaffinity 3) both ways.
ARM_CONTYPE, ARM_CONAFFINITY = 2, 1
ENV_CONTYPE, ENV_CONAFFINITY = 1, 3

JOINT_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])  # rad
JOINT_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])  # rad
TORQUE_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # N m
VELOCITY_LIMIT = np.array([2.6180, 2.6180, 2.6180, 2.6180, 3.1416, 3.1416, 3.1416])  # rad/s

HOME_QPOS = np.array([0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853])  # Menagerie home
DEFAULT_QPOS = {  # the original OSCAR's task default poses (tool pointing down)
    "trace": np.array([0.0, 0.1963, 0.0, -2.6180, 0.0, 2.9416, 0.7854]),
    "pretrain": np.array([0.0, 0.1963, 0.0, -2.6180, 0.0, 2.9416, 0.7854]),
    "push": np.array([0.0, 0.0, 0.0, -2.6180, 0.0, 2.9416, 0.7854]),
    "pour": np.array([0.0, 0.1963, 0.0, -2.6180, 0.0, 3.3416, 0.7854]),
}

# body, parent, pos, quat (w x y z, normalised by the compiler)
_CHAIN = (
    ("link1", "link0", (0.0, 0.0, 0.333), (1.0, 0.0, 0.0, 0.0)),
    ("link2", "link1", (0.0, 0.0, 0.0), (1.0, -1.0, 0.0, 0.0)),
    ("link3", "link2", (0.0, -0.316, 0.0), (1.0, 1.0, 0.0, 0.0)),
    ("link4", "link3", (0.0825, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)),
    ("link5", "link4", (-0.0825, 0.384, 0.0), (1.0, -1.0, 0.0, 0.0)),
    ("link6", "link5", (0.0, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)),
    ("link7", "link6", (0.088, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)),
)
FLANGE_POS = (0.0, 0.0, 0.107)
FLANGE_QUAT = (0.3826834, 0.0, 0.0, 0.9238795)

# identified inertials: mass (kg), COM (m, body frame), Ixx Iyy Izz Ixy Ixz Iyz (kg m^2, at COM)
_INERTIALS = {
    "link0": (
        0.629769,
        (-0.041018, -0.00014, 0.049974),
        (0.00315, 0.00388, 0.004285, 8.2904e-7, 0.00015, 8.2299e-6),
    ),
    "link1": (
        4.970684,
        (0.003875, 0.002081, -0.04762),
        (0.70337, 0.70661, 0.0091170, -0.00013900, 0.0067720, 0.019169),
    ),
    "link2": (
        0.646926,
        (-0.003141, -0.02872, 0.003495),
        (0.0079620, 2.8110e-2, 2.5995e-2, -3.925e-3, 1.0254e-2, 7.04e-4),
    ),
    "link3": (
        3.228604,
        (2.7518e-2, 3.9252e-2, -6.6502e-2),
        (3.7242e-2, 3.6155e-2, 1.083e-2, -4.761e-3, -1.1396e-2, -1.2805e-2),
    ),
    "link4": (
        3.587895,
        (-5.317e-2, 1.04419e-1, 2.7454e-2),
        (2.5853e-2, 1.9552e-2, 2.8323e-2, 7.796e-3, -1.332e-3, 8.641e-3),
    ),
    "link5": (
        1.225946,
        (-1.1953e-2, 4.1065e-2, -3.8437e-2),
        (3.5549e-2, 2.9474e-2, 8.627e-3, -2.117e-3, -4.037e-3, 2.29e-4),
    ),
    "link6": (
        1.666555,
        (6.0149e-2, -1.4117e-2, -1.0517e-2),
        (1.964e-3, 4.354e-3, 5.433e-3, 1.09e-4, -1.158e-3, 3.41e-4),
    ),
    "link7": (
        0.735522,
        (1.0517e-2, -4.252e-3, 6.1597e-2),
        (1.2516e-2, 1.0027e-2, 4.815e-3, -4.28e-4, -1.196e-3, -7.41e-4),
    ),
}

# collision/visual capsules per link, (from, to, radius) in the link frame (m): the shell of
# the real link, from the joint housing to the next link's origin.
_CAPSULES = {
    "link0": (((0, 0, 0.03), (0, 0, 0.13), 0.07), ((-0.09, 0, 0.03), (0, 0, 0.03), 0.06)),
    "link1": (((0, 0, -0.19), (0, 0, -0.02), 0.06),),
    "link2": (((0, 0, -0.06), (0, 0, 0.06), 0.06), ((0, 0, 0), (0, -0.2, 0), 0.06)),
    "link3": (((0, 0, -0.1), (0, 0, 0), 0.06), ((0, 0, 0), (0.08, 0, 0), 0.055)),
    "link4": (((0, 0, -0.06), (0, 0, 0.06), 0.055), ((0, 0, 0), (-0.08, 0.1, 0), 0.055)),
    "link5": (((0, 0, -0.25), (0, 0, 0), 0.05), ((0, 0.08, -0.26), (0, 0, -0.26), 0.04)),
    "link6": (((0, 0, -0.04), (0, 0, 0.02), 0.05), ((0, 0, 0), (0.088, 0, 0), 0.045)),
    "link7": (((0, 0, 0), (0, 0, 0.08), 0.045),),
}
_ARM_RGBA = (0.92, 0.92, 0.95, 1.0)
_JOINT_RGBA = (0.25, 0.25, 0.3, 1.0)


@dataclass
class PandaConfig:
    """How to build the arm and its scene options."""

    actuation: Literal["torque", "position"] = "torque"
    """"torque": one motor per joint (gear 1, ctrl = joint torque in N m, clipped to the torque
    limits). "position": a position servo per joint (ctrl = joint target in rad)."""
    servo_kp: float = 400.0
    """Position-servo stiffness (N m/rad), the original's 400. Only for actuation="position"."""
    servo_dampratio: float = 1.0
    """Position-servo damping as a ratio of critical damping: kv_i = 2 zeta sqrt(kp M_ii) with
    the arm's joint inertia M_ii at `servo_reference_qpos`. The original used kd equal to the
    randomized joint damping (0.001-0.1), which is badly underdamped; we use 1. (MuJoCo's own
    `dampratio` takes M at qpos0, the arm pointing straight up, which leaves joints 1 and 3 at a
    ratio near 0.15 in the folded task poses.)"""
    servo_reference_qpos: tuple[float, ...] = field(
        default_factory=lambda: tuple(DEFAULT_QPOS["trace"])
    )
    """(7,) rad pose whose joint inertia sets the servo damping (the tasks' default pose)."""
    gravcomp: bool = False
    """Let MuJoCo cancel gravity on the arm and whatever is attached to it (`gravcomp`), as the
    original disables gravity for its position-controlled baselines. Payloads attached later
    inherit it through `set_gravcomp`."""
    timestep: float = 0.005
    """Physics timestep (s). With 4 substeps per policy step the policy runs at 50 Hz."""
    integrator: Literal["implicitfast", "euler", "implicit", "rk4"] = "implicitfast"
    """MuJoCo integrator. implicitfast integrates joint damping and servo damping implicitly."""
    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Position of link0 in the world (m)."""
    floor: bool = True
    """Add a ground plane at z = 0."""
    joint_damping: float = 0.0
    """Default joint damping (N m s/rad); tasks randomize it per env."""
    joint_frictionloss: float = 0.0
    """Default joint dry friction (N m); tasks randomize it per env."""
    joint_armature: float = 0.0
    """Default joint armature (kg m^2); tasks randomize it per env."""
    offscreen_size: tuple[int, int] = field(default=(640, 480))
    """Offscreen framebuffer (width, height) in pixels, the largest video frame."""


_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def build_panda(config: PandaConfig | None = None) -> mujoco.MjSpec:
    """A fresh spec with the world options, a floor, a light, a camera and the Panda.

    Tasks compose their scenes by adding bodies to the returned spec (`spec.worldbody`) and
    payloads to the flange (`spec.body("flange")`) before compiling.

    Args:
      config: build options; defaults to a torque-controlled arm at the origin.

    Returns:
      The spec, not yet compiled.
    """
    cfg = config or PandaConfig()
    if cfg.actuation not in ("torque", "position"):
        raise ValueError(f"unknown actuation {cfg.actuation!r}; valid: 'torque', 'position'")
    if cfg.integrator not in _INTEGRATORS:
        raise ValueError(f"unknown integrator {cfg.integrator!r}; valid: {sorted(_INTEGRATORS)}")
    if cfg.timestep <= 0:
        raise ValueError(f"timestep must be positive, got {cfg.timestep}")

    spec = mujoco.MjSpec()
    spec.modelname = "panda"
    # links carry explicit inertials; payload bodies without one get theirs from their geoms
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # joint ranges in rad
    spec.option.timestep = cfg.timestep
    spec.option.integrator = _INTEGRATORS[cfg.integrator]
    spec.visual.global_.offwidth, spec.visual.global_.offheight = cfg.offscreen_size
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    world = spec.worldbody
    if cfg.floor:
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05],
            rgba=[0.55, 0.6, 0.65, 1.0],
            contype=ENV_CONTYPE,
            conaffinity=ENV_CONAFFINITY,
        )
    world.add_light(name="top", pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0], castshadow=False)
    base = np.asarray(cfg.base_pos)
    add_lookat_camera(spec, "front", base + (1.3, -1.5, 0.95), base + (0.25, 0.0, 0.4))

    bodies = {"link0": world.add_body(name="link0", pos=list(cfg.base_pos))}
    for name, parent, pos, quat in _CHAIN:
        bodies[name] = bodies[parent].add_body(name=name, pos=list(pos), quat=list(quat))
    for i, name in enumerate(LINK_NAMES):
        body = bodies[name]
        mass, com, (ixx, iyy, izz, ixy, ixz, iyz) = _INERTIALS[name]
        body.explicitinertial = True
        body.mass = mass
        body.ipos = list(com)
        body.fullinertia = [ixx, iyy, izz, ixy, ixz, iyz]
        for k, (start, end, radius) in enumerate(_CAPSULES[name]):
            body.add_geom(
                name=f"{name}_c{k}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[float(x) for x in (*start, *end)],
                size=[radius, 0.0, 0.0],
                rgba=list(_JOINT_RGBA if k else _ARM_RGBA),
                contype=ARM_CONTYPE,
                conaffinity=ARM_CONAFFINITY,
            )
        if i == 0:
            continue
        body.add_joint(
            name=JOINT_NAMES[i - 1],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0.0, 0.0, 1.0],
            range=[JOINT_LOWER[i - 1], JOINT_UPPER[i - 1]],
            damping=cfg.joint_damping,
            frictionloss=cfg.joint_frictionloss,
            armature=cfg.joint_armature,
        )
    flange = bodies["link7"].add_body(name=FLANGE, pos=list(FLANGE_POS), quat=list(FLANGE_QUAT))
    flange.add_site(name=EE_SITE, size=[0.005, 0.0, 0.0], rgba=[1.0, 0.3, 0.1, 1.0])

    if cfg.actuation == "position":
        servo_kv = 2.0 * cfg.servo_dampratio * np.sqrt(cfg.servo_kp * _joint_inertia(spec, cfg))
    for i, joint in enumerate(JOINT_NAMES):
        act = spec.add_actuator(name=f"act{i + 1}", target=joint)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        limit = TORQUE_LIMIT[i]
        if cfg.actuation == "torque":
            act.set_to_motor()
            act.ctrlrange = [-limit, limit]
        else:
            act.set_to_position(kp=cfg.servo_kp, kv=float(servo_kv[i]))
            act.ctrlrange = [JOINT_LOWER[i], JOINT_UPPER[i]]
        act.ctrllimited = True
        act.forcerange = [-limit, limit]
        act.forcelimited = True
    if cfg.gravcomp:
        set_gravcomp(spec, "link0")
    return spec


def _joint_inertia(spec: mujoco.MjSpec, cfg: PandaConfig) -> np.ndarray:
    """(7,) kg m^2 diagonal of the arm's joint-space inertia at the servo reference pose."""
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = cfg.servo_reference_qpos
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return np.diag(full)[:7].copy()


def add_lookat_camera(
    spec: mujoco.MjSpec, name: str, pos: np.ndarray, target: np.ndarray
) -> mujoco.MjsCamera:
    """Add a fixed world camera at `pos` (m) looking at `target` (m), world z up in the image."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return spec.worldbody.add_camera(name=name, pos=list(pos), xyaxes=[*right, *up])


def set_gravcomp(spec: mujoco.MjSpec, root: str = "link0", value: float = 1.0) -> None:
    """Set `gravcomp` on a body and all its descendants (1 cancels gravity on them).

    Call it again after attaching payloads so that they are compensated too.
    """
    stack = [spec.body(root)]
    if stack[0] is None:
        raise KeyError(f"no body named {root!r} in the spec")
    while stack:
        body = stack.pop()
        body.gravcomp = value
        stack.extend(body.bodies)


def arm_mass(model: mujoco.MjModel) -> float:
    """Total mass (kg) of link1..link7, the moving links."""
    ids = [model.body(name).id for name in LINK_NAMES[1:]]
    return float(model.body_mass[ids].sum())
