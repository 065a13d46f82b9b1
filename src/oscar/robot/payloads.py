"""Payloads that hang off the Panda's flange: solid weights and the hollow "pitcher".

Both are bodies welded to a parent body (the flange by default), so they move with link7 and
add to the arm's dynamics. Their masses are set here and can be randomized per env later
(`oscar.sim.randomization`). Each payload carries a site at its control point, which tasks use
as the end-effector site of the backend.

Geometry conventions: a payload's own frame has its axis along local z. Weights hang along the
flange's +z (away from link7: with the tool pointing down, below the flange). The pitcher is a
hollow cylinder, base at its frame origin, axis along its local z, walls of boxes as the
original builds it (32 of them, `ORIGINAL_SLICES`).

Collision pieces and mass are separate choices for the pitcher: its wall can be built of fewer,
wider boxes (each box costs a narrowphase test against whatever rides inside), while its mass
distribution stays that of the original's 32-box construction (`mass_slices`). What rides
inside a closed pitcher (the trace ball) can be given the `CARGO_BIT`, so that it is tested
against the pitcher's parts only, the one thing it can touch.
"""

from __future__ import annotations

from typing import Literal

import mujoco
import numpy as np

from oscar.robot.panda import ENV_CONAFFINITY, ENV_CONTYPE, FLANGE

WeightShape = Literal["box", "sphere", "cylinder"]
_WEIGHT_RGBA = (0.2, 0.45, 0.85, 1.0)
_PITCHER_RGBA = (0.85, 0.55, 0.2, 1.0)

ORIGINAL_SLICES = 32
"""Wall boxes of the original's pitcher and cup (`docs/oscar-original.md`, section 2.1)."""
CARGO_BIT = 4
"""contype/conaffinity bit of what rides inside a closed payload: a geom with contype =
conaffinity = CARGO_BIT touches only the geoms whose contype has the bit (the parts of a pitcher
attached with `cargo=True`), neither the arm (`ARM_CONTYPE`) nor the world (`ENV_CONTYPE`)."""


def _parent(spec: mujoco.MjSpec, parent: str) -> mujoco.MjsBody:
    body = spec.body(parent)
    if body is None:
        names = [b.name for b in spec.bodies if b.name]
        raise KeyError(f"no body named {parent!r} to attach to; bodies: {names}")
    return body


def _check_positive(**values: float) -> None:
    for key, value in values.items():
        if not value > 0:
            raise ValueError(f"{key} must be positive, got {value}")


def attach_weight(
    spec: mujoco.MjSpec,
    shape: WeightShape = "box",
    size: tuple[float, ...] = (0.0275, 0.0275, 0.02),
    mass: float = 0.5,
    name: str = "weight",
    parent: str = FLANGE,
) -> mujoco.MjsBody:
    """Weld a solid weight under the parent body (its top face at the parent's origin).

    Args:
      spec: the scene spec.
      shape: "box" (size = half-extents x, y, z), "sphere" (size = (radius,)) or "cylinder"
        (size = (radius, half-length)).
      size: MuJoCo geom size, in m.
      mass: kg; the compiler gives it the inertia of the uniform solid.
      name: body name; its geom is `<name>_geom` and its control-point site `<name>_site`, at the
        weight's centre.
      parent: body to weld to.

    Returns:
      The new body.
    """
    types = {
        "box": (mujoco.mjtGeom.mjGEOM_BOX, 3),
        "sphere": (mujoco.mjtGeom.mjGEOM_SPHERE, 1),
        "cylinder": (mujoco.mjtGeom.mjGEOM_CYLINDER, 2),
    }
    if shape not in types:
        raise ValueError(f"unknown weight shape {shape!r}; valid: {sorted(types)}")
    geom_type, nsize = types[shape]
    if len(size) != nsize:
        raise ValueError(f"a {shape} weight needs {nsize} size values, got {len(size)}: {size}")
    _check_positive(mass=mass, **{f"size[{i}]": s for i, s in enumerate(size)})
    offset = size[0] if shape == "sphere" else size[-1]  # half-height along z
    body = _parent(spec, parent).add_body(name=name, pos=[0.0, 0.0, offset])
    body.add_geom(
        name=f"{name}_geom",
        type=geom_type,
        size=[*size, *([0.0] * (3 - nsize))],
        mass=mass,
        rgba=list(_WEIGHT_RGBA),
        contype=ENV_CONTYPE,
        conaffinity=ENV_CONAFFINITY,
    )
    body.add_site(name=f"{name}_site", size=[0.004, 0.0, 0.0])
    return body


