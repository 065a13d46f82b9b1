"""How much a PPO recipe teaches per env step and per minute: a task's train-distribution metric
at fixed env-step budgets, the env steps and minutes to a threshold, and the steps to 90 % of
the improvement, over seeds, with the learning curves as a figure.

For each recipe (`oscar.rl.recipes`) and seed, one training run of the task and controller on
the quick preset with the recipe's env count and PPO settings (`--num-envs` in place of the
recipe's), trained budget by budget: `oscar.rl.runner.train` up to the first budget, then
`resume_run` up to each next one (a resumed run is the uninterrupted run bit for bit on the
CPU backend, so the checkpoints are those of one run). A budget of B env steps is the first
whole iteration count reaching it, ceil(B / (envs x steps per env)); the table gives the steps
run.

The metric at a budget is the task's headline metric (`headline_metric`: trace the tracking
error in mm, pour the filled fraction, push the completed fraction) of the deterministic policy
(the clipped action mean) of the budget's checkpoint on `--episodes` train-distribution
episodes, one per env, drawn with the env seed `--eval-seed` for every recipe, seed and budget
alike (`oscar.rl.evaluate.evaluate`, each episode's value kept in the JSON). The training log's
value of the same metric (`Metric/<key>` in metrics.json: the mean over the episodes that ended
in an iteration) is of the stochastic policy, with its exploration noise, so it is worse than
the deterministic one and is not what the budgets report; it is dense (every iteration), so it
gives the curves' shape between budgets and the steps to 90 %.

- steps (min) to threshold: the env steps at which the budgets' curve first meets `--threshold`
  (at or below it for an error, at or above for a fraction), linearly interpolated between the
  budget before and the budget that meets it (nan if none does; below the first budget, that
  budget); the minutes are the run's at those steps.
- steps to 90 %: the training log's curve smoothed by a centred moving mean over a window of
  10 % of the run's env steps (halved at the ends), from its first smoothed value to its last:
  the env steps where the smoothed curve first reaches 90 % of that improvement (nan where the
  curve got worse; marked a lower bound where it falls in the run's last 10 %, the curve not
  levelled off). The same figure from the budgets' curve (linear between budgets, from the
  first budget to the last) is in the JSON and the table.
- minutes: the sum of the run's iterations' collect and learn time (`metrics.json`), the time an
  uninterrupted `oscar train` spends in its iterations; building the env and the evaluations
  are left out. The load average is taken before and after every run (other processes on the
  machine slow a run down).

Headline figures last, `key = value`, for the `--headline` recipe (the last one given unless
named), each where this run measured it and `nan` otherwise, with the reason on a `#` line
above it: `<task>_<controller>_train_<short>_at_<budget>` (trace: `mm`, 500k; pour: `fill`, 3M;
push: `completed`, 10M: the sizes issue 22 names), `<task>_<controller>_minutes_to_<threshold>
_vs_<baseline>` (the first seed's minutes to the threshold, the headline recipe's over the
`--baseline` recipe's) and `<task>_<controller>_steps_to_90pct` (the mean over seeds).

The JSON (`sample_efficiency.json`: the arguments, the machine, every run's budgets, its
per-episode values, its training-log curve and its summary) and the figure
(`sample_efficiency.png`: the metric against env steps and against minutes) go to `--out`; the
runs' directories to `--runs` (a temporary directory, removed at the end, if not given); a run
directory a killed process left there is continued by the same command (`train_budgets`).

    python benchmarks/sample_efficiency.py --quick       trace, OSC, original and playground,
                                                         one seed, 100k-300k steps (a few
                                                         minutes)
    python benchmarks/sample_efficiency.py --task trace --controller osc --recipes original
        playground --seeds 1 2 3 --budgets 250k 500k 1M [--episodes 16] [--threshold 10]
        [--out DIR] [--runs DIR]

The recipe `original` was named `quick` while it was the quick preset's PPO: a JSON written
then (docs/results/sample-efficiency/) names it so (`oscar.rl.recipes.RENAMED`); its runs
record their full settings.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oscar.rl.recipes import Recipe, apply_recipe, get_recipe, recipe_names

SMOOTHING = 0.10
"""Width of the centred moving mean over the training log's curve, as a fraction of the run's
env steps."""
FRACTION = 0.9
"""The fraction of the improvement whose env steps `steps_to_fraction` gives."""


@dataclass(frozen=True)
class Headline:
    """What the headline figures of a task say: issue 22's sizes and targets."""

    short: str
    """The metric's short name in the keys ("mm")."""
    budget: int
    """The env-step budget of the `..._at_<budget>` key."""
    threshold: float
    """The default threshold of the steps and minutes to it, in the metric's unit."""


