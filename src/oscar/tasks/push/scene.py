"""The push scene: stand, start and goal platforms, the path tiles, the puck, the weight.

The numbers are in `oscar.tasks.push.geometry`. Per-env tile geometry: each path tile is its own
static body (welded to the world) whose `body_pos` is a per-env model field, rewritten at every
reset. Static bodies get their world pose from `body_pos` at every kinematics pass and their
bounding volume moves with the body, so the broadphase finds them where they are (world-body
geoms moved through `geom_pos` would not collide: the world's bounding volume is fixed at
compile time, checked in the tests); being static, the tiles never collide with each other or
with the platforms.

Friction: MuJoCo combines two geoms' friction by their maximum; PhysX (the original) averages.
The puck-tile contact uses the mean of the sampled puck and path frictions (the tiles carry it,
written at reset, and have the higher geom priority); the puck's contacts with the platforms and
the weight use the puck's friction (the puck outranks them).

The press sensor `weight_on_puck` reads the contact force between the weight and the puck (a
body-pair contact sensor). A camera `path` frames the path for videos.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import torch

from oscar.robot.panda import (
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    PandaConfig,
    add_lookat_camera,
    build_panda,
)
from oscar.robot.payloads import attach_weight
from oscar.tasks.base import Scene
from oscar.tasks.push.geometry import (
    ARM_BODIES,
    PLATFORM_HALF,
    ROBOT_BASE,
    STAND_HALF,
    STAND_POS,
    START_PLATFORM_POS,
    TILE_HALF_HEIGHT,
    WEIGHT_HALF,
    goal_platform_pos,
    sample_bend_paths,
    tile_centers,
)

if TYPE_CHECKING:
    from oscar.tasks.push.config import PushTaskConfig

PRESS_SENSOR = "weight_on_puck"
"""The contact sensor of the weight-on-puck force (its net force, world frame)."""


def build_push_scene(task: PushTaskConfig, panda: PandaConfig) -> Scene:
    """The push scene of `task` on a Panda built with `panda` (a copy whose base is moved to
    `ROBOT_BASE`; `panda` is left as it is), the weight under its flange; the controlled site is
    the weight's centre `weight_site`."""
    t = task
    spec = build_panda(dataclasses.replace(panda, base_pos=ROBOT_BASE))
    world = spec.worldbody
    env = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY)
    box = mujoco.mjtGeom.mjGEOM_BOX
    grey = [0.35, 0.35, 0.4, 1.0]
    world.add_geom(
        name="stand", type=box, size=list(STAND_HALF), pos=list(STAND_POS), rgba=grey, **env
    )
    leg_half = (STAND_POS[2] - STAND_HALF[2]) / 2
    world.add_geom(
        name="stand_leg",
        type=box,
        size=[0.05, 0.05, leg_half],
        pos=[STAND_POS[0], 0.0, leg_half],
        rgba=grey,
        **env,
    )
    platform = [0.55, 0.45, 0.3, 1.0]
    world.add_geom(
        name="start_platform",
        type=box,
        size=list(PLATFORM_HALF),
        pos=list(START_PLATFORM_POS),
        rgba=platform,
        **env,
    )
    world.add_geom(
        name="goal_platform",
        type=box,
        size=list(PLATFORM_HALF),
        pos=list(goal_platform_pos(t)),
        rgba=[0.3, 0.6, 0.35, 1.0],
        **env,
    )
    # the path tiles: static bodies, moved per env through body_pos at every reset
    half = t.path_width / 2
    tilt = [math.cos(t.incline / 2), 0.0, -math.sin(t.incline / 2), 0.0]
    start = tile_centers(
        t, sample_bend_paths(t.rows, t.cols, t.bend_size, 1, torch.Generator().manual_seed(0))
    )[0]
    for i in range(t.num_tiles):
        tile = world.add_body(name=f"tile{i}", pos=start[i].tolist(), quat=tilt)
        shade = 0.75 - 0.05 * (i % 2)
        tile.add_geom(
            name=f"tile{i}_geom",
            type=box,
            size=[half, half, TILE_HALF_HEIGHT],
            rgba=[shade, shade, 0.8, 1.0],
            priority=2,
            **env,
        )
    # the puck, compiled at the largest size (its bounding volumes stay conservative)
    s_max = t.puck_size.high
    puck = world.add_body(name="puck", pos=[*t.spawn_xy, 1.2])
    puck.add_freejoint()
    puck.add_geom(
        name="puck_geom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.5 * s_max, 0.2 * s_max, 0.0],
        mass=0.5,
        rgba=[0.85, 0.15, 0.15, 1.0],
        priority=1,
        **env,
    )
    attach_weight(spec, "box", WEIGHT_HALF, mass=t.weight_mass.high)
    sensor = spec.add_sensor(
        name=PRESS_SENSOR,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        objname="weight",
        reftype=mujoco.mjtObj.mjOBJ_BODY,
        refname="puck",
    )
    sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = 2, 3, 1  # force, net, one
    add_lookat_camera(spec, "path", np.array([0.75, -0.5, 1.7]), np.array([-0.1, 0.0, 1.0]))
    return Scene(
        spec,
        ee_site="weight_site",
        contact_bodies=("weight", "puck", *ARM_BODIES),
        payload_bodies=("weight",),
    )