def attach_pitcher(
    spec: mujoco.MjSpec,
    radius: float = 0.05,
    height: float = 0.18,
    wall: float = 0.005,
    mass: float = 0.5,
    lid: bool = False,
    slices: int = ORIGINAL_SLICES,
    name: str = "pitcher",
    parent: str = FLANGE,
    pos: tuple[float, float, float] | None = None,
    quat: tuple[float, float, float, float] | None = None,
    mass_slices: int | None = None,
    cargo: bool = False,
) -> mujoco.MjsBody:
    """Weld a hollow cylinder (a base disk, `slices` wall boxes, optionally a lid) to a body.

    The mass is split evenly over the parts of a pitcher of `mass_slices` wall boxes, as the
    original splits it over its 32 boxes, its base and its lid: the parts themselves carry that
    split when `mass_slices` is `slices` (or None), otherwise the body gets the mass, centre of
    mass and inertia of the `mass_slices` construction as an explicit inertial, whatever the
    boxes the wall is built of. By default the pitcher is mounted with its side against the
    flange: its axis is perpendicular to the flange's z axis (along the flange's -x), its
    mid-height on the flange axis, `radius + wall` beyond the flange, which is where the
    original's link7 mount puts it.

    The k-th wall box, of half-sizes (wall/2, pi (radius + wall) / slices, height/2) as the
    original's, is centred at angle 2 pi k / slices, radius + wall/2 from the axis and yawed by
    that angle: the wall's inner faces form a regular `slices`-gon with inradius `radius`,
    closed (neighbouring boxes overlap at the inner face for any count >= 3).

    Args:
      spec: the scene spec.
      radius: inner radius (m).
      height: wall height (m).
      wall: wall, base and lid thickness (m).
      mass: total mass (kg).
      lid: close the top (trace carries a closed pitcher with a ball inside; pour an open one).
      slices: number of wall boxes around the circle.
      name: body name; geoms are `<name>_base`, `<name>_wall<k>`, `<name>_lid`; the site
        `<name>_site` marks the control point on the axis at mid-height, `<name>_mouth` the
        centre of the open end.
      parent: body to weld to.
      pos, quat: the pitcher frame in the parent frame; default is the side mount above.
      mass_slices: wall boxes of the construction whose mass distribution the pitcher has
        (None: `slices`).
      cargo: let geoms of the `CARGO_BIT` (what rides inside) touch the pitcher's parts.

    Returns:
      The new body.
    """
    _check_positive(radius=radius, height=height, wall=wall, mass=mass)
    mass_slices = slices if mass_slices is None else mass_slices
    if min(slices, mass_slices) < 3:
        raise ValueError(f"slices and mass_slices must be at least 3, got {slices}, {mass_slices}")
    if pos is None:
        pos = (height / 2, 0.0, radius + wall)
    if quat is None:  # rotate local z onto the parent's -x: -90 deg about y
        quat = (np.cos(-np.pi / 4), 0.0, np.sin(-np.pi / 4), 0.0)
    body = _parent(spec, parent).add_body(name=name, pos=list(pos), quat=list(quat))
    contype = ENV_CONTYPE | CARGO_BIT if cargo else ENV_CONTYPE
    _pitcher_parts(body, name, radius, height, wall, mass, lid, slices, contype)
    if mass_slices != slices:
        inertial = _pitcher_inertial(radius, height, wall, mass, lid, mass_slices)
        body.explicitinertial = True
        body.mass, body.ipos, body.iquat, body.inertia = inertial
    body.add_site(name=f"{name}_site", pos=[0.0, 0.0, height / 2], size=[0.004, 0.0, 0.0])
    body.add_site(name=f"{name}_mouth", pos=[0.0, 0.0, height], size=[0.004, 0.0, 0.0])
    return body


def _pitcher_parts(
    body: mujoco.MjsBody,
    name: str,
    radius: float,
    height: float,
    wall: float,
    mass: float,
    lid: bool,
    slices: int,
    contype: int,
) -> None:
    """The base, the `slices` wall boxes and the lid of `attach_pitcher`, each of an equal share
    of `mass`."""
    nparts = slices + 1 + int(lid)
    part_mass = mass / nparts
    common = dict(contype=contype, conaffinity=ENV_CONAFFINITY, rgba=list(_PITCHER_RGBA))
    outer = radius + wall
    body.add_geom(
        name=f"{name}_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[outer, wall / 2, 0.0],
        pos=[0.0, 0.0, -wall / 2],
        mass=part_mass,
        **common,
    )
    # each wall box spans its arc: half-width pi (r + t) / N, as the original's 2 pi (r + t) / N
    half_width = np.pi * outer / slices
    for k in range(slices):
        angle = 2 * np.pi * k / slices
        body.add_geom(
            name=f"{name}_wall{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[wall / 2, half_width, height / 2],
            pos=[
                (radius + wall / 2) * np.cos(angle),
                (radius + wall / 2) * np.sin(angle),
                height / 2,
            ],
            quat=[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)],
            mass=part_mass,
            **common,
        )
    if lid:
        body.add_geom(
            name=f"{name}_lid",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[outer, wall / 2, 0.0],
            pos=[0.0, 0.0, height + wall / 2],
            mass=part_mass,
            **common,
        )


def _pitcher_inertial(
    radius: float, height: float, wall: float, mass: float, lid: bool, slices: int
) -> tuple[float, list[float], list[float], list[float]]:
    """Mass (kg), centre of mass (m), principal-axes orientation and principal inertia (kg m^2)
    of the pitcher of `slices` wall boxes, in the pitcher frame, as MuJoCo's compiler computes
    them from its parts."""
    ref = mujoco.MjSpec()
    ref.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    body = ref.worldbody.add_body(name="pitcher")
    body.add_freejoint()
    _pitcher_parts(body, "pitcher", radius, height, wall, mass, lid, slices, ENV_CONTYPE)
    model = ref.compile()
    i = model.body("pitcher").id
    return (
        float(model.body_mass[i]),
        model.body_ipos[i].tolist(),
        model.body_iquat[i].tolist(),
        model.body_inertia[i].tolist(),
    )
