"""Learning curves as PNG files: of a grid's runs from their result files (`plot_curves`,
`plot_pretrain`, the report's figures), and of run directories from their `metrics.json`
(`learning_curves`, `make demo`'s). matplotlib draws off screen (Agg)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from oscar.experiments.analysis.results import Results, variant_label
from oscar.experiments.analysis.stats import mean_curve
from oscar.rl.runs import METRICS_FILE
from oscar.tasks.registry import task_metric


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_curves(res: Results, kind: str, path: Path) -> Path | None:
    """The task metric and the return of the train or finetune runs (`kind`) against env
    steps, mean +- std over seeds, a column per task; None (nothing written) without data."""
    plt = _pyplot()
    spec = res.spec
    keys = (None, "mean_return")  # None: the task metric
    fig, axes = plt.subplots(2, len(spec.tasks), figsize=(5.5 * len(spec.tasks), 7), squeeze=False)
    drawn = False
    for j, t in enumerate(spec.tasks):
        m = task_metric(t)
        for i, key in enumerate(keys):
            ax = axes[i][j]
            k = m.record_key if key is None else key
            for v in spec.controllers:
                x, y, sd = res.curve(t, v, kind, k)
                if len(x):
                    drawn = True
                    (line,) = ax.plot(x / 1e6, y, label=variant_label(v))
                    ax.fill_between(x / 1e6, y - sd, y + sd, color=line.get_color(), alpha=0.2)
            ax.set_xlabel("env steps (M)")
            ax.set_ylabel(m.label if key is None else "episode return")
            ax.set_title(f"{t}, {kind}")
            ax.grid(alpha=0.3)
            if i == 0 and ax.lines:
                ax.legend(fontsize=7)
    if not drawn:
        plt.close(fig)
        return None
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_pretrain(res: Results, path: Path) -> Path | None:
    """The pretraining's model errors against env steps, mean +- std over seeds; None without
    data."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    drawn = False
    for ax, key, label in zip(
        axes,
        ("model/H_rel_err", "model/gravity_err_nm"),
        ("H relative error", "gravity error (N m)"),
        strict=True,
    ):
        curves = []
        for seed in res.spec.seeds:
            r = res.results.get(f"pretrain/s{seed}")
            pts = [(p["env_steps"], p[key]) for p in (r or {}).get("curve", []) if key in p]
            if pts:
                x, y = zip(*pts, strict=True)
                curves.append((x, y))
        x, y, sd = mean_curve(curves)
        if len(x):
            drawn = True
            ax.plot(x / 1e6, y)
            ax.fill_between(x / 1e6, y - sd, y + sd, alpha=0.2)
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if not drawn:
        plt.close(fig)
        return None
    fig.suptitle("pretraining: the base model against MuJoCo (mean ± std over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# -- run directories -----------------------------------------------------------------------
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
    plt = _pyplot()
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
