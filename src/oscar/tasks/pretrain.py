"""Task-agnostic pretraining (the paper's section IV-C, the original's "pretrace").

The bare arm (no payload, fixed nominal joint parameters, no randomization) follows random
straight segments between random poses, each followed by a pause; it is the data source of the
DeLaN base model's pretraining. The env is `TraceEnv` with this configuration. Unlike the
original, no randomized mass lands on the last link (its missing-body bug): the arm is
payload-free, as the paper says.

Two distributions:

    train      the original's: segment ends in a 0.3 m box around (0, 0, 1.5) m, the tool
               tilted up to 0.785 rad, 50-150 steps a segment
    workspace  the states all three tasks visit: ends from table height (push, z ~ 1.05 m) to
               above the trace paths (1.85 m), the tool tilted up to 2.3 rad (pour's expert
               tips its pitcher 1.9 rad about world y from a pose 0.4 rad from trace's), 20-100
               steps a segment (the faster motions of push and pour)

The base is meant to be task-agnostic, yet it is accurate only where its pretraining motion took
the arm: a base pretrained on `train` is several times less accurate on the states of the pour
expert than on those of trace or push (docs/results/notes.md, "Pretraining motion").
"""

from __future__ import annotations

from oscar.robot.panda import DEFAULT_QPOS
from oscar.sim.randomization import joint_randomization
from oscar.tasks.trace.config import TraceTaskConfig
from oscar.tasks.trace.paths import StraightConfig

PRETRAIN_DISTRIBUTIONS = ("train", "workspace")
"""The pretraining task's distributions (module docstring)."""


def pretrain_config(distribution: str = "train") -> TraceTaskConfig:
    """The pretraining distribution `distribution` (`PRETRAIN_DISTRIBUTIONS`): straight
    segments, 400-step episodes."""
    if distribution not in PRETRAIN_DISTRIBUTIONS:
        raise ValueError(f"unknown pretrain distribution {distribution!r}; valid: "
                         f"{list(PRETRAIN_DISTRIBUTIONS)}")  # fmt: skip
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
    return TraceTaskConfig(
        name="pretrain",
        distribution=distribution,
        episode_length=400,
        default_qpos=tuple(DEFAULT_QPOS["pretrain"]),
        path=path,
        payload=False,
        joints=joint_randomization("pretrain"),
    )
