"""The recipe sweep: one training run of a recipe with some PPO settings changed, trained and
evaluated budget by budget as `sample_efficiency.py` does, its result one JSON file; and the
table and curves of every run so far.

A sequential (coordinate) search runs one setting at a time from a base recipe, each run a
separate command (one training per command, so that other jobs on a shared machine interleave
between them), its JSON written as soon as it finishes:

    python benchmarks/recipe_sweep.py run NAME [--base playground] [--set FIELD=VALUE ...]
        [--controller osc] [--seed 1] [--budgets 200k 300k 400k 500k] [--out DIR]
    python benchmarks/recipe_sweep.py summary [--out DIR] [--headline cpu --baseline original]

`--set` takes a `PPOConfig` field or `num_envs`, the value as JSON (`learning_rate=1e-3`,
`schedule="fixed"` or `schedule=fixed`, `actor_hidden_dims=[128,64]`, `obs_normalization=false`),
each checked against its valid range (`oscar.rl.config.check_value`) before any work. A run
is the quick preset (`oscar.rl.phases.run_config`) on the train distribution with the base
recipe's env count and PPO settings, the given ones changed; its JSON
(`DIR/results/<name>__<controller>__seed<seed>.json`) holds the changes, the full settings and
`sample_efficiency.train_budgets`'s result (each budget's deterministic evaluation on 16
train-distribution episodes, the training log's curve, the minutes of the iterations, the load
average). With `--keep-runs DIR`, a run a killed process left in DIR is continued by the same
command from its newest checkpoint (one every 50 iterations and at each
budget's end), the budgets it evaluated read back.

`summary` prints one line per run (the metric at each budget, the minutes to the last budget,
the env steps and minutes to the threshold, env steps per second, the load average), writes
`DIR/summary.json` and the figure `DIR/sweep_curves.png` (the evaluations against env steps and
against minutes), and with `--headline` the issue-22 headline figures of that recipe against
`--baseline`'s (each recipe's runs those with its settings, whatever their names;
`trace_osc_train_mm_at_500k`: the mean over the headline runs' seeds at 500k;
`..._minutes_to_10mm_vs_<baseline>`: seed 1's minutes to the threshold over the baseline's;
`..._steps_to_90pct`: the mean over seeds of the training log's steps to 90 % of the
improvement), each with its reason on a `#` line where it is nan or a bound.

The base recipe `original` was named `quick` while it was the quick preset's PPO: the JSON
files written then (docs/results/recipe-sweep/results/) say `"base": "quick"`, which the table
and summary show as `original` (`oscar.rl.recipes.recipe_label`); the runs are matched to a
recipe by their settings, not their names.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import sample_efficiency as se

from oscar.errors import UserError
from oscar.rl.config import PPOConfig, check_ranges, check_value, quick_preset
from oscar.rl.recipes import Recipe, apply_recipe, get_recipe, recipe_label, recipe_names

OUT = Path("docs/results/recipe-sweep")
"""Where the runs' JSON files, the summary and the figure go by default."""


