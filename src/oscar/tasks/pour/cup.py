"""The pour task's cup and particles: building them, resizing the cup per env, packing the balls.

The cup is a free body: a base disk and `slices` wall boxes around it (the pitcher's
construction, `oscar.robot.payloads.attach_pitcher`), open at the top, so it can be filled,
missed and knocked over. Its frame origin is the centre of the base disk, its axis local z; the
rim is `height` above the origin, the inner floor `wall / 2` above it (the original's cup base).

Per-env sizes by geometry scaling. Every env steps the one compiled model, with the cup's
geometry fields expanded per env (`SimBackend.model_field`) and rewritten at every reset:

- `geom_size`, `geom_pos` of the base and the walls (the shapes themselves);
- `geom_rbound`, `geom_aabb` (the broadphase's bounding sphere and the narrowphase box filter);
- `bvh_aabb` of the cup body (the midphase bounding-volume tree, in the body's inertial frame:
  leaves are the geoms' boxes, every inner node the union of its children, as the compiler
  builds it);
- `body_ipos`, `body_iquat`, `body_inertia` (the centre of mass and inertia of the resized
  cup, in closed form; the mass is fixed), followed by `commit_model`.

`cup_fields` computes all of them in closed form; the tests check them against a cup compiled at
the same size. Per-env models (`Batch.set_models`) are the other way to give envs different
shapes, but they exclude expanded fields, which the framework's joint randomization uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from oscar.robot.panda import ENV_CONAFFINITY, ENV_CONTYPE
from oscar.sim.backend import SimBackend

_CUP_RGBA = (0.25, 0.55, 0.85, 1.0)
_BALL_RGBA = (0.85, 0.15, 0.2, 1.0)


def add_cup(
    spec: mujoco.MjSpec,
    radius: float,
    height: float,
    wall: float = 0.005,
    mass: float = 1.0,
    slices: int = 32,
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    name: str = "cup",
) -> mujoco.MjsBody:
    """Add the open cup as a free body (geoms `<name>_base`, `<name>_wall<k>`).

    Args:
      spec: the scene spec.
      radius: m inner radius.
      height: m rim height above the frame origin (the base disk's centre).
      wall: m wall and base thickness.
      mass: kg total, split evenly over the base and the walls.
      slices: wall boxes around the circle.
      pos: m the frame origin at qpos0.
      name: body name.
    """
    if not (radius > 0 and height > wall and wall > 0 and mass > 0 and slices >= 3):
        raise ValueError(
            f"bad cup: radius {radius}, height {height}, wall {wall}, mass {mass}, slices {slices}"
        )
    body = spec.worldbody.add_body(name=name, pos=list(pos))
    body.add_freejoint(name=f"{name}_joint")
    part = mass / (slices + 1)
    common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, rgba=list(_CUP_RGBA))
    body.add_geom(
        name=f"{name}_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius + wall, wall / 2, 0.0],
        mass=part,
        **common,
    )
    f = _wall_layout(np.array([radius]), np.array([height]), wall, slices)
    for k in range(slices):
        angle = 2 * math.pi * k / slices
        body.add_geom(
            name=f"{name}_wall{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=f["size"][0, k].tolist(),
            pos=f["pos"][0, k].tolist(),
            quat=[math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)],
            mass=part,
            **common,
        )
    body.add_site(name=f"{name}_site", size=[0.004, 0.0, 0.0])
    return body


def add_balls(
    spec: mujoco.MjSpec,
    count: int,
    radius: float,
    solref: tuple[float, float],
    name: str = "ball",
) -> list[str]:
    """Add `count` frictionless spheres as free bodies `<name><k>`; returns their names.

    Contacts of a ball are frictionless (condim 1) with the ball's `solref` whatever they touch:
    the balls have geom priority 1, so their contact parameters win over the other geom's.
    At qpos0 they lie apart on the floor, away from everything; resets place them.
    """
    names = []
    for k in range(count):
        body = spec.worldbody.add_body(name=f"{name}{k}", pos=[2.0 + 3 * radius * k, 2.0, radius])
        body.add_freejoint(name=f"{name}{k}_joint")
        body.add_geom(
            name=f"{name}{k}_geom",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0.0, 0.0],
            mass=0.01,
            condim=1,
            priority=1,
            friction=[0.0, 0.0, 0.0],
            solref=list(solref),
            rgba=list(_BALL_RGBA),
            contype=ENV_CONTYPE,
            conaffinity=ENV_CONAFFINITY,
        )
        names.append(body.name)
    return names


def _wall_layout(radius: np.ndarray, height: np.ndarray, wall: float, slices: int) -> dict:
    """(n, slices, 3) sizes and positions of the wall boxes for n cups."""
    n = radius.shape[0]
    angle = 2 * np.pi * np.arange(slices) / slices
    rho = radius + wall / 2
    size = np.empty((n, slices, 3))
    size[..., 0] = wall / 2
    size[..., 1] = (np.pi * (radius + wall) / slices)[:, None]  # the arc at the outer radius
    size[..., 2] = ((height - wall / 2) / 2)[:, None]  # standing on the base, up to the rim
    pos = np.empty((n, slices, 3))
    pos[..., 0] = rho[:, None] * np.cos(angle)
    pos[..., 1] = rho[:, None] * np.sin(angle)
    pos[..., 2] = ((height + wall / 2) / 2)[:, None]
    return {"size": size, "pos": pos, "angle": angle}


@dataclass
class CupIndex:
    """Where the cup's fields live in a compiled model."""

    body: int
    geoms: np.ndarray
    """(1 + slices,) geom ids: the base, then the walls in order."""
    bvh_adr: int
    bvh_child: np.ndarray
    """(nbvh, 2) children of each node, relative to `bvh_adr`, -1 for none."""
    bvh_geom: np.ndarray
    """(nbvh,) index into `geoms` of each leaf, -1 for inner nodes."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, slices: int, name: str = "cup") -> CupIndex:
        body = model.body(name).id
        geoms = np.array(
            [model.geom(f"{name}_base").id]
            + [model.geom(f"{name}_wall{k}").id for k in range(slices)]
        )
        adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
        child = model.bvh_child[adr : adr + num].copy()
        if ((child >= 0) & (child <= np.arange(num)[:, None])).any():
            raise ValueError("expected the cup's bounding-volume children after their parents")
        position = {int(g): i for i, g in enumerate(geoms)}
        nodeid = model.bvh_nodeid[adr : adr + num]
        leaf = (child < 0).all(axis=1)
        bvh_geom = np.array(
            [position[int(g)] if is_leaf else -1 for g, is_leaf in zip(nodeid, leaf, strict=True)]
        )
        return cls(body, geoms, adr, child, bvh_geom)


def cup_fields(
    radius: np.ndarray, height: np.ndarray, wall: float, mass: float, slices: int, index: CupIndex
) -> dict[str, np.ndarray]:
    """The cup's per-env model fields for n cups of the given sizes, in closed form.

    Returns (n, ...) arrays: geom_size, geom_pos, geom_rbound, geom_aabb (over `index.geoms`),
    body_ipos (n, 3), body_iquat (n, 4), body_inertia (n, 3), bvh_aabb (n, nbvh, 6).
    """
    radius, height = np.asarray(radius, np.float64), np.asarray(height, np.float64)
    n, ng = radius.shape[0], slices + 1
    layout = _wall_layout(radius, height, wall, slices)
    size = np.zeros((n, ng, 3))
    pos = np.zeros((n, ng, 3))
    outer = radius + wall
    size[:, 0, 0], size[:, 0, 1] = outer, wall / 2
    size[:, 1:] = layout["size"]
    pos[:, 1:] = layout["pos"]
    rbound = np.empty((n, ng))
    rbound[:, 0] = np.sqrt(outer**2 + (wall / 2) ** 2)
    rbound[:, 1:] = np.linalg.norm(layout["size"], axis=-1)
    aabb = np.zeros((n, ng, 6))
    aabb[:, 0, 3:] = np.stack((outer, outer, np.full(n, wall / 2)), axis=-1)
    aabb[:, 1:, 3:] = layout["size"]

    # inertia: the base disk at the origin and the ring of boxes, each of mass m
    m = mass / ng
    a, b, c = (layout["size"][:, 0, i] for i in range(3))  # half sizes of one wall box
    rho = radius + wall / 2
    zc = layout["pos"][:, 0, 2]
    com = slices * m * zc / mass
    ixx_disk = m * (3 * outer**2 + wall**2) / 12
    izz_disk = m * outer**2 / 2
    # a ring of >= 3 equal boxes has an isotropic in-plane inertia: the mean of the two axes
    ixx_ring = slices * (m * ((b**2 + c**2) + (a**2 + c**2)) / 6 + m * (rho**2 / 2 + zc**2))
    izz_ring = slices * (m * (a**2 + b**2) / 3 + m * rho**2)
    inertia = np.stack((ixx_disk + ixx_ring - mass * com**2,) * 2 + (izz_disk + izz_ring,), axis=-1)
    ipos = np.zeros((n, 3))
    ipos[:, 2] = com
    iquat = np.zeros((n, 4))
    iquat[:, 0] = 1.0

    # bounding volumes in the inertial frame: the geoms' boxes, then unions upward
    cos, sin = np.abs(np.cos(layout["angle"])), np.abs(np.sin(layout["angle"]))
    half = aabb[..., 3:].copy()
    half[:, 1:, 0] = cos * a[:, None] + sin * layout["size"][..., 1]
    half[:, 1:, 1] = sin * a[:, None] + cos * layout["size"][..., 1]
    centre = pos - ipos[:, None, :]
    lo, hi = centre - half, centre + half  # (n, ng, 3)
    num = index.bvh_child.shape[0]
    node_lo, node_hi = np.empty((n, num, 3)), np.empty((n, num, 3))
    for node in range(num - 1, -1, -1):
        if index.bvh_geom[node] >= 0:
            node_lo[:, node], node_hi[:, node] = (
                lo[:, index.bvh_geom[node]],
                hi[:, index.bvh_geom[node]],
            )
            continue
        kids = [k for k in index.bvh_child[node] if k >= 0]
        node_lo[:, node] = np.min(node_lo[:, kids], axis=1)
        node_hi[:, node] = np.max(node_hi[:, kids], axis=1)
    bvh = np.concatenate(((node_lo + node_hi) / 2, (node_hi - node_lo) / 2), axis=-1)
    return {
        "geom_size": size,
        "geom_pos": pos,
        "geom_rbound": rbound,
        "geom_aabb": aabb,
        "body_ipos": ipos,
        "body_iquat": iquat,
        "body_inertia": inertia,
        "bvh_aabb": bvh,
    }


def write_cup_fields(
    backend: SimBackend, env_ids: torch.Tensor, fields: dict[str, np.ndarray], index: CupIndex
) -> None:
    """Write `cup_fields` output into the backend's per-env model of `env_ids` (n,); the caller
    commits them (`commit_model`). The fields are computed on the host and copied to the
    backend's device."""
    dev = backend.device
    ids = torch.as_tensor(env_ids, dtype=torch.long).to(dev)
    geoms = torch.from_numpy(index.geoms).to(dev)

    def value(key: str) -> torch.Tensor:
        return torch.from_numpy(fields[key]).to(dev)

    for key in ("geom_size", "geom_pos", "geom_rbound", "geom_aabb"):
        backend.model_field(key)[ids[:, None], geoms[None, :]] = value(key)
    for key in ("body_ipos", "body_iquat", "body_inertia"):
        backend.model_field(key)[ids, index.body] = value(key)
    num = index.bvh_child.shape[0]
    bvh = backend.model_field("bvh_aabb")
    bvh[ids, index.bvh_adr : index.bvh_adr + num] = value("bvh_aabb")


def pack_balls(
    count: int, ball_radius: float, pitcher_radius: float, height: float, gap: float = 0.002
) -> np.ndarray:
    """(count, 3) m ball centres in the pitcher frame (base at the origin, axis z), packed as the
    original: a square grid inscribed in the circle, layers stacked along the axis from the base,
    `gap` between neighbours and from the base.

    Raises ValueError if they do not fit below the mouth.
    """
    pitch = 2 * ball_radius + gap
    row = math.floor((pitcher_radius - gap) * math.sqrt(2) / pitch)
    if row < 1:
        raise ValueError(
            f"balls of radius {ball_radius} do not fit in a pitcher of radius {pitcher_radius}"
        )
    per_layer = row * row
    layers = math.ceil(count / per_layer)
    top = gap + ball_radius + (layers - 1) * pitch + ball_radius
    if top > height:
        raise ValueError(
            f"{count} balls of radius {ball_radius} need {top:.3f} m of a pitcher {height} m high"
        )
    k = np.arange(count)
    layer, cell = k // per_layer, k % per_layer
    offset = (np.arange(row) - (row - 1) / 2) * pitch
    return np.stack(
        (offset[cell // row], offset[cell % row], gap + ball_radius + layer * pitch), axis=-1
    )
