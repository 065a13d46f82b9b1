"""The push task's geometry: the scene's fixed numbers, the "bend1" paths and their tiles.

Scene (the original's numbers, world frame, m):
- the robot base at (-0.55, 0, 0.925) on a stand 0.2 x 0.2 x 0.1 centred at (-0.60, 0, 0.875);
- a start platform 0.2 (x) x 0.55 (y) x 0.05 centred at (-0.25, 0, 1.0), top at 1.025;
- the path: a grid of rows x columns square tiles of side w (3 x 6, w = 0.09 in training) whose
  origin is the start platform's front edge (-0.15, 0, 1.025). Cell (row, col) has its centre at
  x = w/2 + w row, y = (w - bounds_y)/2 + w col, z = -0.025 - 0.0005 (i + 1) in the path frame
  (tile i of the path sits 0.5 mm below tile i - 1, as the original), the frame tilted upward
  along +x by the incline. Tiles are 0.05 thick;
- a goal platform like the start one, past the path's far end, 0.0005 (tiles + 2) lower;
- the weight: a 0.055 x 0.055 x 0.04 box under the flange (`attach_weight`), its centre site
  `weight_site` the controlled end effector;
- the puck: a solid cylinder of radius s/2 and height 0.4 s.

Path ("bend1", the original's sampling): start column s uniform, then the middle column
cols // 2 is pushed to the next one (0..5 -> {0, 1, 2, 4, 5}); the bend row is uniform in
[1, rows - 2] (always 1 for 3 rows); the direction d = +-1 at random, forced to the side where
the bend fits. Cells: (0, s) ... (bend_row, s), then `bend_size` cells along the bend row to
(bend_row, s + bend_size d), then on to the last row. Tiles = rows + bend_size: 5 in training
and zero-shot (as the original); finetune builds the paper's 6 ("path steps: 6") with a bend of
3 columns on the original's finetune grid (3 x 6 tiles of 0.08; the original code built 5).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

from oscar.robot.panda import LINK_NAMES

if TYPE_CHECKING:
    from oscar.tasks.push.config import PushTaskConfig

ROBOT_BASE = (-0.55, 0.0, 0.925)
"""m the push robot base, world frame."""
STAND_POS, STAND_HALF = (-0.60, 0.0, 0.875), (0.1, 0.1, 0.05)
"""m the stand under the robot base: centre and half-extents."""
START_PLATFORM_POS = (-0.25, 0.0, 1.0)
"""m centre of the start platform."""
PLATFORM_HALF = (0.1, 0.275, 0.025)
"""m half-extents of the start and goal platforms."""
PATH_ORIGIN = (-0.15, 0.0, 1.025)
"""m the path frame's origin: the start platform's front top edge."""
TILE_HALF_HEIGHT = 0.025
"""m half thickness of a tile."""
TILE_STEP = 0.0005
"""m each tile of the path sits this much below the previous one (the original's)."""
WEIGHT_HALF = (0.0275, 0.0275, 0.02)
"""m half-extents of the pushing weight box (0.055 x 0.055 x 0.04)."""
ARM_BODIES = LINK_NAMES
"""The arm's bodies whose contacts void the contact reward (everything above the weight)."""


def sample_bend_paths(
    rows: int, cols: int, bend: int, n: int, generator: torch.Generator
) -> torch.Tensor:
    """(n, rows + bend, 2) int64 (row, col) cells of n "bend1" paths (see the module docstring)."""
    if rows < 3 or cols < 2 * bend:
        raise ValueError(
            f"a bend1 path needs at least 3 rows and 2 * bend_size columns, got {rows} x {cols}"
            f" with bend_size {bend}"
        )
    mid = cols // 2
    s = torch.randint(0, cols, (n,), generator=generator)
    s = torch.where(s < mid, s, s.clamp(min=min(mid + 1, cols - 1)))
    d = 2 * torch.randint(0, 2, (n,), generator=generator) - 1
    d = torch.where(s + bend > cols - 1, -1, d)
    d = torch.where(s - bend < 0, 1, d)
    bend_row = torch.randint(1, rows - 1, (n,), generator=generator)
    cells = []
    for i in range(rows + bend):
        along = (i - bend_row).clamp(0, bend)  # cells already walked along the bend row
        row = torch.where(i <= bend_row, i, torch.where(i <= bend_row + bend, bend_row, i - bend))
        cells.append(torch.stack((row, s + along * d), dim=-1))
    return torch.stack(cells, dim=1)


def tile_centers(task: PushTaskConfig, cells: torch.Tensor) -> torch.Tensor:
    """(n, L, 3) m world centres of the path tiles with (row, col) `cells` (n, L, 2)."""
    w, (_, by) = task.path_width, task.path_bounds
    x = w / 2 + w * cells[..., 0].double()
    y = (w - by) / 2 + w * cells[..., 1].double()
    i = torch.arange(cells.shape[1], dtype=torch.float64)
    z = (-TILE_HALF_HEIGHT - TILE_STEP * (i + 1)).expand_as(x)
    c, s = math.cos(task.incline), math.sin(task.incline)
    ox, oy, oz = PATH_ORIGIN
    return torch.stack((ox + c * x - s * z, oy + y, oz + s * x + c * z), dim=-1)


def path_direction(task: PushTaskConfig) -> torch.Tensor:
    """(3,) the path frame's x axis in the world (along the incline)."""
    return torch.tensor([math.cos(task.incline), 0.0, math.sin(task.incline)], dtype=torch.float64)


def goal_platform_pos(task: PushTaskConfig) -> tuple[float, float, float]:
    """m centre of the goal platform (the original's placement)."""
    bx = task.path_bounds[0]
    x = START_PLATFORM_POS[0] + bx * math.cos(task.incline) + 2 * PLATFORM_HALF[0]
    z = START_PLATFORM_POS[2] + bx * math.sin(task.incline) - TILE_STEP * (task.num_tiles + 2)
    return (x, 0.0, z)
