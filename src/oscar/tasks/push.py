"""Puck pushing (the paper's section V-A, the original's `Push` task).

A box-shaped weight under the flange is the pushing surface. The arm must push a puck from a
start platform along a path of floating square tiles with one bend onto a goal platform. There
is nothing under the path: a puck pushed off it falls to the floor. The task is about sustained
contact: the weight's mass and the puck's size, density and friction, and the path's friction,
are randomized.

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

Per-env tile geometry: each path tile is its own static body (welded to the world) whose
`body_pos` is a per-env model field, rewritten at every reset. Static bodies get their world
pose from `body_pos` at every kinematics pass and their bounding volume moves with the body, so
the broadphase finds them where they are (world-body geoms moved through `geom_pos` would not
collide: the world's bounding volume is fixed at compile time, checked in the tests); being
static, the tiles never collide with each other or with the platforms.

Friction: MuJoCo combines two geoms' friction by their maximum; PhysX (the original) averages.
The puck-tile contact here uses the mean of the sampled puck and path frictions (the tiles carry
it and have the higher geom priority); the puck's contacts with the platforms and the weight
use the puck's friction (the puck outranks them).

Progress (the original's rule): the current tile index advances, at most one tile per step,
when the puck's xy distance to the current tile's centre is below (w - s/2) cos(incline) and
the puck's centre is higher than the tile's centre by more than w/2 sin(incline) (it is on the
path, not below it). completed = tiles reached / tiles. The target is the current tile's
centre, and past the last tile one more tile along the path; goal = completed and the puck
higher and further along x than that target, i.e. on the goal platform.

Observations per frame (15, stacked x3 = 45 as the original), positions relative to the robot
base: weight position (3) and orientation (4), puck tilt |cos| of its axis to world z (1), puck
position (3), puck to target (3), proportion completed (1).

Reward (every step, the original's):
  p = puck - weight,   reach = 1/2 (1 - tanh(10 |p|)) + 1/2 (1 - tanh(10 |p_z|)),
  contact = [|F_weight| > 0.25 N] and [no contact force on any arm link] and [|p| < 5 s],
  press = [weight-on-puck vertical force > 10 N],   target = 1 - tanh(10 |target - puck|),
  r = 5 completed - 0.1 press + max(0.5 target 5 / tiles + 0.1 reach + 0.05 contact,
                                    r_goal goal)
with r_goal = 10 (5 zero-shot, as the original). One deviation: the original's press reads the
puck's *net* contact force, which at rest is the puck's weight (the tile holds up the puck and
whatever presses on it), so it fires on every heavy puck and never sees pressing; here it is
the force between the weight and the puck (a body-pair contact sensor).

The weight's mass is drawn at every reset, the first one included (the original starts from a
shuffled log-spaced grid). A camera `path` frames the path for videos.

Metrics at episode end: `completed` (tiles reached / tiles), `goal` (the puck past the last tile
on the goal platform at the last step), `fell` (the puck below the path).

Distributions: train (the ranges above), zero_shot (path friction 4.0, puck friction 2.5, the
largest puck s = 0.075 at density 20000, weight 2.0 kg, out-of-distribution joint parameters,
goal reward 5), finetune (zero-shot's dynamics, the path inclined by 0.1 rad, tiles of 0.08 on
bounds 0.24 x 0.49, 6 tiles, goal reward 10).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from oscar.controllers.rotations import (
    orientation_error,
    quat_from_rotvec,
    quat_mul,
    quat_to_matrix,
)
from oscar.robot.panda import (
    DEFAULT_QPOS,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    LINK_NAMES,
    PandaConfig,
    add_lookat_camera,
    build_panda,
)
from oscar.robot.payloads import attach_weight
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import EnvConfig, Scene, TaskConfig, TaskEnv
from oscar.tasks.scripted import osc_command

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
_PRESS_SENSOR = "weight_on_puck"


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


class PushEnv(TaskEnv):
    """Puck pushing along a bent path of floating tiles with a box weight on the flange."""

    task: PushTaskConfig

    def __init__(self, cfg: EnvConfig, task: PushTaskConfig | None = None, dynamics=None):
        task = task or push_config("train")
        if task.num_tiles < 1 or task.path_width <= 0:
            raise ValueError("a push path needs a positive tile width and at least one tile")
        self.base_pos = torch.tensor(ROBOT_BASE, dtype=torch.float64)
        n, tiles = cfg.num_envs, task.num_tiles
        gen = torch.Generator().manual_seed(cfg.seed + 7919)  # the per-env puck sizes
        sizes = torch.linspace(task.puck_size.low, task.puck_size.high, n, dtype=torch.float64)
        self.puck_size = sizes[torch.randperm(n, generator=gen)] if n > 1 else sizes.clone()
        """(N,) m puck size s per env (radius s/2, height 0.4 s), fixed for the env's life."""
        self.puck_radius = 0.5 * self.puck_size
        self.puck_half_height = 0.2 * self.puck_size
        self.cells = torch.zeros(n, tiles, 2, dtype=torch.long)
        """(N, L, 2) (row, col) cells of each env's path."""
        self.tile_pos = torch.zeros(n, tiles, 3, dtype=torch.float64)
        """(N, L, 3) m world centres of each env's path tiles, in path order."""
        self.tile_index = torch.zeros(n, dtype=torch.long)
        """(N,) tiles reached so far (the current target tile's index)."""
        self.puck_mass = torch.ones(n, dtype=torch.float64)
        self.puck_mu = torch.ones(n, dtype=torch.float64)
        self.path_mu = torch.ones(n, dtype=torch.float64)
        self.weight_mass = torch.ones(n, dtype=torch.float64)
        self._dir = path_direction(task)
        super().__init__(cfg, task, dynamics)

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        t = self.task
        panda.base_pos = ROBOT_BASE
        spec = build_panda(panda)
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
            name=_PRESS_SENSOR,
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname="weight",
            reftype=mujoco.mjtObj.mjOBJ_BODY,
            refname="puck",
        )
        sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = 2, 3, 1  # force, net, one
        add_lookat_camera(spec, "path", np.array([0.75, -0.5, 1.7]), np.array([-0.1, 0.0, 1.0]))
        return Scene(spec, ee_site="weight_site", contact_bodies=("weight", "puck", *ARM_BODIES))

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        t, be, n, gen = self.task, self.backend, env_ids.numel(), self.generator
        if n == 0:
            return
        ids = env_ids.cpu().numpy()
        m = be.model
        # path
        cells = sample_bend_paths(t.rows, t.cols, t.bend_size, n, gen)
        pos = tile_centers(t, cells)
        self.cells[env_ids], self.tile_pos[env_ids] = cells, pos
        tile_bodies = np.array([m.body(f"tile{i}").id for i in range(t.num_tiles)])
        be.model_field("body_pos")[ids[:, None], tile_bodies[None, :]] = pos.numpy()
        self.tile_index[env_ids] = 0
        # frictions: the puck-tile contact takes the mean of the two (see the module docstring)
        self.puck_mu[env_ids] = puck_mu = t.puck_friction.sample((n,), gen)
        self.path_mu[env_ids] = path_mu = t.path_friction.sample((n,), gen)
        be.set_geom_friction(env_ids, "puck_geom", puck_mu)
        for i in range(t.num_tiles):
            be.set_geom_friction(env_ids, f"tile{i}_geom", 0.5 * (puck_mu + path_mu))
        # puck geometry (fixed per env) and mass
        radius, half_h = self.puck_radius[env_ids], self.puck_half_height[env_ids]
        gid, bid = m.geom("puck_geom").id, m.body("puck").id
        size = be.model_field("geom_size")
        size[ids, gid, 0], size[ids, gid, 1] = radius.numpy(), half_h.numpy()
        be.model_field("geom_rbound")[ids, gid] = torch.sqrt(radius**2 + half_h**2).numpy()
        aabb = be.model_field("geom_aabb")
        aabb[ids, gid, 3:] = torch.stack((radius, radius, half_h), dim=-1).numpy()
        density = t.puck_density.sample((n,), gen)
        mass = density * math.pi * radius**2 * 2 * half_h
        self.puck_mass[env_ids] = mass
        side = mass * (3 * radius**2 + (2 * half_h) ** 2) / 12  # solid cylinder about its centre
        be.model_field("body_mass")[ids, bid] = mass.numpy()
        be.model_field("body_inertia")[ids, bid] = torch.stack(
            (side, side, 0.5 * mass * radius**2), dim=-1
        ).numpy()
        # the weight last: its set_const refreshes the constants of the puck's new mass too
        self.weight_mass[env_ids] = weight = t.weight_mass.sample((n,), gen)
        be.set_body_mass(env_ids, "weight", weight)
        # puck placement on the start platform
        u = 2 * torch.rand(n, 3, generator=gen, dtype=torch.float64) - 1
        top = START_PLATFORM_POS[2] + PLATFORM_HALF[2]
        xyz = torch.stack(
            (
                t.spawn_xy[0] + t.spawn_noise[0] * u[:, 0],
                t.spawn_xy[1] + t.spawn_noise[1] * u[:, 1],
                top + half_h + 1e-4,
            ),
            dim=-1,
        )
        yaw = t.spawn_yaw_noise * u[:, 2]
        zeros = torch.zeros_like(yaw)
        quat = torch.stack((torch.cos(yaw / 2), zeros, zeros, torch.sin(yaw / 2)), dim=-1)
        be.set_free_body(env_ids, "puck", xyz, quat)

    # -- per step -----------------------------------------------------------------------------
    def current_target(self) -> torch.Tensor:
        """(N, 3) m the current target: the centre of the next tile to reach, or one tile past the
        last once all are reached."""
        rows = torch.arange(self.num_envs)
        last = self.task.num_tiles - 1
        tile = self.tile_pos[rows, self.tile_index.clamp(max=last)]
        beyond = self.tile_pos[:, last] + self.task.path_width * self._dir
        done = (self.tile_index > last)[:, None]
        return torch.where(done, beyond, tile)

    def _advance(self) -> None:
        t = self.task
        puck = self.backend.body_pos("puck")
        target = self.current_target()
        near = (puck[:, :2] - target[:, :2]).norm(dim=-1) < (
            t.path_width - self.puck_radius
        ) * math.cos(t.incline)
        above = puck[:, 2] - target[:, 2] > 0.5 * t.path_width * math.sin(t.incline)
        reached = near & above & (self.tile_index < t.num_tiles)
        self.tile_index += reached.long()

    def completed(self) -> torch.Tensor:
        """(N,) proportion of the path's tiles reached."""
        return self.tile_index.double() / self.task.num_tiles

    def goal_reached(self) -> torch.Tensor:
        """(N,) bool the puck is past the last tile, on the goal platform."""
        puck, target = self.backend.body_pos("puck"), self.current_target()
        done = self.tile_index >= self.task.num_tiles
        return done & (puck[:, 2] > target[:, 2]) & (puck[:, 0] > target[:, 0])

    def fell(self) -> torch.Tensor:
        """(N,) bool the puck is below the path (it left the tiles and platforms)."""
        floor = PATH_ORIGIN[2] - 2 * TILE_HALF_HEIGHT
        return self.backend.body_pos("puck")[:, 2] < floor

    def arm_contact_force(self) -> torch.Tensor:
        """(N,) N the sum of the magnitudes of the net contact forces on the arm's links."""
        be = self.backend
        return sum(be.contact_force(name).norm(dim=-1) for name in ARM_BODIES)

    def press_force(self) -> torch.Tensor:
        """(N,) N magnitude of the vertical force between the weight and the puck."""
        return self.backend.sensor(_PRESS_SENSOR)[:, 2].abs()

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        t, be = self.task, self.backend
        puck, ee = be.body_pos("puck"), be.ee_pos
        p = puck - ee
        dist = p.norm(dim=-1)
        reach = 0.5 * (1 - torch.tanh(10 * dist)) + 0.5 * (1 - torch.tanh(10 * p[:, 2].abs()))
        touching = be.contact_force("weight").norm(dim=-1) > t.contact_force
        contact = (
            touching & (self.arm_contact_force() == 0) & (dist < 5 * self.puck_size)
        ).double()
        press = (self.press_force() > t.press_force).double()
        target = 1 - torch.tanh(10 * (self.current_target() - puck).norm(dim=-1))
        goal = self.goal_reached().double()
        completed = self.completed()
        shaping = 0.5 * target * t.r_path / t.num_tiles + t.r_reach * reach + t.r_contact * contact
        reward = t.r_path * completed - t.r_press * press + torch.maximum(shaping, t.r_goal * goal)
        terms = {
            "completed": completed,
            "reach": reach,
            "contact": contact,
            "press": press,
            "target": target,
            "goal": goal,
        }
        return reward, terms

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "completed": self.completed()[env_ids],
            "goal": self.goal_reached()[env_ids].double(),
            "fell": self.fell()[env_ids].double(),
        }

    def _task_observations(self) -> dict[str, torch.Tensor]:
        be = self.backend
        puck = be.body_pos("puck")
        tilt = quat_to_matrix(be.body_quat("puck"))[:, 2, 2].abs()
        return {
            "ee_pos": be.ee_pos - self.base_pos,
            "ee_quat": be.ee_quat,
            "puck_tilt": tilt[:, None],
            "puck_pos": puck - self.base_pos,
            "puck_to_target": self.current_target() - puck,
            "completed": self.completed()[:, None],
        }

    def _privileged_observations(self) -> dict[str, torch.Tensor]:
        return {
            "log_puck_mass": torch.log10(self.puck_mass)[:, None],
            "log_puck_friction": torch.log10(self.puck_mu)[:, None],
            "log_path_friction": torch.log10(self.path_mu)[:, None],
            "log_weight_mass": torch.log10(self.weight_mass)[:, None],
            "puck_radius_cm": 100 * self.puck_radius[:, None],
        }


