"""The trace task's config and its named distributions."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from oscar.robot.payloads import ORIGINAL_SLICES
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import TaskConfig
from oscar.tasks.trace.geometry import ROBOT_BASE
from oscar.tasks.trace.paths import CircleConfig, CursiveConfig, PathConfig, SquareConfig, Workspace


@dataclass
class TraceTaskConfig(TaskConfig):
    """A path-tracing distribution."""

    name: str = "trace"
    path: PathConfig = field(default_factory=CircleConfig)
    """Which paths and their ranges."""
    payload: bool = True
    """Carry the closed pitcher with the ball (False: the bare arm, as in pretraining)."""
    pitcher_radius: float = 0.06
    """m inner radius of the pitcher."""
    pitcher_height: float = 0.12
    """m inner height of the pitcher."""
    pitcher_wall: float = 0.015
    """m wall, base and lid thickness."""
    pitcher_mass: float = 0.5
    """kg pitcher mass."""
    pitcher_slices: int = 16
    """Wall boxes of the pitcher's collision shape, a 16-gon (the original's 32: `legacy_scene`);
    its mass distribution is the original's 32-box one whatever the count (`attach_pitcher`'s
    `mass_slices`). The ball's centre reaches 2 % further into the corners than toward a wall
    (1 / cos(pi / 16)). Fewer boxes are cheaper to test and touch, and change the ball's motion
    more (tests/tasks/test_scene_physics.py bounds the torques that hold a trajectory against
    the legacy scene's; docs/results/notes.md, "Cheaper scenes", has the speed and the torque
    differences of 8, 12 and 16 boxes)."""
    ball_contacts: Literal["pitcher", "all"] = "pitcher"
    """What the ball is tested against: "pitcher", the parts of the closed pitcher only (the one
    thing it can touch: `CARGO_BIT`); "all", every geom of the world and the arm (the legacy
    scene, where every such test finds nothing)."""
    ball_radius: float = 0.04
    """m radius of the free ball inside."""
    ball_density: Range = field(default_factory=lambda: Range(500.0, 5000.0))
    """kg/m^3 ball density, log-uniform per reset (0.134-1.34 kg at r = 0.04)."""
    workspace: Workspace | None = field(default_factory=lambda: Workspace(base=ROBOT_BASE))
    """Redraw paths that leave the tool-down workspace (None: keep every draw, as the
    original)."""


def trace_config(distribution: str = "train") -> TraceTaskConfig:
    """The original's trace distributions: "train" (circles), "zero_shot" (squares, bigger pitcher,
    heavy ball, out-of-distribution joints), "finetune" (the cursive stroke, same dynamics as
    zero_shot)."""
    if distribution == "train":
        return TraceTaskConfig(distribution="train", joints=joint_randomization("train"))
    if distribution in ("zero_shot", "finetune"):
        return TraceTaskConfig(
            distribution=distribution,
            path=SquareConfig() if distribution == "zero_shot" else CursiveConfig(),
            pitcher_radius=0.08,
            pitcher_height=0.15,
            ball_density=fixed(10000.0),
            joints=joint_randomization(distribution),
            # the cursive stroke is one fixed shape, its right end just past the reach bound
            workspace=Workspace(base=ROBOT_BASE) if distribution == "zero_shot" else None,
        )
    raise ValueError(
        f"unknown trace distribution {distribution!r}; valid: ['train', 'zero_shot', 'finetune']"
    )


def legacy_scene(task: TraceTaskConfig) -> TraceTaskConfig:
    """A copy of `task` whose scene has the original's pitcher: 32 wall boxes, the ball tested
    against every geom of the world and the arm."""
    return dataclasses.replace(task, pitcher_slices=ORIGINAL_SLICES, ball_contacts="all")
