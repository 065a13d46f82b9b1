"""Batched task environments (rsl_rl VecEnv), the task registry, and the one episode loop.

`base` is the env every task subclasses; each task is a package (`trace`, `push`, `pour`: its
config and distributions, scene and geometry, env and scripted expert); `pretrain` is the trace
env's pretraining distribution; `scene` and `rewards` hold what the tasks share; `episodes` runs a
policy for whole episodes and collects their metrics; `dynamics_source` builds the model an env's
controller reads, by name or from a learned model; `checkpoint` saves and restores the state each
part of an env declares.
"""

from oscar.tasks.base import EnvConfig, Scene, TaskConfig, TaskEnv, env_device
from oscar.tasks.dynamics_source import StepDynamics, dynamics_source_names
from oscar.tasks.episodes import Episodes, run_episodes
from oscar.tasks.registry import (
    TaskMetric,
    default_sample_state,
    distributions,
    make_env,
    task_config,
    task_metric,
    task_metrics,
    task_names,
)

__all__ = [
    "EnvConfig",
    "Episodes",
    "Scene",
    "TaskConfig",
    "TaskEnv",
    "TaskMetric",
    "StepDynamics",
    "default_sample_state",
    "distributions",
    "dynamics_source_names",
    "env_device",
    "make_env",
    "run_episodes",
    "task_config",
    "task_metric",
    "task_metrics",
    "task_names",
]
