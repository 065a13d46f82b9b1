"""Task-agnostic pretraining (the paper's section IV-C, the original's "pretrace").

The bare arm (no payload, fixed nominal joint parameters, no randomization) follows random
straight segments between random poses, each followed by a pause; it is the data source of the
DeLaN base model's pretraining. The env is `TraceEnv` with this configuration. Unlike the
original, no randomized mass lands on the last link (its missing-body bug): the arm is
payload-free, as the paper says.
"""

from __future__ import annotations

from oscar.robot.panda import DEFAULT_QPOS
from oscar.sim.randomization import joint_randomization
from oscar.tasks.trace.config import TraceTaskConfig
from oscar.tasks.trace.paths import StraightConfig


def pretrain_config(distribution: str = "train") -> TraceTaskConfig:
    """The pretraining distribution (only "train" exists): straight segments, 400-step episodes."""
    if distribution != "train":
        raise ValueError(f"unknown pretrain distribution {distribution!r}; valid: ['train']")
    return TraceTaskConfig(
        name="pretrain",
        distribution="train",
        episode_length=400,
        default_qpos=tuple(DEFAULT_QPOS["pretrain"]),
        path=StraightConfig(),
        payload=False,
        joints=joint_randomization("pretrain"),
    )
