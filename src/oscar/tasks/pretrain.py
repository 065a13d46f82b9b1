"""Task-agnostic pretraining (the paper's section IV-C, the original's "pretrace").

The bare arm (no payload, fixed nominal joint parameters, no randomization) follows random
straight segments between random poses, each followed by a pause; it is the data source of the
DeLaN base model's pretraining. The env is `TraceEnv` with this configuration. Unlike the
original, no randomized mass lands on the last link (its missing-body bug): the arm is
payload-free, as the paper says.

Three distributions:

    train      the original's: segment ends in a 0.3 m box around (0, 0, 1.5) m, the tool
               tilted up to 0.785 rad, 50-150 steps a segment
    workspace  the states all three tasks visit: ends from table height (push, z ~ 1.05 m) to
               above the trace paths (1.85 m), the tool tilted up to 2.3 rad (pour's expert
               tips its pitcher 1.9 rad about world y from a pose 0.4 rad from trace's), 20-100
               steps a segment (the faster motions of push and pour)
    arm        the whole arm and the tasks' states: `workspace`'s segments in 200-step
               episodes, half of which (`PretrainTaskConfig.anywhere_fraction`, drawn per
               episode) start from a pose drawn uniformly over the joint ranges instead of near
               the default pose, with their segments moved rigidly to start at that pose's tool
               pose: the arm moves about wherever it started rather than back to the tasks'
               workspace; its runs' dynamics samples hold the step's midpoint state
               (`PRETRAIN_SAMPLE_STATES`, `oscar.tasks.base.EnvConfig.sample_state`)

A task-space motion leaves most of the joint space unvisited: the tool's path fixes six of the
seven joints and the OSC resolves the seventh toward the default pose, so a motion in the tasks'
workspace keeps the arm in one branch of its inverse kinematics, and a base pretrained on
`workspace` is accurate only near the tasks' states (docs/results/notes.md, "Pretraining the
base" and "A base that knows the whole arm").
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import torch

from oscar.controllers.rotations import quat_conj, quat_mul
from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER
from oscar.sim.randomization import joint_randomization
from oscar.tasks.base import SampleState
from oscar.tasks.trace.config import TraceTaskConfig
from oscar.tasks.trace.env import TraceEnv
from oscar.tasks.trace.paths import StraightConfig

PRETRAIN_DISTRIBUTIONS = ("train", "workspace", "arm")
"""The pretraining task's distributions (module docstring)."""
PRETRAIN_SAMPLE_STATES: dict[str, SampleState] = {
    "train": "end",
    "workspace": "end",
    "arm": "midpoint",
}
"""Distribution -> the state its runs' dynamics samples hold where the run names none
(`oscar.tasks.base.EnvConfig.sample_state`, `oscar.tasks.registry.default_sample_state`): the
arm motion's base is fitted to the step's midpoint state, the state its finite-difference
acceleration belongs to; `train` and `workspace` keep the end state their released bases
were fitted to."""
MAX_POSE_DRAWS = 100
"""Draws of a start pose before `PretrainEnv` gives up finding one where the arm touches
nothing."""


