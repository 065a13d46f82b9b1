"""Where a training run's scalars go, by name: rsl_rl's own log writers, chosen through its
config's `logger` key (`to_rsl_rl_dict`).

    tensorboard   TensorBoard event files in the run directory (rsl_rl's default)
    wandb         Weights & Biases (rsl_rl's `WandbLogWriter`, which also writes the TensorBoard
                  files); the `wandb` extra. `WANDB_MODE=offline` keeps the run on the disk
                  (under `WANDB_DIR`, or ./wandb), to `wandb sync` later
    none          nothing besides the run's own files (`NullLogWriter`)

Every logger keeps the run's own records: config.json, metrics.json (one record per iteration)
and the checkpoints. rsl_rl's runner saves checkpoints only while it has a writer, so `none` is
a writer that writes nothing rather than no writer.
"""

from __future__ import annotations

import importlib.util
from typing import Any

from rsl_rl.utils.log_writer import LogWriter

from oscar.errors import UserError

LOGGERS = ("tensorboard", "wandb", "none")
"""The logger names, the default first."""

WANDB_PROJECT = "oscar-mujoco"
"""The Weights & Biases project runs log to (each run named after its directory)."""


class NullLogWriter(LogWriter):
    """rsl_rl's log writer that writes nothing (`--logger none`)."""

    def __init__(self, log_dir: str) -> None:
        """Args: log_dir: the run directory (unused: rsl_rl passes it to every writer)."""
        self.log_dir = log_dir

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        """Drop the scalar."""


def check_logger(name: str) -> None:
    """A UserError unless `name` is a logger this install can use: one of `LOGGERS`, and for
    wandb the package installed (checked before a run builds or writes anything)."""
    if name not in LOGGERS:
        raise UserError(f"unknown logger {name!r}; valid: {list(LOGGERS)}")
    if name == "wandb" and importlib.util.find_spec("wandb") is None:
        raise UserError("--logger wandb needs the wandb package: pip install 'oscar-mujoco[wandb]'")


def rsl_rl_logger(name: str) -> str | dict[str, Any]:
    """rsl_rl's `logger` config entry of a logger name (a UserError naming the valid ones for
    another)."""
    if name == "tensorboard":
        return "tensorboard"
    if name == "wandb":
        return {"class_name": "WandbLogWriter", "project_name": WANDB_PROJECT}
    if name == "none":
        return {"class_name": f"{__name__}:NullLogWriter"}
    raise UserError(f"unknown logger {name!r}; valid: {list(LOGGERS)}")


__all__ = ["LOGGERS", "WANDB_PROJECT", "NullLogWriter", "check_logger", "rsl_rl_logger"]