# -- the scripted pusher ----------------------------------------------------------------------
_MOVE, _DESCEND, _PUSH = 0, 1, 2


class PushExpert:
    """A scripted OSC pusher that knows the sampled path.

    It pushes the puck along four straight legs: sideways on the start platform onto the start
    column's line, forward along the column to the bend row's tile, sideways along the bend
    row, forward over the last row onto the goal platform. For each leg it lifts the weight,
    moves behind the puck (relative to the leg's direction), lowers it to just above the path
    (its bottom 4 mm over the puck's support) and pushes:

    - steering: the push direction u points from the puck to a point `lookahead` ahead on the
      leg's line, so a puck that drifts sideways is steered back; the weight is yawed so that
      its face is normal to u (a flat face pushes along its normal whatever the offset);
    - force: the weight's goal is `lead` inside the puck along u (less near the leg's end, so
      that the puck stops on the tile); a puck that barely moves is pushed deeper (up to 8 cm
      more, the OSC's reach), the pusher's answer to heavy, high-friction pucks;
    - a puck that slid off the weight's face is approached again.

    The tool points straight down (the default pose's tool is tilted 18 deg about y). Gains:
    the VICES command's kp (`kp` on every axis, critically damped); `osc_fixed` keeps its own.
    """

    def __init__(
        self, env: PushEnv, kp: float = 300.0, lead: float = 0.04, lookahead: float = 0.08
    ):
        self.kp, self.lead, self.lookahead = kp, lead, lookahead
        n = env.num_envs
        self.leg = torch.zeros(n, dtype=torch.long)
        self.mode = torch.full((n,), _MOVE, dtype=torch.long)
        self.side = torch.zeros(n, dtype=torch.float64)  # +-1: the first leg's direction in y
        self.boost = torch.zeros(n, dtype=torch.float64)  # m extra push depth of a stuck puck
        self._prev = env.backend.body_pos("puck").clone()
        # tool pointing straight down, faces along x and y: 180 deg about y (the default pose's
        # orientation is this, tilted by 18 deg about y)
        self.quat = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64)

    def legs(self, env: PushEnv) -> tuple[torch.Tensor, torch.Tensor]:
        """Each env's legs: end points (N, 4, 3) and unit directions (N, 4, 3), world frame."""
        t = env.task
        n, rows = env.num_envs, torch.arange(env.num_envs)
        first, last = env.tile_pos[:, 0], env.tile_pos[:, -1]
        # the bend row's first cell ends the first column run, its last one the bend
        corner_index = (env.cells[:, :, 1] == env.cells[:, :1, 1]).sum(dim=1) - 1
        corner = env.tile_pos[rows, corner_index]
        turn = env.tile_pos[rows, corner_index + t.bend_size]
        x_dir = env._dir.expand(n, 3)
        y_dir = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
        # on the start platform, 3 cm behind its edge, in line with the start column
        line = first - (0.5 * t.path_width + 0.03) * x_dir
        line_dir = self.side[:, None] * y_dir
        bend_dir = torch.sign(turn[:, 1] - corner[:, 1])[:, None] * y_dir
        goal = last + (t.path_width + 0.05) * x_dir
        ends = torch.stack((line, corner, turn, goal), dim=1)
        dirs = torch.stack((line_dir, x_dir, bend_dir, x_dir), dim=1)
        return ends, dirs

    def __call__(self, env: PushEnv) -> torch.Tensor:
        be = env.backend
        n, rows = env.num_envs, torch.arange(env.num_envs)
        fresh = env.episode_length_buf == 0
        self.leg[fresh], self.mode[fresh], self.boost[fresh] = 0, _MOVE, 0.0
        line_y = env.tile_pos[:, 0, 1]
        self.side[fresh] = torch.sign(line_y - be.body_pos("puck")[:, 1])[fresh]
        ends, dirs = self.legs(env)
        puck, ee = be.body_pos("puck"), be.ee_pos
        self._prev[fresh] = puck[fresh]
        speed = (puck - self._prev).norm(dim=-1) / env.policy_dt
        self._prev = puck.clone()
        r, h = env.puck_radius, env.puck_half_height
        contact = r + WEIGHT_HALF[0]  # weight centre to puck centre when touching
        # a leg is done when the puck has reached its end; a degenerate sideways leg too
        for _ in range(2):
            end, e = ends[rows, self.leg], dirs[rows, self.leg]
            remaining = ((end - puck) * e).sum(-1)
            done = (remaining < 0.008) | (e.norm(dim=-1) < 0.5)
            done &= self.leg < 3
            self.leg += done.long()
            self.mode[done] = _MOVE
        end, e = ends[rows, self.leg], dirs[rows, self.leg]
        remaining = ((end - puck) * e).sum(-1)
        # aim at a point `lookahead` ahead on the leg's line
        on_line = end - remaining[:, None] * e
        aim = on_line + self.lookahead * e - puck
        aim[:, 2] = 0.0
        u = aim / aim.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        surface = puck[:, 2] - h
        z_push = surface + WEIGHT_HALF[2] + 0.004
        z_high = surface + WEIGHT_HALF[2] + 2 * h + 0.025
        behind = puck - (contact + 0.025)[:, None] * u
        goal = ee.clone()
        # move: up, then over the spot behind the puck
        rel = ee - behind
        xy_far = rel[:, :2].norm(dim=-1) > 0.012
        low = ee[:, 2] < z_high - 0.01
        move = self.mode == _MOVE
        lift = move & xy_far & low & ((ee - puck)[:, :2].norm(dim=-1) < contact + 0.06)
        goal[:, 2] = torch.where(move, z_high, goal[:, 2])
        go = move & ~lift
        goal[go, :2] = behind[go, :2]
        self.mode[move & ~xy_far] = _DESCEND
        # descend behind the puck
        descend = self.mode == _DESCEND
        goal[descend, :2] = behind[descend, :2]
        goal[descend, 2] = z_push[descend]
        self.mode[descend & ((ee[:, 2] - z_push).abs() < 0.006)] = _PUSH
        # push: the weight's goal inside the puck by `lead`, less near the leg's end
        push = self.mode == _PUSH
        # a puck that does not move is pushed harder, up to the controller's reach
        stuck = push & (speed < 0.08) & (remaining > 0.008)
        self.boost = torch.where(stuck, self.boost + 0.002, self.boost - 0.004).clamp(0.0, 0.08)
        lead = (0.5 * remaining + 0.01).clamp(-0.01, self.lead) + self.boost
        target = puck - (contact - lead)[:, None] * u
        goal[push, :2] = target[push, :2]
        goal[push, 2] = z_push[push]
        # a puck that slid off the weight's face: approach again
        side = (puck - ee)[:, :2]
        lateral = (side[:, 0] * u[:, 1] - side[:, 1] * u[:, 0]).abs()
        lost = push & ((lateral > WEIGHT_HALF[0] + 0.25 * r) | ((side * u[:, :2]).sum(-1) < 0))
        self.mode[lost] = _MOVE
        fallen = env.fell()
        goal[fallen] = ee[fallen]
        delta = goal - ee
        norm = delta.norm(dim=-1, keepdim=True)
        reach = torch.where(push, 0.1, 0.08)[:, None]
        delta = delta * (reach / torch.maximum(norm, reach))
        # turn the weight so that its face pushes along u: the face's normal is the contact's
        yaw = torch.atan2(e[:, 0] * u[:, 1] - e[:, 1] * u[:, 0], (e[:, :2] * u[:, :2]).sum(-1))
        yaw = yaw.clamp(-0.7, 0.7)
        turn = torch.zeros(n, 3, dtype=torch.float64)
        turn[:, 2] = yaw
        goal_quat = quat_mul(quat_from_rotvec(turn), self.quat.expand(n, 4))
        delta_rot = orientation_error(goal_quat, be.ee_quat)
        return osc_command(env, delta, delta_rot, kp=self.kp)


def push_metrics(env: PushEnv, policy, episodes: int = 1) -> dict[str, torch.Tensor]:
    """Run `policy(env) -> actions` until every env has finished `episodes` episodes; returns
    the episode metrics (completed, goal, fell) of the first `episodes` episodes of each env,
    (N * episodes,) each, all of the same episodes."""
    counts = torch.zeros(env.num_envs, dtype=torch.long)
    out: dict[str, list[torch.Tensor]] = {"completed": [], "goal": [], "fell": []}
    with torch.no_grad():
        while (counts < episodes).any():
            _, _, dones, extras = env.step(policy(env))
            ids = dones.nonzero().squeeze(-1)
            if ids.numel():
                keep = counts[ids] < episodes
                for key, values in out.items():
                    values.append(extras["log"][f"Metric/{key}"][keep])
                counts[ids] += 1
    return {key: torch.cat(values) for key, values in out.items()}


_EXPERTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def push_expert(env: PushEnv) -> torch.Tensor:
    """The scripted pusher's normalized OSC command for `env` (its `PushExpert`, made on first
    use and kept with the env)."""
    expert = _EXPERTS.get(env)
    if expert is None:
        expert = _EXPERTS[env] = PushExpert(env)
    return expert(env)
