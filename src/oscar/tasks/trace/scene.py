"""The trace scene: the Panda on its stand, the closed pitcher with a free ball, a goal marker.

World frame, m (the original's numbers): a stand 0.2 x 0.2 x 0.4 centred at (-0.5, 0, 1.225) on
a small table (`oscar.tasks.scene.add_stand`), the robot base on it at (-0.45, 0, 1.425); paths
are centred near (0, 0, 1.5), 0.45 m in front of the base. With a payload, the closed pitcher
hangs off the flange (`oscar.robot.payloads.attach_pitcher`) and the free ball `ball` (compiled
at 1 kg; resets set its mass) rolls inside it. The pitcher's wall is `pitcher_slices` boxes
(16 by default, the original's 32 in `legacy_scene`) with the original's mass distribution, and
by default the ball is tested against the pitcher's parts only (`ball_contacts`). The goal
marker is a visual-only mocap sphere.
"""

from __future__ import annotations

import dataclasses

import mujoco

from oscar.robot.panda import ENV_CONAFFINITY, ENV_CONTYPE, PandaConfig, build_panda
from oscar.robot.payloads import CARGO_BIT, ORIGINAL_SLICES, attach_pitcher
from oscar.tasks.base import Scene
from oscar.tasks.scene import add_stand
from oscar.tasks.trace.config import TraceTaskConfig
from oscar.tasks.trace.geometry import ROBOT_BASE


def build_trace_scene(task: TraceTaskConfig, panda: PandaConfig) -> Scene:
    """The trace scene of `task` on a Panda built with `panda` (a copy whose base is moved to
    `ROBOT_BASE`; `panda` is left as it is); the controlled site is the flange's `ee`."""
    spec = build_panda(dataclasses.replace(panda, base_pos=ROBOT_BASE))
    add_stand(spec, ROBOT_BASE)
    t = task
    if t.payload:
        if t.ball_contacts not in ("pitcher", "all"):
            raise ValueError(f"unknown ball_contacts {t.ball_contacts!r}; valid: 'pitcher', 'all'")
        attach_pitcher(
            spec,
            radius=t.pitcher_radius,
            height=t.pitcher_height,
            wall=t.pitcher_wall,
            mass=t.pitcher_mass,
            lid=True,
            slices=t.pitcher_slices,
            mass_slices=ORIGINAL_SLICES,
            cargo=t.ball_contacts == "pitcher",
        )
        bits = (
            (CARGO_BIT, CARGO_BIT)
            if t.ball_contacts == "pitcher"
            else (ENV_CONTYPE, ENV_CONAFFINITY)
        )
        ball = spec.worldbody.add_body(name="ball", pos=[0.0, 0.0, 2.0])
        ball.add_freejoint()
        ball.add_geom(
            name="ball_geom",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[t.ball_radius, 0.0, 0.0],
            mass=1.0,
            rgba=[0.8, 0.2, 0.2, 1.0],
            contype=bits[0],
            conaffinity=bits[1],
        )
    # the goal marker: visual only
    marker = spec.worldbody.add_body(name="goal_marker", mocap=True, pos=[0.0, 0.0, 1.5])
    marker.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.02, 0.0, 0.0],
        rgba=[0.1, 0.9, 0.2, 0.7],
        contype=0,
        conaffinity=0,
    )
    return Scene(spec, ee_site="ee", payload_bodies=("pitcher",) if t.payload else ())
