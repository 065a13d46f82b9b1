"""`make demo` (`oscar quick`): the paper's procedure end to end on path tracing, sized for a
laptop CPU.

1. `pretrain`: the DeLaN base from scratch on the pretraining task (bare arm, random segments).
2. `train` OSCAR on trace from that base (frozen base, residual + extrinsics), and OSC (VICES)
   with MuJoCo's true model, same PPO settings and seed.
3. `eval` both, deterministic, on the train and zero-shot distributions.
4. A comparison table (printed and `comparison.json`), learning curves (`learning_curves.png`)
   and the pretraining's model-error curve (`pretrain_model_error.png`).
5. The released policies (`models/trace_osc`, `models/trace_oscar`: trained by this project
   to convergence with the same budget, `models/README.md`), evaluated on the train and
   zero-shot distributions beside the paper's Table I trace numbers (printed and
   `released.json`), and one zero-shot square with the heavy ball side by side on video, OSC on
   the left and OSCAR on the right (`osc_vs_oscar_zero_shot.mp4`). Without a `models/` folder
   (an installed package, not a clone) this step is left out, and the video shows the runs of
   step 2 instead.

At the default size steps 1-4 are a smoke-scale run (minutes, far from converged): they show the
machinery end to end; step 5 shows the comparison the paper is about.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from oscar.demos.showcase import evaluate_models, paper_comparison_table, side_by_side_video
from oscar.experiments.analysis.figures import learning_curves
from oscar.files import write_json
from oscar.rl.config import TrainConfig
from oscar.rl.evaluate import evaluate
from oscar.rl.phases import PRETRAIN_TASK, run_config
from oscar.rl.progress import console
from oscar.rl.runner import train as train_run
from oscar.tasks.registry import task_metric


@dataclass
class QuickConfig:
    """Sizes of the quick pipeline."""

    out: Path = Path("outputs/quick")
    """Folder for the runs, the table, the plot and the video."""
    num_envs: int = 128
    """Parallel envs of every training run."""
    pretrain_iterations: int = 80
    """PPO iterations of the pretraining run (the quick preset's pretraining learner and motion:
    its error over these iterations, `benchmarks/pretrain_quality.py`)."""
    train_iterations: int = 80
    """PPO iterations of each task training run (the quick preset's 16 steps per env: 80 x 128
    envs x 16 steps, 164k env steps)."""
    eval_episodes: int = 4
    """Evaluation episodes per distribution."""
    seed: int = 1
    """Seed of every run."""
    models: Path = Path("models")
    """Folder of the released policies (`trace_osc`, `trace_oscar`); left out where missing."""
    released_episodes: int = 8
    """Evaluation episodes per distribution of each released policy."""
    video_frame_every: int = 2
    """Render every this many policy steps of the side-by-side video (50 / this frames/s)."""
    backend: str | None = None
    """Simulator backend of the pretraining and training runs (cpu, warp); the quick preset's
    (cpu) if not given. The evaluations follow each run's config."""
    device: str | None = None
    """Device of those runs (cpu, cuda, cuda:<index>); the backend's default if not given."""
    logger: Literal["tensorboard", "wandb", "none"] = "tensorboard"
    """Where the runs' scalars go besides metrics.json (`oscar.rl.loggers`)."""
    progress_every: int = 10
    """Print the progress line of every this many iterations of a run (and its first and
    last), so that the whole pipeline's output fits on two screens."""
    verbose: bool = False
    """Print what rsl_rl prints (model dumps, observation sets, git-diff banners, its block per
    iteration instead of the line)."""


def placement(cfg: QuickConfig) -> dict[str, str]:
    """The backend and device overrides of the pipeline's runs (only those given)."""
    return {k: v for k, v in (("backend", cfg.backend), ("device", cfg.device)) if v is not None}


def pretrain_run_config(cfg: QuickConfig, run_dir: str | Path) -> TrainConfig:
    """The pipeline's pretraining run: the quick preset's pretraining at the pipeline's size."""
    return run_config(
        "quick",
        PRETRAIN_TASK,
        iterations=cfg.pretrain_iterations,
        num_envs=cfg.num_envs,
        seed=cfg.seed,
        run_dir=str(run_dir),
        logger=cfg.logger,
        **placement(cfg),
    )


def run_quick(cfg: QuickConfig) -> dict:
    """Run the pipeline; returns the comparison table."""
    with console(cfg.verbose, cfg.progress_every):
        return _run_quick(cfg)


def _run_quick(cfg: QuickConfig) -> dict:
    start = time.time()
    out = cfg.out
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} exists and is not empty: remove it or pass another --out")
    base = dict(num_envs=cfg.num_envs, seed=cfg.seed, logger=cfg.logger, **placement(cfg))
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
        ),
        "osc": train_run(
            run_config(
                "quick",
                "trace",
                controller="osc",
                iterations=cfg.train_iterations,
                run_dir=str(out / "trace_osc"),
                **base,
            )
        ),
    }
    error = task_metric("trace")  # the tracking error, in mm
    table: dict[str, dict] = {}
    for name, run in runs.items():
        for dist in ("train", "zero_shot"):
            res = evaluate(
                run, dist, episodes=cfg.eval_episodes, num_envs=min(4, cfg.eval_episodes)
            )
            table.setdefault(name, {})[dist] = {
                error.key: res[error.key]["mean"],
                f"{error.key}_std": res[error.key]["std"],
                "return": res["return"]["mean"],
            }
    plot = learning_curves(
        {"oscar": runs["oscar"], "osc": runs["osc"]},
        [error.record_key, "mean_return"],
        out / "learning_curves.png",
        labels={error.record_key: error.label, "mean_return": "episode return"},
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
        f"   (trained here: {cfg.num_envs} envs x {cfg.train_iterations} iterations)"
    )
    for name, row in table.items():
        train, zero_shot = row["train"], row["zero_shot"]
        print(
            f"{name:>10} {train[error.key]:>13.1f} {zero_shot[error.key]:>17.1f}"
            f" {train['return']:>13.1f}"
        )
    released = released_models(cfg.models)
    video = out / "osc_vs_oscar_zero_shot.mp4"
    result = dataclasses.asdict(cfg) | {"table": table}
    if released:
        print(f"\nreleased policies ({cfg.models}), {cfg.released_episodes} episodes each:")
        evaluated = evaluate_models(
            released,
            ("train", "zero_shot"),
            episodes=cfg.released_episodes,
            num_envs=min(4, cfg.released_episodes),
            eval_dir=out / "released",
        )
        write_json(out / "released.json", evaluated)
        print(paper_comparison_table(evaluated))
        result["released"] = evaluated
        left, right = released["osc"], released["oscar"]
    else:
        print(f"\nno released policies under {cfg.models}/: the video shows this run's policies")
        left, right = runs["osc"], runs["oscar"]
    side_by_side_video(
        left,
        right,
        video,
        distribution="zero_shot",
        seed=cfg.seed,
        frame_every=cfg.video_frame_every,
    )
    print(f"plots: {plot}, {out / 'pretrain_model_error.png'}; video: {video}")
    print(f"quick pipeline done in {(time.time() - start) / 60:.1f} min")
    return result


def released_models(folder: Path) -> dict[str, Path]:
    """The released trace policies under `folder` by controller ({} unless both are there)."""
    models = {name: folder / f"trace_{name}" for name in ("osc", "oscar")}
    return models if all((m / "config.json").is_file() for m in models.values()) else {}


if __name__ == "__main__":
    torch.set_num_threads(2)
    run_quick(QuickConfig())
