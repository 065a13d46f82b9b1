"""Tasks and their distributions by name."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from oscar.tasks.base import EnvConfig, TaskConfig, TaskEnv
from oscar.tasks.pour.config import pour_config
from oscar.tasks.pour.env import PourEnv
from oscar.tasks.pretrain import PRETRAIN_DISTRIBUTIONS, PretrainEnv, pretrain_config
from oscar.tasks.push.config import push_config
from oscar.tasks.push.env import PushEnv
from oscar.tasks.trace.config import trace_config
from oscar.tasks.trace.env import TraceEnv


@dataclass(frozen=True)
class TaskEntry:
    """How to build one task."""

    env_class: type[TaskEnv]
    """The env class."""
    config: Callable[[str], TaskConfig]
    """Distribution name -> a fresh task config."""
    distributions: tuple[str, ...]
    """The valid distribution names."""


TASKS: dict[str, TaskEntry] = {
    "pretrain": TaskEntry(PretrainEnv, pretrain_config, PRETRAIN_DISTRIBUTIONS),
    "trace": TaskEntry(TraceEnv, trace_config, ("train", "zero_shot", "finetune")),
    "push": TaskEntry(PushEnv, push_config, ("train", "zero_shot", "finetune")),
    "pour": TaskEntry(PourEnv, pour_config, ("train", "zero_shot", "finetune")),
}


def task_names() -> list[str]:
    """The registered task names."""
    return list(TASKS)


def _entry(task: str) -> TaskEntry:
    try:
        return TASKS[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; valid: {task_names()}") from None


def distributions(task: str) -> tuple[str, ...]:
    """The distribution names of a task."""
    return _entry(task).distributions


def task_config(task: str, distribution: str = "train") -> TaskConfig:
    """A fresh config of a task's named distribution."""
    entry = _entry(task)
    if distribution not in entry.distributions:
        raise ValueError(
            f"unknown distribution {distribution!r} of task {task!r}; valid: {list(entry.distributions)}"
        )
    return entry.config(distribution)


def make_env(
    task: str,
    distribution: str = "train",
    env: EnvConfig | None = None,
    dynamics: Any = None,
    task_cfg: TaskConfig | None = None,
) -> TaskEnv:
    """Build a task env.

    Args:
      task: one of `task_names()`.
      distribution: one of `distributions(task)`.
      env: env options (size, controller, seed...); defaults if None.
      dynamics: the dynamics source for a controller that reads a model (see `TaskEnv`).
      task_cfg: a task config to use instead of the named distribution's default.
    """
    entry = _entry(task)
    cfg = task_cfg if task_cfg is not None else task_config(task, distribution)
    return entry.env_class(env or EnvConfig(), cfg, dynamics)
