"""Learning curves from run directories' `metrics.json`."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from oscar.rl.runs import METRICS_FILE  # noqa: E402


def load_metrics(run_dir: str | Path) -> list[dict]:
    """A run's per-iteration records."""
    return json.loads((Path(run_dir) / METRICS_FILE).read_text())


def learning_curves(
    runs: dict[str, str | Path],
    keys: Sequence[str],
    path: str | Path,
    labels: dict[str, str] | None = None,
    title: str = "",
) -> Path:
    """One panel per metric key, one line per run, against env steps; saved as a PNG.

    Records without a key (an iteration where no episode ended) are skipped for that key.
    """
    labels = labels or {}
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.6), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        for name, run in runs.items():
            recs = [r for r in load_metrics(run) if key in r]
            if recs:
                ax.plot([r["env_steps"] / 1e6 for r in recs], [r[key] for r in recs], label=name)
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel(labels.get(key, key))
        ax.grid(alpha=0.3)
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
