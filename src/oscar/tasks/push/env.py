"""Puck pushing (the paper's section V-A, the original's `Push` task).

A box-shaped weight under the flange is the pushing surface. The arm must push a puck from a
start platform along a path of floating square tiles with one bend onto a goal platform
(`oscar.tasks.push.geometry`, `oscar.tasks.push.scene`). There is nothing under the path: a puck
pushed off it falls to the floor. The task is about sustained contact: the weight's mass and the
puck's size, density and friction, and the path's friction, are randomized. The weight's mass
is drawn at every reset, the first one included (the original starts from a shuffled
log-spaced grid).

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

Metrics at episode end: `completed` (tiles reached / tiles), `goal` (the puck past the last tile
on the goal platform at the last step), `fell` (the puck below the path). Drawn per episode
(`episode_parameters`): the path's bend, the frictions, the puck's mass (its size is the env's)
and the weight's mass, beside the joint parameters.
"""

from __future__ import annotations

import math

import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.robot.panda import PandaConfig
from oscar.tasks.base import EnvConfig, Scene, TaskEnv
from oscar.tasks.dynamics_source import DynamicsRequest
from oscar.tasks.push.config import PushTaskConfig, push_config
from oscar.tasks.push.geometry import (
    ARM_BODIES,
    PATH_ORIGIN,
    PLATFORM_HALF,
    ROBOT_BASE,
    START_PLATFORM_POS,
    TILE_HALF_HEIGHT,
    path_direction,
    sample_bend_paths,
    tile_centers,
)
from oscar.tasks.push.scene import PRESS_SENSOR, build_push_scene
from oscar.tasks.rewards import RewardTerm, reward_terms, tanh_kernel


# -- reward terms -------------------------------------------------------------------------------
def completed_term(env: PushEnv) -> torch.Tensor:
    """(N,) completed: the proportion of the path's tiles reached."""
    return env.completed()


def reach_reward(env: PushEnv, scale: float) -> torch.Tensor:
    """(N,) reach = 1/2 (1 - tanh(scale |p|)) + 1/2 (1 - tanh(scale |p_z|)), p = puck - weight."""
    be = env.backend
    p = be.body_pos("puck") - be.ee_pos
    return 0.5 * tanh_kernel(p.norm(dim=-1), scale) + 0.5 * tanh_kernel(p[:, 2].abs(), scale)


def contact_reward(env: PushEnv, force: float, reach: float) -> torch.Tensor:
    """(N,) contact = [|F_weight| > force N] and [no contact force on any arm link] and
    [|puck - weight| < reach s], s the env's puck size."""
    be = env.backend
    dist = (be.body_pos("puck") - be.ee_pos).norm(dim=-1)
    touching = be.contact_force("weight").norm(dim=-1) > force
    return (touching & (env.arm_contact_force() == 0) & (dist < reach * env.puck_size)).double()


def press_term(env: PushEnv, force: float) -> torch.Tensor:
    """(N,) press = [weight-on-puck vertical force > force N]."""
    return (env.press_force() > force).double()


def target_reward(env: PushEnv, scale: float) -> torch.Tensor:
    """(N,) target = 1 - tanh(scale |target - puck|)."""
    puck = env.backend.body_pos("puck")
    return tanh_kernel((env.current_target() - puck).norm(dim=-1), scale)


def goal_term(env: PushEnv) -> torch.Tensor:
    """(N,) goal = [the puck past the last tile, on the goal platform]."""
    return env.goal_reached().double()


def push_reward_terms(task: PushTaskConfig) -> tuple[RewardTerm, ...]:
    """The push reward's terms, in their logging order: completed, reach (tanh scale 10 / m),
    contact (the task's `contact_force`, within 5 puck sizes), press (the task's
    `press_force`), target (tanh scale 10 / m), goal."""
    return (
        RewardTerm("completed", completed_term),
        RewardTerm("reach", reach_reward, {"scale": 10.0}),
        RewardTerm("contact", contact_reward, {"force": task.contact_force, "reach": 5.0}),
        RewardTerm("press", press_term, {"force": task.press_force}),
        RewardTerm("target", target_reward, {"scale": 10.0}),
        RewardTerm("goal", goal_term),
    )