HEADLINES = {
    "trace": Headline("mm", 500_000, 10.0),
    "pour": Headline("fill", 3_000_000, 0.5),
    "push": Headline("completed", 10_000_000, 0.3),
}
"""Task -> its headline figures' sizes (issue 22's table)."""


def headline_metric(task: str) -> tuple[str, bool, str]:
    """A task's headline metric: its key in eval.json (and `Metric/<key>` in metrics.json),
    whether higher is better, and its label; the task registry's (`oscar.tasks.task_metrics`)."""
    from oscar.tasks import task_metrics

    metrics = task_metrics()
    if task not in metrics:
        raise SystemExit(f"task {task!r} has no headline metric; valid: {list(metrics)}")
    m = metrics[task]
    return m.key, m.higher_is_better, m.label.replace("% ", "fraction ")


# -- curves ---------------------------------------------------------------------------------------
def smoothed(steps: np.ndarray, values: np.ndarray, width: float) -> np.ndarray:
    """The centred moving mean of (steps, values) over a window of `width` env steps: each
    point's mean over the points within width / 2 of it (fewer at the ends)."""
    return np.array([values[np.abs(steps - s) <= width / 2].mean() for s in steps])


def first_crossing(steps: np.ndarray, values: np.ndarray, level: float, higher: bool) -> float:
    """The env steps where the piecewise-linear curve first meets `level` (at or above it if
    `higher`, else at or below), interpolated within the segment; nan if it never does."""
    meets = values >= level if higher else values <= level
    if not meets.any():
        return math.nan
    i = int(np.argmax(meets))
    if i == 0:
        return float(steps[0])
    s0, s1, v0, v1 = steps[i - 1], steps[i], values[i - 1], values[i]
    return float(s0 + (s1 - s0) * (level - v0) / (v1 - v0))


def steps_to_fraction(
    steps: np.ndarray, values: np.ndarray, higher: bool, fraction: float = FRACTION
) -> float:
    """The env steps where the curve first covers `fraction` of its improvement from its first
    value to its last (nan if it has fewer than two points or got worse)."""
    if len(values) < 2:
        return math.nan
    start, end = values[0], values[-1]
    if (end - start) * (1 if higher else -1) <= 0:
        return math.nan
    return first_crossing(steps, values, start + fraction * (end - start), higher)


