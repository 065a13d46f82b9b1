"""Batched task environments (rsl_rl VecEnv), their paths, and the task registry."""

from oscar.tasks.base import EnvConfig, Scene, TaskConfig, TaskEnv
from oscar.tasks.registry import distributions, make_env, task_config, task_names

__all__ = [
    "EnvConfig",
    "Scene",
    "TaskConfig",
    "TaskEnv",
    "distributions",
    "make_env",
    "task_config",
    "task_names",
]