class PushEnv(TaskEnv):
    """Puck pushing along a bent path of floating tiles with a box weight on the flange."""

    task: PushTaskConfig

    checkpoint_state = (
        *TaskEnv.checkpoint_state,
        "base_pos",
        "puck_size",
        "puck_radius",
        "puck_half_height",
        "cells",
        "tile_pos",
        "tile_index",
        "puck_mass",
        "puck_mu",
        "path_mu",
        "weight_mass",
        "path_dir",
    )
    """The base's, the env's puck sizes, the episode's path, progress and draws."""

    def __init__(
        self, cfg: EnvConfig, task: PushTaskConfig | None = None, dynamics: DynamicsRequest = None
    ):
        task = task or push_config("train")
        if task.num_tiles < 1 or task.path_width <= 0:
            raise ValueError("a push path needs a positive tile width and at least one tile")
        super().__init__(cfg, task, dynamics)

    def _allocate(self) -> None:
        task, dev, n = self.task, self.device, self.num_envs
        tiles = task.num_tiles
        self.base_pos = torch.tensor(ROBOT_BASE, dtype=torch.float64, device=dev)
        f64, i64 = {"dtype": torch.float64, "device": dev}, {"dtype": torch.long, "device": dev}
        gen = torch.Generator().manual_seed(self.cfg.seed + 7919)  # the per-env puck sizes (CPU)
        sizes = torch.linspace(task.puck_size.low, task.puck_size.high, n, dtype=torch.float64)
        sizes = sizes[torch.randperm(n, generator=gen)] if n > 1 else sizes.clone()
        self.puck_size = sizes.to(dev)
        """(N,) m puck size s per env (radius s/2, height 0.4 s), fixed for the env's life."""
        self.puck_radius = 0.5 * self.puck_size
        self.puck_half_height = 0.2 * self.puck_size
        self.cells = torch.zeros(n, tiles, 2, **i64)
        """(N, L, 2) (row, col) cells of each env's path."""
        self.tile_pos = torch.zeros(n, tiles, 3, **f64)
        """(N, L, 3) m world centres of each env's path tiles, in path order."""
        self.tile_index = torch.zeros(n, **i64)
        """(N,) tiles reached so far (the current target tile's index)."""
        self.puck_mass = torch.ones(n, **f64)
        """(N,) kg this episode's puck mass."""
        self.puck_mu = torch.ones(n, **f64)
        """(N,) this episode's sliding friction of the puck."""
        self.path_mu = torch.ones(n, **f64)
        """(N,) this episode's sliding friction of the path."""
        self.weight_mass = torch.ones(n, **f64)
        """(N,) kg this episode's mass of the pushing weight."""
        self.path_dir = path_direction(task).to(dev)
        """(3,) the path frame's x axis in the world (along the incline)."""
        self.reward_terms = push_reward_terms(task)
        """The reward's named terms."""

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        return build_push_scene(self.task, panda)

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        t, be, n, gen = self.task, self.backend, env_ids.numel(), self.generator
        if n == 0:
            return
        m, dev = be.model, self.device
        # path (every draw on the CPU, from the env's generator, then moved to the device)
        cells = sample_bend_paths(t.rows, t.cols, t.bend_size, n, gen)
        pos = tile_centers(t, cells)
        cells, pos = cells.to(dev), pos.to(dev)
        self.cells[env_ids], self.tile_pos[env_ids] = cells, pos
        tile_ids = [m.body(f"tile{i}").id for i in range(t.num_tiles)]
        tile_bodies = torch.tensor(tile_ids, device=dev)
        be.model_field("body_pos")[env_ids[:, None], tile_bodies[None, :]] = pos
        self.tile_index[env_ids] = 0
        # frictions: the puck-tile contact takes the mean of the two (see the scene's docstring)
        self.puck_mu[env_ids] = puck_mu = t.puck_friction.sample((n,), gen).to(dev)
        self.path_mu[env_ids] = path_mu = t.path_friction.sample((n,), gen).to(dev)
        be.set_geom_friction(env_ids, "puck_geom", puck_mu)
        for i in range(t.num_tiles):
            be.set_geom_friction(env_ids, f"tile{i}_geom", 0.5 * (puck_mu + path_mu))
        # puck geometry (fixed per env) and mass
        radius, half_h = self.puck_radius[env_ids], self.puck_half_height[env_ids]
        gid, bid = m.geom("puck_geom").id, m.body("puck").id
        size = be.model_field("geom_size")
        size[env_ids, gid, 0], size[env_ids, gid, 1] = radius, half_h
        be.model_field("geom_rbound")[env_ids, gid] = torch.sqrt(radius**2 + half_h**2)
        aabb = be.model_field("geom_aabb")
        aabb[env_ids, gid, 3:] = torch.stack((radius, radius, half_h), dim=-1)
        density = t.puck_density.sample((n,), gen).to(dev)
        mass = density * math.pi * radius**2 * 2 * half_h
        self.puck_mass[env_ids] = mass
        side = mass * (3 * radius**2 + (2 * half_h) ** 2) / 12  # solid cylinder about its centre
        be.model_field("body_mass")[env_ids, bid] = mass
        be.model_field("body_inertia")[env_ids, bid] = torch.stack(
            (side, side, 0.5 * mass * radius**2), dim=-1
        )
        self.weight_mass[env_ids] = weight = t.weight_mass.sample((n,), gen).to(dev)
        be.set_body_mass(env_ids, "weight", weight)
        be.commit_model(env_ids)  # the constants of the new masses, before placing the puck
        # puck placement on the start platform
        u = (2 * torch.rand(n, 3, generator=gen, dtype=torch.float64) - 1).to(dev)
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
        rows = torch.arange(self.num_envs, device=self.device)
        last = self.task.num_tiles - 1
        tile = self.tile_pos[rows, self.tile_index.clamp(max=last)]
        beyond = self.tile_pos[:, last] + self.task.path_width * self.path_dir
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
        return self.backend.sensor(PRESS_SENSOR)[:, 2].abs()

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        t = self.task
        v = reward_terms(self, self.reward_terms)
        shaping = (
            0.5 * v["target"] * t.r_path / t.num_tiles
            + t.r_reach * v["reach"]
            + t.r_contact * v["contact"]
        )
        goal = torch.maximum(shaping, t.r_goal * v["goal"])
        reward = t.r_path * v["completed"] - t.r_press * v["press"] + goal
        return reward, v

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "completed": self.completed()[env_ids],
            "goal": self.goal_reached()[env_ids].double(),
            "fell": self.fell()[env_ids].double(),
        }

    def episode_parameters(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """The joint parameters (`TaskEnv.episode_parameters`) and the push's: `puck_size` (n,)
        m (the env's, fixed), `puck_mass` (n,) kg, `puck_friction` and `path_friction` (n,),
        `weight_mass` (n,) kg, and the path's bend as grid cells (`sample_bend_paths`):
        `path_start_col` (n,) the column of the first tile, `path_bend_row` (n,) the row the
        path turns along, `path_bend_dir` (n,) +1 toward higher columns, -1 toward lower."""
        cells = self.cells[env_ids]  # (n, L, 2) (row, col)
        cols = cells[..., 1]
        turn = (cols[:, 1:] != cols[:, :-1]).long().argmax(dim=1) + 1  # first tile along the bend
        rows = torch.arange(len(cells), device=cells.device)
        out = super().episode_parameters(env_ids)
        out.update(
            puck_size=self.puck_size[env_ids],
            puck_mass=self.puck_mass[env_ids],
            puck_friction=self.puck_mu[env_ids],
            path_friction=self.path_mu[env_ids],
            weight_mass=self.weight_mass[env_ids],
            path_start_col=cols[:, 0].double(),
            path_bend_row=cells[rows, turn, 0].double(),
            path_bend_dir=torch.sign(cols[:, -1] - cols[:, 0]).double(),
        )
        return out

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
