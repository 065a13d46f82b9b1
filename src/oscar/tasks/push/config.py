"""The push task's config and its named distributions.

train: the ranges below. zero_shot: path friction 4.0, puck friction 2.5, the largest puck
s = 0.075 at density 20000, weight 2.0 kg, out-of-distribution joint parameters, goal reward 5.
finetune: zero-shot's dynamics, the path inclined by 0.1 rad, tiles of 0.08 on bounds
0.24 x 0.49, 6 tiles (the paper's "path steps: 6"; the original code built 5), goal reward 10.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from oscar.robot.panda import DEFAULT_QPOS
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import TaskConfig


@dataclass
class PushTaskConfig(TaskConfig):
    """A puck-pushing distribution."""

    name: str = "push"
    episode_length: int = 300
    default_qpos: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_QPOS["push"]))
    path_width: float = 0.09
    """m side of a square tile."""
    path_bounds: tuple[float, float] = (0.27, 0.55)
    """m (x, y) extent of the tile grid: rows = bounds_x / w, columns = bounds_y / w."""
    bend_size: int = 2
    """Cells along the bend row; the path has rows + bend_size tiles."""
    incline: float = 0.0
    """rad the path rises along +x by this angle."""
    path_friction: Range = field(default_factory=lambda: Range(0.2, 2.0))
    """Sliding friction of the path, one value per env for all tiles, log-uniform per reset."""
    puck_friction: Range = field(default_factory=lambda: Range(0.2, 2.0))
    """Sliding friction of the puck, log-uniform per reset."""
    puck_size: Range = field(default_factory=lambda: Range(0.065, 0.075, log=False))
    """m puck size s (radius s/2, height 0.4 s): a fixed value per env, an evenly spaced grid over
    the envs in shuffled order, drawn once at construction (as the original)."""
    puck_density: Range = field(default_factory=lambda: Range(1000.0, 10000.0))
    """kg/m^3 puck density, log-uniform per reset."""
    weight_mass: Range = field(default_factory=lambda: Range(0.1, 2.0))
    """kg mass of the pushing weight, log-uniform per reset."""
    spawn_xy: tuple[float, float] = (-0.175, 0.0)
    """m centre of the puck's spawn area on the start platform."""
    spawn_noise: tuple[float, float] = (0.01, 0.1)
    """m uniform half-range of the spawn position in x and y."""
    spawn_yaw_noise: float = 0.785
    """rad uniform half-range of the puck's spawn yaw."""
    r_path: float = 5.0
    """Reward per unit of proportion completed (every step)."""
    r_press: float = 0.1
    """Penalty of pressing down on the puck."""
    r_reach: float = 0.1
    """Weight of the reach term."""
    r_contact: float = 0.05
    """Weight of the clean-contact term."""
    r_goal: float = 10.0
    """Reward of a puck on the goal platform (replaces the shaping terms)."""
    press_force: float = 10.0
    """N vertical weight-on-puck force above which the weight presses."""
    contact_force: float = 0.25
    """N net contact force on the weight above which it touches something."""

    @property
    def rows(self) -> int:
        """Rows of the tile grid (along x)."""
        return int(self.path_bounds[0] / self.path_width + 1e-6)

    @property
    def cols(self) -> int:
        """Columns of the tile grid (along y)."""
        return int(self.path_bounds[1] / self.path_width + 1e-6)

    @property
    def num_tiles(self) -> int:
        """Tiles in a path: rows + bend_size."""
        return self.rows + self.bend_size


def push_config(distribution: str = "train") -> PushTaskConfig:
    """The original's push distributions: "train", "zero_shot" (high frictions, the largest and
    densest puck, a 2 kg weight, out-of-distribution joints), "finetune" (zero-shot's dynamics on
    an inclined path of narrower tiles, 6 tiles as the paper)."""
    if distribution == "train":
        return PushTaskConfig(distribution="train", joints=joint_randomization("train"))
    if distribution in ("zero_shot", "finetune"):
        ood = dict(
            distribution=distribution,
            joints=joint_randomization(distribution),
            path_friction=fixed(4.0),
            puck_friction=fixed(2.5),
            puck_size=fixed(0.075),
            puck_density=fixed(20000.0),
            weight_mass=fixed(2.0),
        )
        if distribution == "zero_shot":
            return PushTaskConfig(**ood, r_goal=5.0)
        return PushTaskConfig(
            **ood, incline=0.1, path_width=0.08, path_bounds=(0.24, 0.49), bend_size=3
        )
    raise ValueError(
        f"unknown push distribution {distribution!r}; valid: ['train', 'zero_shot', 'finetune']"
    )
