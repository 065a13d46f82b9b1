"""The pour scene: the Panda on its stand with the open pitcher, the table, the cup, the balls.

World frame, m (the original's numbers): a table 0.6 x 0.6 x 0.05 centred at (0, 0, 1.0), top at
z = 1.025; the robot on a stand 0.2 x 0.2 x 0.25 centred at (-0.5, 0, 1.15)
(`oscar.tasks.scene.add_stand`), base at (-0.45, 0, 1.275). The open pitcher hangs off the
flange by its side (`oscar.robot.payloads.attach_pitcher`), its wall of `pitcher_slices` boxes
(12; the original's 32 in `legacy_scene`) with the original's mass distribution; the cup
(`oscar.tasks.pour.cup`) is compiled at the middle of its size ranges on the table (resets
resize and place it); the balls lie apart on the floor until a reset packs them into the
pitcher. The task's constraint solver and its settings are the scene's options; the default
camera `front` looks at the table.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from oscar.robot.panda import (
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    PandaConfig,
    add_lookat_camera,
    build_panda,
)
from oscar.robot.payloads import ORIGINAL_SLICES, attach_pitcher
from oscar.tasks.base import Scene
from oscar.tasks.pour.config import SOLVERS, PourTaskConfig
from oscar.tasks.pour.cup import add_balls, add_cup
from oscar.tasks.scene import add_stand

ROBOT_BASE = (-0.45, 0.0, 1.275)
"""m the pour robot base, world frame."""
TABLE_POS = (0.0, 0.0, 1.0)
"""m centre of the pour table."""
TABLE_HALF = (0.3, 0.3, 0.025)
"""m half extents of the pour table."""
TABLE_TOP = TABLE_POS[2] + TABLE_HALF[2]
"""m height of the table top."""


def build_pour_scene(task: PourTaskConfig, panda: PandaConfig) -> tuple[Scene, list[str]]:
    """The pour scene of `task` on a Panda built with `panda` (a copy whose base is moved to
    `ROBOT_BASE`; `panda` is left as it is); the controlled site is the pitcher's
    `pitcher_site`. Returns the scene and the balls' body names."""
    t = task
    spec = build_panda(dataclasses.replace(panda, base_pos=ROBOT_BASE))
    spec.option.solver = SOLVERS[t.solver]
    spec.option.iterations = t.solver_iterations
    spec.option.tolerance = t.solver_tolerance
    add_stand(spec, ROBOT_BASE)
    common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, rgba=[0.55, 0.42, 0.3, 1.0])
    world = spec.worldbody
    world.add_geom(
        name="pour_table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF),
        pos=list(TABLE_POS),
        **common,
    )
    leg = (TABLE_POS[2] - TABLE_HALF[2]) / 2
    world.add_geom(
        name="pour_table_leg",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.05, 0.05, leg],
        pos=[TABLE_POS[0], TABLE_POS[1], leg],
        **common,
    )
    attach_pitcher(
        spec,
        radius=t.pitcher_radius,
        height=t.pitcher_height,
        wall=t.pitcher_wall,
        mass=t.pitcher_mass,
        lid=False,
        slices=t.pitcher_slices,
        mass_slices=ORIGINAL_SLICES,
    )
    mid = lambda r: 0.5 * (r.low + r.high)  # noqa: E731 - compiled size; resets resize it
    add_cup(
        spec,
        mid(t.cup_radius),
        mid(t.cup_height),
        wall=t.cup_wall,
        mass=t.cup_mass,
        slices=t.cup_slices,
        pos=(*t.cup_center, TABLE_TOP + t.cup_wall / 2),
    )
    ball_names = add_balls(spec, t.num_balls, t.ball_radius, t.ball_solref)
    # the default camera, aimed at the table
    spec.delete(spec.camera("front"))
    add_lookat_camera(spec, "front", np.array([0.85, -1.2, 1.85]), np.array([-0.05, 0.0, 1.3]))
    return Scene(spec, ee_site="pitcher_site", payload_bodies=("pitcher",)), ball_names
