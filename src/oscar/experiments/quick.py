"""The quick end-to-end run of the paper's procedure on path tracing, sized for a laptop CPU.

1. `pretrain`: the DeLaN base from scratch on the pretraining task (bare arm, random segments).
2. `train` OSCAR on trace from that base (frozen base, residual + extrinsics), and OSC (VICES)
   with MuJoCo's true model, same PPO settings and seed.
3. `eval` both, deterministic, on the train and zero-shot distributions.
4. A comparison table (printed and `comparison.json`), learning curves (`learning_curves.png`)
   and a video of OSCAR on the zero-shot squares (`oscar_zero_shot.mp4`).

At the default size this is a smoke-scale run (minutes, far from converged): it shows the
machinery end to end, not the paper's numbers; those need `--preset paper` on a GPU.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from oscar.experiments.plots import learning_curves
from oscar.files import write_json
from oscar.rl.config import TrainConfig
from oscar.rl.evaluate import evaluate
from oscar.rl.phases import PRETRAIN_TASK, run_config
from oscar.rl.runner import train as train_run


@dataclass
class QuickConfig:
    """Sizes of the quick pipeline."""

    out: Path = Path("outputs/quick")
    """Folder for the runs, the table, the plot and the video."""
    num_envs: int = 128
    """Parallel envs of every training run."""
    pretrain_iterations: int = 80
    """PPO iterations of the pretraining run. The base's mass-matrix error is still large after
    this many, so at the quick size OSCAR starts from a poor model and trails OSC (the error
    against iterations: docs/results/notes.md, "Quick pretraining length")."""
    train_iterations: int = 40
    """PPO iterations of each task training run."""
    eval_episodes: int = 4
    """Evaluation episodes per distribution."""
    seed: int = 1
    """Seed of every run."""


def pretrain_run_config(cfg: QuickConfig, run_dir: str | Path) -> TrainConfig:
    """The pipeline's pretraining run: the quick preset's pretraining at the pipeline's size."""
    return run_config("quick", PRETRAIN_TASK, iterations=cfg.pretrain_iterations,
                      num_envs=cfg.num_envs, seed=cfg.seed, run_dir=str(run_dir))  # fmt: skip


def run_quick(cfg: QuickConfig) -> dict:
    """Run the pipeline; returns the comparison table."""
    start = time.time()
    out = cfg.out
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} exists and is not empty: remove it or pass another --out")
    base = dict(num_envs=cfg.num_envs, seed=cfg.seed)
    pre = train_run(pretrain_run_config(cfg, out / "pretrain"))
    runs = {
        "oscar": train_run(
            run_config(
                "quick",
                "trace",
                controller="oscar",
                pretrained=str(pre),
                iterations=cfg.train_iterations,
                run_dir=str(out / "trace_oscar"),
                **base,
            )
        ),  # fmt: skip
        "osc": train_run(
            run_config(
                "quick",
                "trace",
                controller="osc",
                iterations=cfg.train_iterations,
                run_dir=str(out / "trace_osc"),
                **base,
            )
        ),  # fmt: skip
    }
    table: dict[str, dict] = {}
    for name, run in runs.items():
        for dist in ("train", "zero_shot"):
            video = (
                out / f"{name}_zero_shot.mp4" if (name == "oscar" and dist == "zero_shot") else None
            )
            res = evaluate(
                run,
                dist,
                episodes=cfg.eval_episodes,
                num_envs=min(4, cfg.eval_episodes),
                video=video,
            )
            table.setdefault(name, {})[dist] = {
                "tracking_error_mm": res["tracking_error_mm"]["mean"],
                "tracking_error_mm_std": res["tracking_error_mm"]["std"],
                "return": res["return"]["mean"],
            }
    plot = learning_curves(
        {"oscar": runs["oscar"], "osc": runs["osc"]},
        ["Metric/tracking_error_mm", "mean_return"],
        out / "learning_curves.png",
        labels={"Metric/tracking_error_mm": "tracking error (mm)", "mean_return": "episode return"},
        title=f"trace, {cfg.num_envs} envs, {cfg.train_iterations} iterations",
    )
    learning_curves(
        {"pretrain": pre},
        ["model/H_rel_err", "model/gravity_err_nm"],
        out / "pretrain_model_error.png",
        labels={
            "model/H_rel_err": "H relative error",
            "model/gravity_err_nm": "gravity error (N m)",
        },
    )
    write_json(out / "comparison.json", table)
    print(
        f"\n{'controller':>10} {'train err mm':>13} {'zero-shot err mm':>17} {'train return':>13}"
    )
    for name, row in table.items():
        print(f"{name:>10} {row['train']['tracking_error_mm']:>13.1f} {row['zero_shot']['tracking_error_mm']:>17.1f}"
              f" {row['train']['return']:>13.1f}")  # fmt: skip
    print(
        f"plots: {plot}, {out / 'pretrain_model_error.png'}; video: {out / 'oscar_zero_shot.mp4'}"
    )
    print(f"quick pipeline done in {(time.time() - start) / 60:.1f} min")
    return dataclasses.asdict(cfg) | {"table": table}


if __name__ == "__main__":
    torch.set_num_threads(2)
    run_quick(QuickConfig())
