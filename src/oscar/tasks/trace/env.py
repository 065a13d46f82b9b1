"""Path tracing (the paper's section V-A, the original's `Trace` task).

The arm carries a closed pitcher with a free ball rolling inside (a shifting payload) and must
keep its flange on a moving goal pose: circles in training, squares with a heavier payload
zero-shot, a long cursive stroke for finetuning (`oscar.tasks.trace.paths`). The same env
without payload on straight segments is the task-agnostic pretraining task
(`oscar.tasks.pretrain`). The scene: `oscar.tasks.trace.scene`.

Observations per frame (18, stacked x3 = 54 as the original), positions relative to the robot
base: flange position (3), flange y and z axes (3 + 3, unit vectors; the original scales them by
0.01), goal position (3), goal z and y axes (3 + 3).

Reward (every step, in [0, 1]), with the goal the action was chosen for (the previous step's):
  d = |goal_pos - ee_pos|,  r_dist = 1 - tanh(10 d),
  r_ori = 1/2 (1/2 (1 + cos angle(z_goal, z_ee)) + 1/2 (1 + cos angle(y_goal, y_ee))),
  r = r_ori * r_dist * reward_scale (0.1 on the cursive path's lead-in and lead-out).

Metric: the flange's tracking error in mm, mean and RMS over the episode, at its end. Drawn
per episode (`episode_parameters`): the path's parameters (`path_<name>`,
`oscar.tasks.trace.paths.Path.params`) and the ball's mass, beside the joint parameters.
"""

from __future__ import annotations

import math

import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.robot.panda import PandaConfig
from oscar.tasks.base import EnvConfig, Scene, TaskEnv
from oscar.tasks.dynamics_source import DynamicsRequest
from oscar.tasks.rewards import RewardTerm, axis_alignment, reward_terms, tanh_kernel
from oscar.tasks.trace.config import TraceTaskConfig, trace_config
from oscar.tasks.trace.geometry import ROBOT_BASE
from oscar.tasks.trace.paths import sample_paths
from oscar.tasks.trace.scene import build_trace_scene


# -- reward terms -------------------------------------------------------------------------------
def goal_distance(env: TraceEnv) -> torch.Tensor:
    """(N,) m d = |goal_pos - ee_pos|, to the goal the action was chosen for (the previous
    step's)."""
    goal_pos, _, _ = env.goal_at(-1)
    return (goal_pos - env.backend.ee_pos).norm(dim=-1)


def distance_reward(env: TraceEnv, scale: float) -> torch.Tensor:
    """(N,) r_dist = 1 - tanh(scale d)."""
    return tanh_kernel(goal_distance(env), scale)


def orientation_reward(env: TraceEnv) -> torch.Tensor:
    """(N,) r_ori = 1/2 (1/2 (1 + z_goal . z_ee) + 1/2 (1 + y_goal . y_ee)), against the goal the
    action was chosen for."""
    _, goal_quat, _ = env.goal_at(-1)
    goal_rot = quat_to_matrix(goal_quat)
    ee_rot = quat_to_matrix(env.backend.ee_quat)
    c_z = axis_alignment(goal_rot[..., 2], ee_rot[..., 2])
    c_y = axis_alignment(goal_rot[..., 1], ee_rot[..., 1])
    return 0.5 * (c_z + c_y)


def trace_reward_terms(task: TraceTaskConfig) -> tuple[RewardTerm, ...]:
    """The trace reward's terms, the same for every distribution: "dist" (r_dist, tanh scale
    10 / m) and "ori" (r_ori)."""
    return (
        RewardTerm("dist", distance_reward, {"scale": 10.0}),
        RewardTerm("ori", orientation_reward),
    )