def interpolate(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
    """ys at x, linear between the points (nan for nan x or x outside them)."""
    if math.isnan(x) or x < xs[0] or x > xs[-1]:
        return math.nan
    return float(np.interp(x, xs, ys))


# -- one run --------------------------------------------------------------------------------------
def _check_same_run(run_dir: Path, cfg: Any) -> None:
    """A UserError unless the run left in `run_dir` is the one `cfg` asks for (its task,
    controller, seed, env count and PPO settings), before it is continued."""
    from oscar.errors import UserError
    from oscar.rl.runs import load_config

    have = load_config(run_dir)
    fields = ("task", "controller", "seed", "num_envs")
    differ = [f for f in fields if getattr(have, f) != getattr(cfg, f)]
    ppo = {k: v for k, v in dataclasses.asdict(cfg.ppo).items() if k != "save_interval"}
    saved = {k: v for k, v in dataclasses.asdict(have.ppo).items() if k != "save_interval"}
    differ += [f"ppo.{k}" for k in ppo if ppo[k] != saved.get(k)]
    if differ:
        raise UserError(
            f"{run_dir} holds another run ({', '.join(differ)} differ): remove it or give "
            "another --runs / --keep-runs directory"
        )


SAVE_EVERY = 50
"""Iterations between a run's checkpoints (each budget's last iteration is saved as well)."""


def train_budgets(
    args: argparse.Namespace, recipe: str, seed: int, runs: Path, settings: Recipe | None = None
) -> dict[str, Any]:
    """Train one run of `recipe` and `seed` budget by budget, evaluating each budget's
    checkpoint; its budgets, training-log curve and summary (module docstring). `settings`, if
    given, are the run's in place of the registered recipe's (`recipe` then only names it).

    A run directory already in `runs` (a process killed before the run's end) is continued: the
    budgets it evaluated are read back from their evaluation files, and the run resumes from its
    newest checkpoint, or from its beginning if it has none (`resume_run`: bit for bit the
    uninterrupted run on the CPU backend).
    `wall_minutes` is then this process's share; `minutes`, the iterations' sum, is the run's."""
    from oscar.files import read_json
    from oscar.rl.evaluate import evaluate
    from oscar.rl.phases import run_config
    from oscar.rl.runner import resume_run, train
    from oscar.rl.runs import CONFIG_FILE, read_records

    key, higher, _ = headline_metric(args.task)
    cfg = run_config("quick", args.task, controller=args.controller, seed=seed, logger="none")
    cfg = apply_recipe(cfg, settings or get_recipe(recipe))
    if args.num_envs is not None:
        cfg = dataclasses.replace(cfg, num_envs=args.num_envs)
    per_iteration = cfg.num_envs * cfg.ppo.num_steps_per_env
    run_dir = runs / f"{recipe}_seed{seed}"
    # a checkpoint every SAVE_EVERY iterations (a killed run loses less) and at each budget's end
    cfg = dataclasses.replace(
        cfg, run_dir=str(run_dir), ppo=dataclasses.replace(cfg.ppo, save_interval=SAVE_EVERY)
    )
    resumed = (run_dir / CONFIG_FILE).is_file()  # with a checkpoint or not: resume_run starts it
    if resumed:
        _check_same_run(run_dir, cfg)
    load_before = os.getloadavg()
    started = time.perf_counter()
    budgets = []
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(runs / f"{recipe}_seed{seed}.log", "a") as log, contextlib.redirect_stdout(log):
        for budget in args.budgets:
            iterations = -(-budget // per_iteration)
            eval_file = run_dir / f"eval_{iterations}.json"
            if (
                resumed
                and eval_file.is_file()
                and (run_dir / f"model_{iterations - 1}.pt").is_file()
            ):
                summary = read_json(eval_file)["train"]  # a budget an earlier process finished
            else:
                if budgets or resumed:
                    resume_run(run_dir, iterations)
                else:
                    train(dataclasses.replace(cfg, iterations=iterations))
                summary = evaluate(
                    run_dir,
                    "train",
                    episodes=args.episodes,
                    num_envs=min(args.episodes, args.eval_envs),
                    checkpoint=run_dir / f"model_{iterations - 1}.pt",
                    eval_file=eval_file,
                    seed=args.eval_seed,
                )
            records = read_records(run_dir, iterations)
            budgets.append(
                {
                    "budget": budget,
                    "iterations": iterations,
                    "env_steps": iterations * per_iteration,
                    "minutes": sum(r["collect_s"] + r["learn_s"] for r in records) / 60,
                    "mean": summary[key]["mean"],
                    "std": summary[key]["std"],
                    "episodes": summary["per_episode"]["metrics"][key],
                }
            )
    wall = time.perf_counter() - started
    records = read_records(run_dir, budgets[-1]["iterations"])
    minutes = np.cumsum([r["collect_s"] + r["learn_s"] for r in records]) / 60
    logged = [
        (r["env_steps"], m, r[f"Metric/{key}"])
        for r, m in zip(records, minutes, strict=True)
        if f"Metric/{key}" in r
    ]
    # the iterations in which an episode ended (none in a run shorter than an episode)
    log_steps, log_minutes, log_values = (
        np.array(c, dtype=float).reshape(-1)
        for c in (zip(*logged, strict=True) if logged else ([], [], []))
    )
    log_smooth = (
        smoothed(log_steps, log_values, SMOOTHING * log_steps[-1]) if logged else log_values
    )
    b_steps = np.array([b["env_steps"] for b in budgets], dtype=float)
    b_values = np.array([b["mean"] for b in budgets])
    b_minutes = np.array([b["minutes"] for b in budgets])
    to_threshold = first_crossing(b_steps, b_values, args.threshold, higher)
    all_steps = np.array([0.0] + [r["env_steps"] for r in records], dtype=float)
    all_minutes = np.concatenate([[0.0], minutes])
    return {
        "recipe": recipe,
        "seed": seed,
        "num_envs": cfg.num_envs,
        "ppo": dataclasses.asdict(cfg.ppo),
        "budgets": budgets,
        "log": {
            "env_steps": log_steps.tolist(),
            "minutes": log_minutes.tolist(),
            "value": log_values.tolist(),
            "smoothed": log_smooth.tolist(),
        },
        "steps_to_threshold": to_threshold,
        "minutes_to_threshold": interpolate(to_threshold, all_steps, all_minutes),
        "steps_to_90pct": steps_to_fraction(log_steps, log_smooth, higher),
        "steps_to_90pct_budgets": steps_to_fraction(b_steps, b_values, higher),
        "minutes": float(b_minutes[-1]),
        "wall_minutes": wall / 60,
        "env_steps_per_s": float(b_steps[-1] / (60 * b_minutes[-1])),
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
    }


# -- what is printed ------------------------------------------------------------------------------
def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.array(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def _nanmean(values: Sequence[float]) -> float:
    v = np.array(values, dtype=float)
    return math.nan if np.isnan(v).any() else float(v.mean())


def steps_label(steps: float) -> str:
    """500000 -> "500k", 3000000 -> "3M", 256 -> "256"."""
    if steps >= 1e6:
        return f"{steps / 1e6:g}M"
    return f"{steps / 1e3:g}k" if steps >= 1e3 else f"{steps:g}"


def table(runs: list[dict[str, Any]], args: argparse.Namespace) -> list[str]:
    """The table per recipe and budget (means over seeds), then a line per recipe."""
    key, _, label = headline_metric(args.task)
    lines = [
        f"{args.task} / {args.controller}, train distribution: {label} of the deterministic "
        f"policy on {args.episodes} episodes (mean +- std over seeds {args.seeds})",
        "",
        f"{'recipe':>12} {'budget':>7} {'env steps':>10} {key:>22} {'episodes sd':>11} "
        f"{'minutes':>8}",
    ]
    for recipe in args.recipes:
        mine = [r for r in runs if r["recipe"] == recipe]
        for i, budget in enumerate(args.budgets):
            m, s = _mean_std([r["budgets"][i]["mean"] for r in mine])
            steps = mine[0]["budgets"][i]["env_steps"]
            minutes = np.mean([r["budgets"][i]["minutes"] for r in mine])
            spread = np.mean([r["budgets"][i]["std"] for r in mine])
            lines.append(
                f"{recipe:>12} {steps_label(budget):>7} {steps:>10d} "
                f"{f'{m:.3g} +- {s:.2g}':>22} {spread:>11.3g} {minutes:>8.2f}"
            )
    lines += [
        "",
        f"{'recipe':>12} {'envs x steps':>12} {'epochs x mb':>11} "
        f"{'to ' + f'{args.threshold:g}':>10} {'min to it':>9} {'90% (log)':>10} "
        f"{'90% (evals)':>11} {'steps/s':>8} {'load':>9}",
    ]
    for recipe in args.recipes:
        mine = [r for r in runs if r["recipe"] == recipe]
        p = mine[0]["ppo"]
        load = np.mean(
            [r["load_average"]["before"][0] for r in mine]
            + [r["load_average"]["after"][0] for r in mine]
        )
        envs = f"{mine[0]['num_envs']} x {p['num_steps_per_env']}"
        reuse = f"{p['num_learning_epochs']} x {p['num_mini_batches']}"
        lines.append(
            f"{recipe:>12} {envs:>12} {reuse:>11} "
            f"{_nanmean([r['steps_to_threshold'] for r in mine]):>10.4g} "
            f"{_nanmean([r['minutes_to_threshold'] for r in mine]):>9.3g} "
            f"{_nanmean([r['steps_to_90pct'] for r in mine]):>10.4g} "
            f"{_nanmean([r['steps_to_90pct_budgets'] for r in mine]):>11.4g} "
            f"{np.mean([r['env_steps_per_s'] for r in mine]):>8.0f} {load:>9.2f}"
        )
    lines.append(
        "(episodes sd: the std over a run's evaluation episodes, mean over seeds; "
        "minutes: the run's iterations' time to the budget)"
    )
    lines.append(
        "(to threshold: env steps from the evaluations, nan if no budget met it; "
        "90 %: env steps to 90 % of the improvement; load: the 1-min load average "
        "before and after the runs)"
    )
    return lines


def headlines(runs: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, tuple[float, str]]:
    """The headline figures of the `--headline` recipe: key -> (value, why it is nan or "")."""
    prefix = f"{args.task}_{args.controller}"
    head = HEADLINES.get(args.task)
    mine = [r for r in runs if r["recipe"] == args.headline]
    out: dict[str, tuple[float, str]] = {}
    if head is not None:
        key = f"{prefix}_train_{head.short}_at_{steps_label(head.budget)}"
        if head.budget in args.budgets:
            i = args.budgets.index(head.budget)
            out[key] = (_mean_std([r["budgets"][i]["mean"] for r in mine])[0], "")
        else:
            out[key] = (
                math.nan,
                f"not measured: the budgets are {[steps_label(b) for b in args.budgets]}",
            )
        short = head.short
    else:
        short = headline_metric(args.task)[0]
    key = f"{prefix}_minutes_to_{args.threshold:g}{short}_vs_{args.baseline}"
    if args.baseline not in args.recipes or args.baseline == args.headline:
        out[key] = (math.nan, f"the baseline recipe {args.baseline!r} is not among the others run")
    else:
        base = next(r for r in runs if r["recipe"] == args.baseline)
        ours = mine[0]
        missing = [r["recipe"] for r in (ours, base) if math.isnan(r["minutes_to_threshold"])]
        if missing:
            out[key] = (
                math.nan,
                f"{' and '.join(missing)} did not reach {args.threshold:g} "
                f"({headline_metric(args.task)[0]}) "
                f"within {steps_label(args.budgets[-1])} env steps (seed {ours['seed']})",
            )
        else:
            out[key] = (ours["minutes_to_threshold"] / base["minutes_to_threshold"], "")
    value = _nanmean([r["steps_to_90pct"] for r in mine])
    worse = [
        f"seed {r['seed']}: {r['log']['smoothed'][0]:.3g} -> {r['log']['smoothed'][-1]:.3g}"
        for r in mine
        if math.isnan(r["steps_to_90pct"]) and len(r["log"]["smoothed"]) > 1
    ]
    late = [
        r["seed"]
        for r in mine
        if r["log"]["env_steps"]
        and r["steps_to_90pct"] > (1 - SMOOTHING) * r["log"]["env_steps"][-1]
    ]
    if late:
        why = (
            f"a lower bound: 90 % of the improvement so far comes in the run's last "
            f"{SMOOTHING:.0%} of env steps (seeds {late}), the curve still improving at its end"
        )
    elif worse:
        why = f"the training log's smoothed curve ended no better than it started ({'; '.join(worse)})"
    elif math.isnan(value):
        why = "the training log has fewer than two iterations with an episode's end"
    else:
        why = ""
    out[f"{prefix}_steps_to_90pct"] = (value, why)
    return out


def figure(runs: list[dict[str, Any]], args: argparse.Namespace, path: Path) -> Path:
    """The metric against env steps and against minutes: each recipe's evaluations (mean +- std
    over seeds) and its runs' smoothed training-log curves (thin: the stochastic policy); an
    error on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, higher, label = headline_metric(args.task)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for color, recipe in zip(
        plt.rcParams["axes.prop_cycle"].by_key()["color"], args.recipes, strict=False
    ):
        mine = [r for r in runs if r["recipe"] == recipe]
        for ax, x in zip(axes, ("env_steps", "minutes"), strict=True):
            scale = 1e6 if x == "env_steps" else 1.0
            for r in mine:
                ax.plot(
                    np.array(r["log"][x]) / scale,
                    r["log"]["smoothed"],
                    color=color,
                    lw=0.8,
                    alpha=0.5,
                )
            xs = np.mean([[b[x] for b in r["budgets"]] for r in mine], axis=0) / scale
            values = np.array([[b["mean"] for b in r["budgets"]] for r in mine])
            ax.errorbar(
                xs,
                values.mean(0),
                yerr=values.std(0),
                color=color,
                marker="o",
                capsize=3,
                label=f"{recipe} (evaluations)",
            )
    for ax, xlabel in zip(axes, ("env steps (M)", "minutes (iterations' time)"), strict=True):
        ax.axhline(args.threshold, color="gray", ls="--", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.set_yscale("linear" if higher else "log")  # an error spans decades
        ax.grid(alpha=0.3, which="both")
    axes[0].legend()
    fig.suptitle(
        f"{args.task} / {args.controller}: deterministic evaluations (markers) and the "
        f"training log, smoothed (thin)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# -- command line ---------------------------------------------------------------------------------
def _steps(text: str) -> int:
    """ "250k" -> 250000, "1.5M" -> 1500000, "4096" -> 4096."""
    scale = {"k": 1e3, "m": 1e6}.get(text[-1].lower(), 1)
    try:
        value = int(float(text[:-1] if scale != 1 else text) * scale)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not an env-step count: {text!r} (e.g. 250k, 1M)"
        ) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"an env-step budget must be >= 1, got {text!r}")
    return value


def parse(argv: list[str] | None) -> argparse.Namespace:
    """The arguments, checked before any work (recipes, task, sizes)."""
    from oscar.controllers import controller_names

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--quick",
        action="store_true",
        help="trace, osc, original and playground, seed 1, budgets 100k 200k 300k",
    )
    p.add_argument("--task", default="trace", choices=sorted(HEADLINES))
    p.add_argument("--controller", default="osc", choices=controller_names())
    p.add_argument("--recipes", nargs="+", default=None, help=f"recipes, of {recipe_names()}")
    p.add_argument("--seeds", nargs="+", type=int, default=None)
    p.add_argument("--budgets", nargs="+", type=_steps, default=None, help="env steps: 250k 1M")
    p.add_argument("--num-envs", type=int, default=None, help="in place of each recipe's")
    p.add_argument("--episodes", type=int, default=16, help="evaluation episodes per budget")
    p.add_argument("--eval-envs", type=int, default=16, help="envs of an evaluation")
    p.add_argument("--eval-seed", type=int, default=0, help="env seed of every evaluation")
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="the metric's threshold (default: the task's: trace 10 mm, pour 0.5, push 0.3)",
    )
    p.add_argument("--baseline", default="original", help="recipe the minutes are compared with")
    p.add_argument("--headline", default=None, help="recipe of the headline figures (the last)")
    p.add_argument("--out", type=Path, default=Path("outputs/sample-efficiency"))
    p.add_argument(
        "--runs",
        type=Path,
        default=None,
        help="where the runs' directories go (a temporary directory if not given)",
    )
    args = p.parse_args(argv)
    quick = {
        "recipes": ["original", "playground"],
        "seeds": [1],
        "budgets": [100_000, 200_000, 300_000],
    }
    default = {
        "recipes": ["original", "playground"],
        "seeds": [1, 2, 3],
        "budgets": [250_000, 500_000, 1_000_000],
    }
    for name, value in (quick if args.quick else default).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.budgets = sorted(set(args.budgets))
    for name in [*args.recipes, args.baseline, *([args.headline] if args.headline else [])]:
        if name not in recipe_names():
            p.error(f"unknown recipe {name!r}; valid: {recipe_names()}")
    if len(set(args.recipes)) != len(args.recipes):
        p.error(f"--recipes names one twice: {args.recipes}")
    args.headline = args.headline or args.recipes[-1]
    if args.headline not in args.recipes:
        p.error(f"--headline {args.headline!r} is not one of --recipes {args.recipes}")
    if args.threshold is None:
        args.threshold = HEADLINES[args.task].threshold
    for name in ("episodes", "eval_envs", "num_envs"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if any(s < 0 for s in args.seeds) or args.eval_seed < 0:
        p.error("seeds must be >= 0")
    if args.out.exists() and not args.out.is_dir():
        p.error(f"--out {args.out} is a file, not a folder")
    if args.runs is not None and args.runs.exists() and any(args.runs.iterdir()):
        p.error(f"--runs {args.runs} exists and is not empty")
    return args


def machine() -> dict[str, Any]:
    """What the timings depend on: the CPU, its cores, the torch and commit versions."""
    import torch

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        model = [ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if "model name" in ln]
        cpu = model[0].split(":", 1)[1].strip() if model else cpu
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "commit": commit,
        "python": platform.python_version(),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the recipes' runs, print the table and the headline figures, write JSON and PNG."""
    args = parse(argv)
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    runs_dir = args.runs or Path(tempfile.mkdtemp(prefix="sample_efficiency_"))
    runs = []
    try:
        for recipe in args.recipes:
            for seed in args.seeds:
                print(
                    f"training {recipe} seed {seed} to {steps_label(args.budgets[-1])} env "
                    f"steps ...",
                    flush=True,
                )
                runs.append(train_budgets(args, recipe, seed, runs_dir))
                r = runs[-1]
                print(
                    f"  {r['minutes']:.2f} min in its iterations, {r['wall_minutes']:.2f} min "
                    f"with builds and evaluations; load {r['load_average']['after'][0]:.2f}",
                    flush=True,
                )
    finally:
        if args.runs is None:
            shutil.rmtree(runs_dir, ignore_errors=True)
    print()
    print("\n".join(table(runs, args)))
    heads = headlines(runs, args)
    print(f"\nheadline figures of recipe {args.headline!r} (seeds {args.seeds}):")
    for key, (value, why) in heads.items():
        if why:
            print(f"# {key}: {why}")
        print(f"{key} = {value:.4g}")
    args.out.mkdir(parents=True, exist_ok=True)
    result = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]) if argv is None else argv,
        "arguments": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "started": started,
        "machine": machine(),
        "runs": runs,
        "headlines": {k: v for k, (v, _) in heads.items()},
        "headline_notes": {k: why for k, (_, why) in heads.items() if why},
    }
    (args.out / "sample_efficiency.json").write_text(json.dumps(result, indent=1) + "\n")
    figure(runs, args, args.out / "sample_efficiency.png")
    print(f"\nwrote {args.out / 'sample_efficiency.json'} and {args.out / 'sample_efficiency.png'}")
    return result


if __name__ == "__main__":
    main()
