"""The pour task's config and its named distributions."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco

from oscar.robot.panda import DEFAULT_QPOS
from oscar.robot.payloads import ORIGINAL_SLICES
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import TaskConfig

SOLVERS = {
    "cg": mujoco.mjtSolver.mjSOL_CG,
    "newton": mujoco.mjtSolver.mjSOL_NEWTON,
    "pgs": mujoco.mjtSolver.mjSOL_PGS,
}
"""The constraint solvers a pour config may name (`PourTaskConfig.solver`)."""


@dataclass
class PourTaskConfig(TaskConfig):
    """A cup-pouring distribution."""

    name: str = "pour"
    episode_length: int = 150
    default_qpos: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_QPOS["pour"]))
    pitcher_radius: float = 0.05
    """m inner radius of the open pitcher."""
    pitcher_height: float = 0.18
    """m height of the pitcher's wall."""
    pitcher_wall: float = 0.005
    """m wall and base thickness of the pitcher."""
    pitcher_mass: float = 0.5
    """kg pitcher mass."""
    pitcher_slices: int = 12
    """Wall boxes of the open pitcher's collision shape, a 12-gon (the original's 32:
    `legacy_scene`), with the original's 32-box mass distribution whatever the count
    (`attach_pitcher`'s `mass_slices`); a ball's centre reaches 3.5 % further into the corners
    than toward a wall. tests/tasks/test_scene_physics.py checks the scripted pour's fill against
    the legacy scene's; docs/results/notes.md ("Cheaper scenes") has the speed."""
    num_balls: int = 10
    """Balls in the pitcher."""
    ball_radius: float = 0.011
    """m ball radius."""
    ball_density: Range = field(default_factory=lambda: Range(1000.0, 20000.0))
    """kg/m^3 ball density, log-uniform per env at every reset (one value for all its balls)."""
    ball_solref: tuple[float, float] = (0.03, 0.2)
    """Contact (time constant s, damping ratio) of every contact a ball makes: a bounce close to
    the original's restitution of 0.5 at the 5 ms step (docs/results/notes.md, "Pour: the balls'
    contacts and the start tilt")."""
    cup_radius: Range = field(default_factory=lambda: Range(0.045, 0.065, log=False))
    """m inner radius of the cup, uniform per env at every reset."""
    cup_height: Range = field(default_factory=lambda: Range(0.10, 0.20, log=False))
    """m rim height of the cup above its base, uniform per env at every reset."""
    cup_wall: float = 0.005
    """m wall and base thickness of the cup."""
    cup_mass: float = 1.0
    """kg cup mass."""
    cup_slices: int = 32
    """Wall boxes around the cup."""
    cup_center: tuple[float, float] = (0.10, 0.0)
    """m centre of the cup's placement on the table (x, y)."""
    cup_xy_range: float = 0.15
    """m the cup is placed at cup_center + U(-range, range) per axis at every reset."""
    min_start_tilt: float = 0.25
    """A reset pose whose pitcher tilt (cos of its axis to world up; 0.50 at the default pose) is
    below this is pulled halfway toward the default pose until it is not, so that no episode
    starts with its balls spilling (the original's joint noise on its pre-tilted pitcher starts
    some that way: docs/results/notes.md, "Pour: the balls' contacts and the start tilt")."""
    upright_cos: float = 0.95
    """The cup counts as upright while cos(cup axis, world up) is above this."""
    r_dist_scale: float = 1.0
    """Weight of the balls-near-cup shaping term."""
    r_fill_scale: float = 9.0
    """Weight of the fill fraction."""
    solver: str = "cg"
    """Constraint solver: "cg" (the default, fast with many particles), "newton" or "pgs"."""
    solver_iterations: int = 100
    """Maximum solver iterations per physics step (MuJoCo's default 100)."""
    solver_tolerance: float = 1e-8
    """Solver tolerance (MuJoCo's default 1e-8)."""


def pour_config(distribution: str = "train") -> PourTaskConfig:
    """The original's pour distributions (`docs/oscar-original.md` section 2.2).

    "train": 10 balls of r 0.011, density 1000-20000, cup r 0.045-0.065 and h 0.10-0.20 drawn
    fresh per reset (the original's fixed per-env grid, which overflowed to h 0.297, is not
    copied). "zero_shot": 20 balls at 20000, a fixed cup r 0.05 h 0.10, a wider and heavier
    pitcher (r 0.06, 0.75 kg), out-of-distribution joints. "finetune": as zero_shot with 100 balls
    of r 0.0075 and a cup h 0.15.
    """
    if distribution == "train":
        return PourTaskConfig(distribution="train", joints=joint_randomization("train"))
    if distribution in ("zero_shot", "finetune"):
        finetune = distribution == "finetune"
        return PourTaskConfig(
            distribution=distribution,
            pitcher_radius=0.06,
            pitcher_mass=0.75,
            num_balls=100 if finetune else 20,
            ball_radius=0.0075 if finetune else 0.011,
            ball_density=fixed(20000.0),
            cup_radius=fixed(0.05),
            cup_height=fixed(0.15 if finetune else 0.10),
            min_start_tilt=0.4 if finetune else 0.25,
            joints=joint_randomization(distribution),
        )
    raise ValueError(
        f"unknown pour distribution {distribution!r}; valid: ['train', 'zero_shot', 'finetune']"
    )


def legacy_scene(task: PourTaskConfig) -> PourTaskConfig:
    """A copy of `task` whose scene has the original's pitcher: 32 wall boxes."""
    return dataclasses.replace(task, pitcher_slices=ORIGINAL_SLICES)
