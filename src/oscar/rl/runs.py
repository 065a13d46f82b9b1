"""Run directories: what a training run writes where, and reading it back.

A run directory holds, written before training starts: `config.json` (the resolved
`TrainConfig`), `versions.json` (Python, packages, git commit and dirty state); then TensorBoard
scalars and rsl_rl's `git/` diff, checkpoints `model_<i>.pt` (written atomically), and
`metrics.json` (one record per iteration). An evaluation adds `eval.json`.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

import torch

from oscar.rl.config import TrainConfig, config_from_dict

CONFIG_FILE, VERSIONS_FILE, METRICS_FILE = "config.json", "versions.json", "metrics.json"


class RunError(ValueError):
    """A run cannot be started as asked (bad directory, pretraining run, checkpoint...)."""


def load_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The `TrainConfig` a run directory was started with."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise RunError(f"{run_dir} is not a run directory: it has no {CONFIG_FILE}")
    return config_from_dict(json.loads(path.read_text()))


def checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """The run's checkpoints, oldest first."""
    found = [p for p in Path(run_dir).glob("model_*.pt") if p.stem.split("_")[-1].isdigit()]
    return sorted(found, key=lambda p: int(p.stem.split("_")[-1]))


def latest_checkpoint(run_dir: str | os.PathLike) -> Path:
    """The run's newest checkpoint (a RunError if it has none)."""
    found = checkpoints(run_dir)
    if not found:
        raise RunError(f"no checkpoint (model_*.pt) in {run_dir}")
    return found[-1]


def read_records(run_dir: str | os.PathLike, upto: int) -> list[dict[str, Any]]:
    """The run's per-iteration records of the iterations before `upto` ([] without a file)."""
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return []
    return [r for r in json.loads(path.read_text()) if r["iteration"] < upto]


def default_run_dir(cfg: TrainConfig) -> Path:
    """runs/<phase>_<task>_<controller>_s<seed>_<date>-<time>."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.phase}_{cfg.task}_{cfg.controller}_s{cfg.seed}_{stamp}"


def versions() -> dict[str, Any]:
    """Python, package versions and the git state of the source tree."""
    import mujoco
    import numpy
    import rsl_rl

    import oscar

    out: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "oscar": oscar.__version__,
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "rsl_rl": getattr(rsl_rl, "__version__", "5.5.1"),
        "time": datetime.datetime.now().isoformat(timespec="seconds"),
    }
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=10
        )
        status = subprocess.run(
            ["git", "status", "--porcelain"], cwd=src, capture_output=True, text=True, timeout=10
        )
        out["git_commit"] = commit.stdout.strip() or None
        out["git_dirty"] = bool(status.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        out["git_commit"], out["git_dirty"] = None, None
    return out
