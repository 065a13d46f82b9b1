"""Path tracing (the paper's section V-A, the original's `Trace` task).

The arm carries a closed pitcher with a free ball rolling inside (a shifting payload) and must
keep its flange on a moving goal pose: circles in training, squares with a heavier payload
zero-shot, a long cursive stroke for finetuning. The same env without payload on straight
segments is the task-agnostic pretraining task (`oscar.tasks.pretrain`).

Scene (the original's numbers, world frame, m): a stand 0.2 x 0.2 x 0.4 centred at
(-0.5, 0, 1.225) on a small table, the robot base on it at (-0.45, 0, 1.425); paths are centred
near (0, 0, 1.5), 0.45 m in front of the base.

Observations per frame (18, stacked x3 = 54 as the original), positions relative to the robot
base: flange position (3), flange y and z axes (3 + 3, unit vectors; the original scales them by
0.01), goal position (3), goal z and y axes (3 + 3).

Reward (every step, in [0, 1]), with the goal the action was chosen for (the previous step's):
  d = |goal_pos - ee_pos|,  r_dist = 1 - tanh(10 d),
  r_ori = 1/2 (1/2 (1 + cos angle(z_goal, z_ee)) + 1/2 (1 + cos angle(y_goal, y_ee))),
  r = r_ori * r_dist * reward_scale (0.1 on the cursive path's lead-in and lead-out).

Metric: the flange's tracking error in mm, mean and RMS over the episode, at its end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.robot.panda import ENV_CONAFFINITY, ENV_CONTYPE, PandaConfig, build_panda
from oscar.robot.payloads import attach_pitcher
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import EnvConfig, Scene, TaskConfig, TaskEnv
from oscar.tasks.paths import (
    CircleConfig,
    CursiveConfig,
    PathConfig,
    SquareConfig,
    Workspace,
    sample_paths,
)

ROBOT_BASE = (-0.45, 0.0, 1.425)
"""m the trace robot base, world frame."""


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


def add_stand(spec: mujoco.MjSpec, base: tuple[float, float, float]) -> None:
    """The original's stand under the robot base and the small table under the stand."""
    world = spec.worldbody
    common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, rgba=[0.35, 0.35, 0.4, 1.0])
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