class TraceEnv(TaskEnv):
    """Path tracing with a shifting payload (and, without payload, the pretraining task)."""

    task: TraceTaskConfig

    checkpoint_state = (
        *TaskEnv.checkpoint_state,
        "base_pos",
        "path_pos",
        "path_quat",
        "path_scale",
        "ball_mass",
        "path_params",
        "_err_sum",
        "_err_sq",
        "_err_steps",
    )
    """The base's, the episode's paths and ball mass, and the tracking-error sums."""

    def __init__(
        self, cfg: EnvConfig, task: TraceTaskConfig | None = None, dynamics: DynamicsRequest = None
    ):
        super().__init__(cfg, task or trace_config("train"), dynamics)

    def _allocate(self) -> None:
        n, length = self.num_envs, self.task.episode_length
        f64 = {"dtype": torch.float64, "device": self.device}
        self.base_pos = torch.tensor(ROBOT_BASE, **f64)
        self.path_pos = torch.zeros(n, length, 3, **f64)
        """(N, L, 3) m each env's goal positions over the episode, world frame."""
        self.path_quat = torch.zeros(n, length, 4, **f64)
        """(N, L, 4) each env's goal orientations over the episode."""
        self.path_scale = torch.ones(n, length, **f64)
        """(N, L) each env's reward scale over the episode."""
        self.ball_mass = torch.zeros(n, **f64)
        """(N,) kg this episode's ball mass (0 without payload)."""
        self.path_params: dict[str, torch.Tensor] = {}
        """This episode's path parameters by name, (N, ...) each (`Path.params`; filled at the
        first reset)."""
        self._err_sum = torch.zeros(n, **f64)
        self._err_sq = torch.zeros(n, **f64)
        self._err_steps = torch.zeros(n, **f64)
        self.reward_terms = trace_reward_terms(self.task)
        """The reward's named terms."""

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        return build_trace_scene(self.task, panda)

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        t = self.task
        path = sample_paths(t.path, env_ids.numel(), t.episode_length, self.generator, t.workspace)
        self.path_pos[env_ids] = path.pos.to(self.device)  # drawn on the CPU
        self.path_quat[env_ids] = path.quat.to(self.device)
        self.path_scale[env_ids] = path.reward_scale.to(self.device)
        for name, value in path.params.items():
            if name not in self.path_params:
                shape = (self.num_envs, *value.shape[1:])
                self.path_params[name] = torch.zeros(shape, dtype=value.dtype, device=self.device)
            self.path_params[name][env_ids] = value.to(self.device)
        for buf in (self._err_sum, self._err_sq, self._err_steps):
            buf[env_ids] = 0.0
        if t.payload:
            density = t.ball_density.sample((env_ids.numel(),), self.generator).to(self.device)
            mass = density * (4.0 / 3.0) * math.pi * t.ball_radius**3
            self.ball_mass[env_ids] = mass
            self.backend.set_body_mass(env_ids, "ball", mass)
            self.backend.commit_model(env_ids)
            center = self.backend.site_pos("pitcher_site")[env_ids].clone()
            quat = torch.tensor(
                [1.0, 0.0, 0.0, 0.0], dtype=torch.float64, device=self.device
            ).expand(env_ids.numel(), 4)
            self.backend.set_free_body(env_ids, "ball", center, quat)

    # -- per step -----------------------------------------------------------------------------
    def goal_at(self, offset: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Goal position (N, 3) m, orientation (N, 4) and reward scale (N,) at the episode step
        plus `offset` (clamped to the path), world frame."""
        index = (self.episode_length_buf + offset).clamp(0, self.task.episode_length - 1)
        rows = torch.arange(self.num_envs, device=self.device)
        return self.path_pos[rows, index], self.path_quat[rows, index], self.path_scale[rows, index]

    show_goal: bool = False
    """Move the green goal marker with the goal (for videos; off in training)."""

    def _advance(self) -> None:
        # the goal itself is indexed by the episode step
        if self.show_goal:
            self.backend.mocap_pos[:, 0] = self.goal_at()[0]

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        values = reward_terms(self, self.reward_terms)
        dist = goal_distance(self)
        self._err_sum += dist
        self._err_sq += dist**2
        self._err_steps += 1
        _, _, scale = self.goal_at(-1)
        reward = values["ori"] * values["dist"] * scale
        return reward, {**values, "error_mm": 1000 * dist}

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        steps = self._err_steps[env_ids].clamp_min(1)
        return {
            "tracking_error_mm": 1000 * self._err_sum[env_ids] / steps,
            "tracking_rms_mm": 1000 * torch.sqrt(self._err_sq[env_ids] / steps),
        }

    def episode_parameters(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """The joint parameters (`TaskEnv.episode_parameters`), the path's (`path_center` (n, 3)
        m, `path_radius` m and so on: `Path.params`, world frame) and, with the payload, the
        ball's mass `ball_mass` (n,) kg."""
        out = super().episode_parameters(env_ids)
        out.update({f"path_{k}": v[env_ids] for k, v in self.path_params.items()})
        if self.task.payload:
            out["ball_mass"] = self.ball_mass[env_ids]
        return out

    def _task_observations(self) -> dict[str, torch.Tensor]:
        be = self.backend
        ee_rot = quat_to_matrix(be.ee_quat)
        goal_pos, goal_quat, _ = self.goal_at()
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
        pos, quat, _ = self.goal_at()
        return pos, quat