def parse_setting(text: str) -> tuple[str, Any]:
    """ "learning_rate=1e-3" -> ("learning_rate", 0.001); the value as JSON (a list a tuple), a
    bare word a string; the field a `PPOConfig` field or `num_envs`, the value in its range."""
    field, sep, raw = text.partition("=")
    if not sep:
        raise UserError(f"--set takes FIELD=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    value = tuple(value) if isinstance(value, list) else value
    if field == "num_envs":
        check_value("num_envs", value)
        return field, value
    ppo_fields = [f.name for f in dataclasses.fields(PPOConfig)]
    if field not in ppo_fields:
        raise UserError(f"unknown PPO setting {field!r}; valid: num_envs, {', '.join(ppo_fields)}")
    check_value(f"ppo.{field}", value, "--ppo." + field.replace("_", "-"))
    return field, value


def changed_recipe(base: str, changes: dict[str, Any]) -> Recipe:
    """The recipe `base` with `changes` (PPO fields and `num_envs`), checked as a run's."""
    recipe = get_recipe(base)
    ppo = dataclasses.replace(recipe.ppo, **{k: v for k, v in changes.items() if k != "num_envs"})
    out = Recipe(num_envs=changes.get("num_envs", recipe.num_envs), ppo=ppo)
    check_ranges(apply_recipe(quick_preset(), out))
    return out


def run_path(out: Path, name: str, controller: str, seed: int) -> Path:
    """The JSON file of one run."""
    return out / "results" / f"{name}__{controller}__seed{seed}.json"


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train and evaluate one run; write and return its JSON."""
    changes = dict(parse_setting(s) for s in args.set)
    recipe = changed_recipe(args.base, changes)
    path = run_path(args.out, args.name, args.controller, args.seed)
    if path.exists() and not args.overwrite:
        raise UserError(f"{path} exists (a run of that name, controller and seed); --overwrite")
    bench_args = se.parse(
        ["--task", args.task, "--controller", args.controller, "--recipes", args.base]
        + ["--seeds", str(args.seed), "--budgets", *args.budgets]
    )
    keep = args.keep_runs is not None
    runs = Path(args.keep_runs) if keep else Path(tempfile.mkdtemp(prefix="recipe_sweep_"))
    runs.mkdir(parents=True, exist_ok=True)
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    try:
        result = se.train_budgets(bench_args, args.name, args.seed, runs, settings=recipe)
    finally:
        if not keep:
            shutil.rmtree(runs, ignore_errors=True)
    record = {
        "name": args.name,
        "task": args.task,
        "controller": args.controller,
        "base": args.base,
        "changes": {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()},
        "started": started,
        "machine": se.machine(),
        **result,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1) + "\n")
    last = result["budgets"][-1]
    print(
        f"{args.name} {args.controller} seed {args.seed}: {last['mean']:.3g} at "
        f"{se.steps_label(last['budget'])} in {result['minutes']:.2f} min "
        f"({result['env_steps_per_s']:.0f} steps/s, load "
        f"{result['load_average']['before'][0]:.2f} -> {result['load_average']['after'][0]:.2f});"
        f" wrote {path}"
    )
    return record


# -- summary --------------------------------------------------------------------------------------
def load_runs(out: Path) -> list[dict[str, Any]]:
    """Every run's JSON under `out/runs`, in the order they started."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "results").glob("*.json"))]
    return sorted(runs, key=lambda r: r["started"])


def _at(r: dict[str, Any], budget: int) -> float:
    return next((b["mean"] for b in r["budgets"] if b["budget"] == budget), math.nan)


def _minutes_at(r: dict[str, Any], budget: int) -> float:
    return next((b["minutes"] for b in r["budgets"] if b["budget"] == budget), math.nan)


def describe(changes: dict[str, Any]) -> str:
    """The changes in a table's words ("num_steps_per_env=8 lr=0.001")."""
    short = {
        "num_steps_per_env": "steps",
        "num_learning_epochs": "epochs",
        "num_mini_batches": "mb",
        "learning_rate": "lr",
        "entropy_coef": "ent",
        "actor_hidden_dims": "actor",
        "critic_hidden_dims": "critic",
        "num_envs": "envs",
        "obs_normalization": "obs_norm",
        "desired_kl": "kl",
    }
    words = []
    for k, v in changes.items():
        v = "-".join(map(str, v)) if isinstance(v, list) else v
        words.append(f"{short.get(k, k)}={v}")
    return " ".join(words) or "-"


def table(runs: list[dict[str, Any]], budgets: list[int], threshold: float) -> list[str]:
    """One line per run: its changes, the metric at each budget, minutes, steps/s and load."""
    head = " ".join(f"{se.steps_label(b):>6}" for b in budgets)
    lines = [
        f"{'name':<16} {'ctrl':<9} {'s':>1} {'base':<10} {'changes':<34} {head} "
        f"{'min@' + se.steps_label(budgets[-1]):>8} {'to ' + f'{threshold:g}':>8} "
        f"{'min to':>6} {'steps/s':>7} {'load':>9}"
    ]
    for r in runs:
        load = r["load_average"]
        values = " ".join(f"{_at(r, b):>6.3g}" for b in budgets)
        lines.append(
            f"{r['name']:<16} {r['controller']:<9} {r['seed']:>1} {recipe_label(r['base']):<10} "
            f"{describe(r['changes']):<34} {values} {_minutes_at(r, budgets[-1]):>8.2f} "
            f"{r['steps_to_threshold']:>8.4g} {r['minutes_to_threshold']:>6.3g} "
            f"{r['env_steps_per_s']:>7.0f} {load['before'][0]:>4.2f}-{load['after'][0]:<4.2f}"
        )
    return lines


def settings_of(recipe: Recipe) -> dict[str, Any]:
    """A recipe's settings as a run's JSON has them (`num_envs` and the PPO fields but the
    checkpoint interval, tuples as lists)."""
    ppo = json.loads(json.dumps(dataclasses.asdict(recipe.ppo)))
    ppo.pop("save_interval")
    return {"num_envs": recipe.num_envs, **ppo}


def runs_of(runs: list[dict[str, Any]], recipe: str, controller: str) -> list[dict[str, Any]]:
    """The runs of `controller` whose settings are the registered recipe's (whatever their
    sweep name), one per seed (the longest, the first of equal length), by seed."""
    want = settings_of(get_recipe(recipe))
    out: dict[int, dict[str, Any]] = {}
    for r in runs:
        have = {"num_envs": r["num_envs"], **r["ppo"]}
        have.pop("save_interval", None)
        if r["controller"] == controller and have == want:
            if r["seed"] not in out or _last(r) > _last(out[r["seed"]]):
                out[r["seed"]] = r
    return [out[s] for s in sorted(out)]


def _last(r: dict[str, Any]) -> int:
    return r["budgets"][-1]["env_steps"]


def headlines(
    runs: list[dict[str, Any]], task: str, controller: str, name: str, baseline: str
) -> dict[str, tuple[float, str]]:
    """Issue 22's headline figures of recipe `name`'s runs against recipe `baseline`'s (the
    runs with their settings, `runs_of`): key -> (value, a note where it is nan or a bound)."""
    head = se.HEADLINES[task]
    prefix = f"{task}_{controller}"
    mine, base = runs_of(runs, name, controller), runs_of(runs, baseline, controller)
    out: dict[str, tuple[float, str]] = {}
    key = f"{prefix}_train_{head.short}_at_{se.steps_label(head.budget)}"
    at = [_at(r, head.budget) for r in mine]
    out[key] = (
        (float(np.mean(at)), f"mean of seeds {[r['seed'] for r in mine]}, their values {at}")
        if mine and not np.isnan(at).any()
        else (math.nan, f"no {name} runs measured at {se.steps_label(head.budget)}")
    )
    key = f"{prefix}_minutes_to_{head.threshold:g}{head.short}_vs_{baseline}"
    ours = next((r for r in mine if r["seed"] == 1), None)
    theirs = next((r for r in base if r["seed"] == 1), None)
    if ours is None or theirs is None:
        out[key] = (math.nan, f"needs seed 1 of both {name} and {baseline}")
    elif math.isnan(ours["minutes_to_threshold"]) or math.isnan(theirs["minutes_to_threshold"]):
        out[key] = (math.nan, f"{name} or {baseline} (seed 1) did not reach {head.threshold:g}")
    else:
        out[key] = (
            ours["minutes_to_threshold"] / theirs["minutes_to_threshold"],
            f"seed 1: {name} {ours['minutes_to_threshold']:.2f} min "
            f"({ours['steps_to_threshold']:.4g} steps), {baseline} "
            f"{theirs['minutes_to_threshold']:.2f} min ({theirs['steps_to_threshold']:.4g} steps)",
        )
    key = f"{prefix}_steps_to_90pct"
    values = [r["steps_to_90pct"] for r in mine]
    late = [
        r["seed"]
        for r in mine
        if r["log"]["env_steps"]
        and r["steps_to_90pct"] > (1 - se.SMOOTHING) * r["log"]["env_steps"][-1]
    ]
    note = f"per seed {[f'{v:.4g}' for v in values]}, each of its own run's length"
    if late:
        note += f"; a lower bound for seeds {late} (the curve still improving at its end)"
    out[key] = (float(np.mean(values)) if mine else math.nan, note)
    return out


def figure(runs: list[dict[str, Any]], threshold: float, path: Path, title: str) -> Path:
    """Each run's evaluations against env steps and against minutes (an error on a log
    scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, higher, label = se.headline_metric(runs[0]["task"])
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    colors = plt.cm.tab20(np.linspace(0, 1, 20))
    for i, r in enumerate(runs):
        run_label = f"{r['name']} {r['controller']} s{r['seed']}"
        style = "--" if r["controller"] != "osc" else "-"
        for ax, x, scale in zip(axes, ("env_steps", "minutes"), (1e6, 1.0), strict=True):
            xs = np.array([b[x] for b in r["budgets"]]) / scale
            ys = [b["mean"] for b in r["budgets"]]
            ax.plot(xs, ys, style, marker=".", color=colors[i % 20], lw=1, label=run_label)
    for ax, xlabel in zip(axes, ("env steps (M)", "minutes (iterations' time)"), strict=True):
        ax.axhline(threshold, color="gray", ls=":", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"train {label}, deterministic policy")
        ax.set_yscale("linear" if higher else "log")  # an error spans decades
        ax.grid(alpha=0.3, which="both")
    axes[1].legend(fontsize=6, ncol=2, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summary(args: argparse.Namespace) -> dict[str, Any]:
    """Print the table of every run (and the headline figures), write summary.json and the
    figure."""
    runs = load_runs(args.out)
    if not runs:
        raise UserError(f"no runs under {args.out / 'results'}")
    budgets = [se._steps(b) for b in args.budgets]
    threshold = se.HEADLINES[runs[0]["task"]].threshold
    print("\n".join(table(runs, budgets, threshold)))
    result: dict[str, Any] = {
        "runs": [
            {
                "name": r["name"],
                "controller": r["controller"],
                "seed": r["seed"],
                "base": recipe_label(r["base"]),
                "changes": r["changes"],
                "at": {se.steps_label(b["budget"]): b["mean"] for b in r["budgets"]},
                "minutes": r["minutes"],
                "steps_to_threshold": r["steps_to_threshold"],
                "minutes_to_threshold": r["minutes_to_threshold"],
                "env_steps_per_s": r["env_steps_per_s"],
            }
            for r in runs
        ]
    }
    if args.headline:
        heads = headlines(runs, runs[0]["task"], "osc", args.headline, args.baseline)
        print(f"\nheadline figures of {args.headline!r} against {args.baseline!r}:")
        for key, (value, note) in heads.items():
            if note:
                print(f"# {key}: {note}")
            print(f"{key} = {value:.4g}")
        result["headlines"] = {k: v for k, (v, _) in heads.items()}
    (args.out / "summary.json").write_text(json.dumps(result, indent=1) + "\n")
    names = args.figure_names
    shown = [r for r in runs if not names or r["name"] in names]
    figure(shown, threshold, args.out / args.figure, args.title)
    print(f"\nwrote {args.out / 'summary.json'} and {args.out / args.figure}")
    return result


def main(argv: list[str] | None = None) -> None:
    from oscar.controllers import controller_names

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="one training run, its JSON written when it ends")
    r.add_argument("name")
    r.add_argument("--base", default="playground", choices=recipe_names())
    r.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    r.add_argument("--task", default="trace", choices=sorted(se.HEADLINES))
    r.add_argument("--controller", default="osc", choices=controller_names())
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--budgets", nargs="+", default=["200k", "300k", "400k", "500k"])
    r.add_argument("--out", type=Path, default=OUT)
    r.add_argument("--overwrite", action="store_true")
    r.add_argument(
        "--keep-runs",
        metavar="DIR",
        help="keep the run's directory (checkpoints, metrics) under DIR instead of removing it",
    )
    s = sub.add_parser("summary", help="the table and figure of every run so far")
    s.add_argument("--out", type=Path, default=OUT)
    s.add_argument(
        "--budgets",
        nargs="+",
        default=["200k", "300k", "400k", "500k"],
        help="the table's budgets (nan where a run has no evaluation there)",
    )
    s.add_argument("--headline", default=None, help="recipe of the headline figures")
    s.add_argument("--baseline", default="original")
    s.add_argument("--figure", default="sweep_curves.png")
    s.add_argument("--figure-names", nargs="*", default=None, help="only the runs of these names")
    s.add_argument("--title", default="recipe sweep: trace, train distribution")
    args = p.parse_args(argv)
    try:
        run(args) if args.command == "run" else summary(args)
    except UserError as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