@dataclass
class PretrainTaskConfig(TraceTaskConfig):
    """A pretraining distribution: the bare arm on straight segments."""

    anywhere_fraction: float = 0.0
    """The fraction of episodes (each drawn at its reset) that start anywhere: from a pose drawn
    uniformly over the Panda's joint ranges (`JOINT_LOWER/UPPER`, less `reset_margin`), redrawn
    where the arm touches anything (itself, the stand, the table), their path moved rigidly to
    start at that pose's tool pose (`PretrainEnv.anchor_paths`). The others start near the
    default pose (the env's `reset_noise`) on the path as drawn."""
    reset_margin: float = 0.05
    """The fraction of each joint's range left out at each end by the episodes that start
    anywhere."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.anywhere_fraction <= 1.0:
            raise ValueError(f"anywhere_fraction must be in [0, 1], got {self.anywhere_fraction}")
        if not 0.0 <= self.reset_margin < 0.5:
            raise ValueError(f"reset_margin must be in [0, 0.5), got {self.reset_margin}")


def uniform_poses(n: int, margin: float, generator: torch.Generator) -> torch.Tensor:
    """(n, 7) float64 rad poses drawn uniformly over the joint ranges less `margin` (a fraction
    of each range) at each end."""
    lower, upper = (torch.from_numpy(x) for x in (JOINT_LOWER, JOINT_UPPER))
    lo, hi = lower + margin * (upper - lower), upper - margin * (upper - lower)
    return lo + (hi - lo) * torch.rand(n, 7, generator=generator, dtype=torch.float64)


class PretrainEnv(TraceEnv):
    """The pretraining task's env: `TraceEnv` whose episodes may start anywhere in the joint
    ranges (`PretrainTaskConfig.anywhere_fraction`)."""

    task: PretrainTaskConfig
    _probe: tuple[mujoco.MjModel, mujoco.MjData] | None = None
    """Env 0's model and a data of its own, for the start poses' contact test (built at the
    first draw, the backend's model being built in the base class's constructor)."""

    def _reset_task(self, env_ids: torch.Tensor) -> None:
        # before the base class's reset of history, estimator and controller, which read the
        # arm's state after this hook
        anywhere = env_ids[:0]
        if self.task.anywhere_fraction > 0:
            pick = torch.rand(env_ids.numel(), generator=self.generator)
            anywhere = env_ids[(pick < self.task.anywhere_fraction).to(env_ids.device)]
            if anywhere.numel():
                self.backend.reset(anywhere, self.free_poses(anywhere.numel()).to(self.device))
        super()._reset_task(env_ids)
        if anywhere.numel():
            self.anchor_paths(anywhere)

    def anchor_paths(self, env_ids: torch.Tensor) -> None:
        """Move the paths of envs `env_ids` rigidly (a translation, and a rotation of their
        orientations) so that each starts at its tool's current pose."""
        start_pos, start_quat = self.path_pos[env_ids, :1], self.path_quat[env_ids, :1]
        ee_pos = self.backend.ee_pos[env_ids].to(start_pos.dtype)
        ee_quat = self.backend.ee_quat[env_ids].to(start_quat.dtype)
        turn = quat_mul(ee_quat, quat_conj(start_quat[:, 0]))  # (n, 4) start -> tool
        self.path_pos[env_ids] += ee_pos[:, None] - start_pos
        length = self.path_quat.shape[1]
        quat = quat_mul(turn[:, None].expand(-1, length, 4), self.path_quat[env_ids])
        self.path_quat[env_ids] = quat * torch.where(quat[..., :1] < 0, -1.0, 1.0)

    def free_poses(self, n: int) -> torch.Tensor:
        """(n, 7) rad start poses drawn uniformly (`uniform_poses`), each redrawn until the arm
        touches nothing at rest (MuJoCo's collision detection on env 0's model)."""
        if self._probe is None:
            model = self.backend.env_model(0)
            self._probe = (model, mujoco.MjData(model))
        model, data = self._probe
        poses = uniform_poses(n, self.task.reset_margin, self.generator)
        for i in range(n):
            for _ in range(MAX_POSE_DRAWS):
                data.qpos[:] = model.qpos0
                data.qpos[:7] = poses[i].numpy()
                mujoco.mj_kinematics(model, data)
                mujoco.mj_collision(model, data)
                if data.ncon == 0:
                    break
                poses[i] = uniform_poses(1, self.task.reset_margin, self.generator)[0]
            else:
                raise RuntimeError(
                    f"no start pose without contact in {MAX_POSE_DRAWS} draws "
                    f"(reset_margin {self.task.reset_margin})"
                )
        return poses


def pretrain_config(distribution: str = "train") -> PretrainTaskConfig:
    """The pretraining distribution `distribution` (`PRETRAIN_DISTRIBUTIONS`): straight
    segments, 400-step episodes (`arm`: 200)."""
    if distribution not in PRETRAIN_DISTRIBUTIONS:
        raise ValueError(
            f"unknown pretrain distribution {distribution!r}; valid: {list(PRETRAIN_DISTRIBUTIONS)}"
        )
    path = (
        StraightConfig()
        if distribution == "train"
        else StraightConfig(
            center=(0.0, 0.0, 1.45),
            center_pos_noise=0.05,
            extent=(0.3, 0.3, 0.35),
            rot_magnitude=2.3,
            segment_steps=(60, 40),
        )
    )
    return PretrainTaskConfig(
        name="pretrain",
        distribution=distribution,
        episode_length=200 if distribution == "arm" else 400,
        anywhere_fraction=0.5 if distribution == "arm" else 0.0,
        default_qpos=tuple(DEFAULT_QPOS["pretrain"]),
        path=path,
        payload=False,
        joints=joint_randomization("pretrain"),
    )