class TraceEnv(TaskEnv):
    """Path tracing with a shifting payload (and, without payload, the pretraining task)."""

    task: TraceTaskConfig

    def __init__(self, cfg: EnvConfig, task: TraceTaskConfig | None = None, dynamics=None):
        task = task or trace_config("train")
        self.base_pos = torch.tensor(ROBOT_BASE, dtype=torch.float64)
        n = cfg.num_envs
        self.path_pos = torch.zeros(n, task.episode_length, 3, dtype=torch.float64)
        self.path_quat = torch.zeros(n, task.episode_length, 4, dtype=torch.float64)
        self.path_scale = torch.ones(n, task.episode_length, dtype=torch.float64)
        self.ball_mass = torch.zeros(n, dtype=torch.float64)
        self._err_sum = torch.zeros(n, dtype=torch.float64)
        self._err_sq = torch.zeros(n, dtype=torch.float64)
        self._err_steps = torch.zeros(n, dtype=torch.float64)
        self._last_error = torch.zeros(n, dtype=torch.float64)
        super().__init__(cfg, task, dynamics)

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        panda.base_pos = ROBOT_BASE
        spec = build_panda(panda)
        add_stand(spec, ROBOT_BASE)
        t = self.task
        if t.payload:
            attach_pitcher(
                spec,
                radius=t.pitcher_radius,
                height=t.pitcher_height,
                wall=t.pitcher_wall,
                mass=t.pitcher_mass,
                lid=True,
            )
            ball = spec.worldbody.add_body(name="ball", pos=[0.0, 0.0, 2.0])
            ball.add_freejoint()
            ball.add_geom(
                name="ball_geom",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[t.ball_radius, 0.0, 0.0],
                mass=1.0,
                rgba=[0.8, 0.2, 0.2, 1.0],
                contype=ENV_CONTYPE,
                conaffinity=ENV_CONAFFINITY,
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
        return Scene(spec, ee_site="ee")

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        t = self.task
        path = sample_paths(t.path, env_ids.numel(), t.episode_length, self.generator, t.workspace)
        self.path_pos[env_ids] = path.pos
        self.path_quat[env_ids] = path.quat
        self.path_scale[env_ids] = path.reward_scale
        for buf in (self._err_sum, self._err_sq, self._err_steps):
            buf[env_ids] = 0.0
        if t.payload:
            density = t.ball_density.sample((env_ids.numel(),), self.generator)
            mass = density * (4.0 / 3.0) * math.pi * t.ball_radius**3
            self.ball_mass[env_ids] = mass
            self.backend.set_body_mass(env_ids, "ball", mass)
            center = self.backend.site_pos("pitcher_site")[env_ids].clone()
            quat = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64).expand(
                env_ids.numel(), 4
            )
            self.backend.set_free_body(env_ids, "ball", center, quat)

    # -- per step -----------------------------------------------------------------------------
    def _goal(self, offset: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Goal position (N, 3), orientation (N, 4) and reward scale (N,) at the episode step
        plus `offset` (clamped to the path)."""
        index = (self.episode_length_buf + offset).clamp(0, self.task.episode_length - 1)
        rows = torch.arange(self.num_envs)
        return self.path_pos[rows, index], self.path_quat[rows, index], self.path_scale[rows, index]

    show_goal: bool = False
    """Move the green goal marker with the goal (for videos; off in training)."""

    def _advance(self) -> None:
        # the goal itself is indexed by the episode step
        if self.show_goal:
            self.backend.mocap_pos[:, 0] = self._goal()[0]

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        goal_pos, goal_quat, scale = self._goal(-1)  # the goal the action was chosen for
        ee = self.backend.ee_pos
        dist = (goal_pos - ee).norm(dim=-1)
        goal_rot = quat_to_matrix(goal_quat)
        ee_rot = quat_to_matrix(self.backend.ee_quat)
        c_z = 0.5 * (1 + (goal_rot[..., 2] * ee_rot[..., 2]).sum(-1))
        c_y = 0.5 * (1 + (goal_rot[..., 1] * ee_rot[..., 1]).sum(-1))
        r_dist = 1 - torch.tanh(10 * dist)
        r_ori = 0.5 * (c_z + c_y)
        self._err_sum += dist
        self._err_sq += dist**2
        self._err_steps += 1
        self._last_error = dist
        reward = r_ori * r_dist * scale
        return reward, {"dist": r_dist, "ori": r_ori, "error_mm": 1000 * dist}

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        steps = self._err_steps[env_ids].clamp_min(1)
        return {
            "tracking_error_mm": 1000 * self._err_sum[env_ids] / steps,
            "tracking_rms_mm": 1000 * torch.sqrt(self._err_sq[env_ids] / steps),
        }

    def _task_observations(self) -> dict[str, torch.Tensor]:
        be = self.backend
        ee_rot = quat_to_matrix(be.ee_quat)
        goal_pos, goal_quat, _ = self._goal()
        goal_rot = quat_to_matrix(goal_quat)
        return {
            "ee_pos": be.ee_pos - self.base_pos,
            "ee_y_axis": ee_rot[..., 1],
            "ee_z_axis": ee_rot[..., 2],
            "goal_pos": goal_pos - self.base_pos,
            "goal_z_axis": goal_rot[..., 2],
            "goal_y_axis": goal_rot[..., 1],
        }

    def _privileged_observations(self) -> dict[str, torch.Tensor]:
        if not self.task.payload:
            return {}
        return {"log_ball_mass": torch.log10(self.ball_mass)[:, None]}

    # -- for scripted policies and videos -----------------------------------------------------
    def goal(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The current goal pose: position (N, 3) m and orientation (N, 4), world frame."""
        pos, quat, _ = self._goal()
        return pos, quat
