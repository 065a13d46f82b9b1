"""Scene pieces more than one task builds: the stand under the robot base."""

from __future__ import annotations

import mujoco

from oscar.robot.panda import ENV_CONAFFINITY, ENV_CONTYPE

STAND_RGBA = (0.35, 0.35, 0.4, 1.0)
"""Colour of the stand and its table."""


def add_stand(spec: mujoco.MjSpec, base: tuple[float, float, float]) -> None:
    """The original's stand under the robot base and the small table under the stand.

    World geoms (m, world frame), for a robot base at (x, y, z):
    `stand`, a box 0.2 x 0.2 x (z - 1.025) centred at (x - 0.05, y), from the table top at
    z = 1.025 up to the base; `table`, 0.25 x 0.25 x 0.05 centred at (x - 0.05, y, 1.0); and its
    leg `table_leg`, 0.1 x 0.1 x 0.975 from the floor.
    """
    world = spec.worldbody
    common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, rgba=list(STAND_RGBA))
    height = base[2] - 1.025
    world.add_geom(
        name="stand",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.1, 0.1, height / 2],
        pos=[base[0] - 0.05, base[1], 1.025 + height / 2],
        **common,
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.125, 0.125, 0.025],
        pos=[base[0] - 0.05, base[1], 1.0],
        **common,
    )
    world.add_geom(
        name="table_leg",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.05, 0.05, 0.4875],
        pos=[base[0] - 0.05, base[1], 0.4875],
        **common,
    )
