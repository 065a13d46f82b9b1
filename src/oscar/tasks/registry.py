"""Tasks and their distributions by name."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from oscar.tasks.base import EnvConfig, SampleState, TaskConfig, TaskEnv
from oscar.tasks.dynamics_source import DynamicsRequest
from oscar.tasks.pour.config import pour_config
from oscar.tasks.pour.env import PourEnv
from oscar.tasks.pretrain import (
    PRETRAIN_DISTRIBUTIONS,
    PRETRAIN_SAMPLE_STATES,
    PretrainEnv,
    pretrain_config,
)
from oscar.tasks.push.config import push_config
from oscar.tasks.push.env import PushEnv
from oscar.tasks.trace.config import trace_config
from oscar.tasks.trace.env import TraceEnv


@dataclass(frozen=True)
class TaskMetric:
    """A task's headline metric: the episode metric the paper's Table I gives for it."""

    key: str
    """The episode metric's name: in `eval.json`, and `Metric/<key>` in a run's records."""
    label: str
    """Its name in the tables, with their unit ("tracking error (mm)")."""
    scale: float
    """Factor from the metric's value to the tables' unit (100: a fraction as a percentage)."""
    higher_is_better: bool
    """Whether a higher value is better."""
    short: str
    """Its name on the one line per training iteration (`oscar.rl.progress`)."""
    fmt: str
    """The format of its value on that line."""

    @property
    def record_key(self) -> str:
        """Its key in a run's per-iteration records (`metrics.json`)."""
        return f"Metric/{self.key}"


@dataclass(frozen=True)
class TaskEntry:
    """How to build one task."""

    env_class: type[TaskEnv]
    """The env class."""
    config: Callable[[str], TaskConfig]
    """Distribution name -> a fresh task config."""
    distributions: tuple[str, ...]
    """The valid distribution names."""
    metric: TaskMetric | None = None
    """Its headline metric (None: the pretraining task, whose product is the model)."""
    sample_states: Mapping[str, SampleState] = field(default_factory=dict)
    """Distribution -> the state its runs' dynamics samples hold where the run names none
    (`EnvConfig.sample_state`); a distribution not in it: "end"."""


_PHASES = ("train", "zero_shot", "finetune")
TASKS: dict[str, TaskEntry] = {
    "pretrain": TaskEntry(
        PretrainEnv,
        pretrain_config,
        PRETRAIN_DISTRIBUTIONS,
        sample_states=PRETRAIN_SAMPLE_STATES,
    ),
    "trace": TaskEntry(
        TraceEnv,
        trace_config,
        _PHASES,
        TaskMetric("tracking_error_mm", "tracking error (mm)", 1.0, False, "tracking", "{:.1f} mm"),
    ),
    "push": TaskEntry(
        PushEnv,
        push_config,
        _PHASES,
        TaskMetric("completed", "% completed", 100.0, True, "completed", "{:.2f}"),
    ),
    "pour": TaskEntry(
        PourEnv,
        pour_config,
        _PHASES,
        TaskMetric("fill_fraction", "% filled", 100.0, True, "fill", "{:.2f}"),
    ),
}
"""Task name -> its entry; the headline metrics are the paper's (trace: the mean tracking error
in mm, push: % of the path completed, pour: % of the cup filled)."""


def task_names() -> list[str]:
    """The registered task names."""
    return list(TASKS)


def _entry(task: str) -> TaskEntry:
    try:
        return TASKS[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; valid: {task_names()}") from None


def task_metric(task: str) -> TaskMetric:
    """A task's headline metric (a ValueError for the pretraining task or an unknown name)."""
    metric = _entry(task).metric
    if metric is None:
        raise ValueError(
            f"task {task!r} has no headline metric; tasks with one: {list(task_metrics())}"
        )
    return metric


def task_metrics() -> dict[str, TaskMetric]:
    """Task -> headline metric, for the tasks that have one (in the registry's order)."""
    return {name: e.metric for name, e in TASKS.items() if e.metric is not None}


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


def default_sample_state(task: str, distribution: str) -> SampleState:
    """The state the dynamics samples of a run of `task`'s `distribution` hold where the run
    names none (`EnvConfig.sample_state`): the distribution's entry in the task's
    `TaskEntry.sample_states`, else "end"."""
    entry = _entry(task)
    if distribution not in entry.distributions:
        raise ValueError(
            f"unknown distribution {distribution!r} of task {task!r}; valid: {list(entry.distributions)}"
        )
    return entry.sample_states.get(distribution, "end")


def make_env(
    task: str,
    distribution: str = "train",
    env: EnvConfig | None = None,
    dynamics: DynamicsRequest = None,
    task_cfg: TaskConfig | None = None,
) -> TaskEnv:
    """Build a task env.

    Args:
      task: one of `task_names()`.
      distribution: one of `distributions(task)`.
      env: env options (size, controller, seed...); if None the defaults, with the
        distribution's sample state (`default_sample_state`).
      dynamics: the dynamics source for a controller that reads a model: a name of
        `oscar.tasks.dynamics_source.dynamics_source_names()`, a learned model, or None for the
        controller's default (see `TaskEnv`).
      task_cfg: a task config to use instead of the named distribution's default.
    """
    entry = _entry(task)
    cfg = task_cfg if task_cfg is not None else task_config(task, distribution)
    if env is None:
        env = EnvConfig(sample_state=default_sample_state(task, distribution))
    return entry.env_class(env, cfg, dynamics)
