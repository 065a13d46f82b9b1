"""A grid's report (`report.md` and `figures/`), built from the cells' small result files only,
so that it can be rebuilt from what is committed, without checkpoints (`oscar experiment
report DIR`; `oscar experiment run` writes it when the grid's run ends).

What it shows, for the cells that are done:

- Table I's layout for the zero-shot distribution: a row per controller, a column per task, the
  task metric's mean +- std over seeds (trace: tracking error in mm, lower is better; pour: %
  filled; push: % completed), the best in bold, the "Delta over the best baseline" row and the
  paper's published numbers beside ours; the same on the train distribution and after
  finetuning, with the env steps each controller's finetuning needed to reach 90 % of its final
  level;
- the deterministic policy's episode return on each of those distributions, mean +- std over
  seeds (a ranking where no controller scores on the task metric yet);
- for an ablation spec, Table II's layout: the train return (the deterministic policy's return
  on the train distribution) and the zero-shot degradation (zero-shot return minus train
  return), mean +- std over seeds;
- learning curves (metric against env steps, mean +- std band over seeds) of the train and the
  finetune phase, and the pretraining's model error;
- the model accuracy of every controller that reads a model (`oscar.experiments.accuracy`);
- per episode (the evaluations that recorded their episodes): each cell's spread (median, 10th
  and 90th percentile), per controller the drawn parameter that explains its metric best, and
  where one parameter dominates, the task metric within its strata
  (`oscar.experiments.analysis.episodes`, `...episode_tables`);
- a convergence flag per train and finetune cell: the slope of its task-metric and return
  curves over the last fifth of the run against a threshold (`...convergence`);
- the orderings of the paper's controllers zero-shot, ours and the paper's;
- the seconds per iteration each phase measured (what the specs' sizes are derived from);
- a header with the spec, the commit, package versions, machine and wall time; under every table
  the run directories its numbers came from; failed cells with their errors and logs.

The tables are `oscar.experiments.analysis.tables`, the figures `...figures`, the statistics
`...stats`, the paper's numbers `...paper`.

It ends with its headline figures, one `key = value` per line: `cells_total`, `cells_done`,
`cells_failed`, `cells_not_converged` (done train and finetune cells whose curves are not flat
or too short to tell), `grid_wall_minutes`, and per task T and controller C `T_zero_shot_C`
(the Table I number) and `T_oscar_vs_best_baseline_zero_shot`: the reference controller's
metric over the best other controller's (every other row of the grid), oriented so that below
1 means the reference is better.

Statistics: a seed's number is its evaluation's mean over episodes; the table gives the mean
over seeds and their sample standard deviation (n - 1; 0 for one seed), with the seed count
where fewer seeds than the spec's are done. "Delta over the best baseline" is the paper's:
(reference - best) / |best| where higher is better, (best - reference) / |best| where lower is.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from oscar.experiments.analysis.convergence import T_MIN, THRESHOLD
from oscar.experiments.analysis.episode_tables import episode_sections, paired_verdict
from oscar.experiments.analysis.figures import plot_curves, plot_pretrain
from oscar.experiments.analysis.results import PHASES, Results, spec_phases, variant_label
from oscar.experiments.analysis.stats import Stat, best_variant, ratio_to_best, reference_ratio
from oscar.experiments.analysis.tables import (
    ablation_table,
    accuracy_table,
    convergence_table,
    metric_table,
    paper_orderings,
    return_table,
    sources,
    timing_table,
)
from oscar.files import atomic_write
from oscar.tasks.registry import task_metric


def headlines(
    res: Results, zero_shot: Mapping[str, Mapping[str, Stat | None]], not_converged: int = 0
) -> dict[str, Any]:
    """The report's headline figures (see the module docstring); `not_converged`: the done run
    cells the convergence table flags (`oscar.experiments.analysis.tables.convergence_table`)."""
    spec = res.spec
    failed = sum(
        1 for cid, s in res.states.items() if s.get("status") == "failed" and cid not in res.results
    )
    out: dict[str, Any] = {
        "cells_total": len(res.cells),
        "cells_done": len(res.results),
        "cells_failed": failed,
        "cells_not_converged": not_converged,
        "grid_wall_minutes": round(res.wall_minutes(), 1),
    }
    for t in spec.tasks:
        m = task_metric(t)
        for v in spec.controllers:
            s = zero_shot[t][v]
            out[f"{t}_zero_shot_{v}"] = round(s.mean, 3) if s else float("nan")
        ratio = reference_ratio(zero_shot[t], spec.reference, m.higher_is_better)
        out[f"{t}_{spec.reference}_vs_best_baseline_zero_shot"] = round(ratio, 3)
    return out


def _verdicts(res: Results, zero_shot: Mapping[str, Mapping[str, Stat | None]]) -> list[str]:
    spec = res.spec
    out = []
    for t in spec.tasks:
        m = task_metric(t)
        ref = zero_shot[t].get(spec.reference)
        others = {v: s for v, s in zero_shot[t].items() if v != spec.reference}
        b = best_variant(others, m.higher_is_better)
        if not ref or not b:
            out.append(f"- {t}: not enough finished cells to compare.")
            continue
        better = ratio_to_best(ref.mean, others[b].mean, m.higher_is_better) < 1
        overlap = abs(ref.mean - others[b].mean) <= ref.std + others[b].std
        name = variant_label(spec.reference)
        pair = paired_verdict(res, t, "zero_shot", b)
        out.append(
            f"- {t}: {name} {ref.mean:.1f} against the best baseline, {variant_label(b)}, "
            f"{others[b].mean:.1f} ({m.label}): {name} is {'better' if better else 'not better'}"
            + (" (within one std of each other)" if overlap else "")
            + "."
            + (f" {pair}" if pair else "")
        )
    return out


def _header(res: Results) -> list[str]:
    spec = res.spec
    data = res.data
    versions = [r["versions"] for r in res.results.values() if "versions" in r]
    commits = sorted(
        {
            f"{v.get('git_commit') or 'unknown'}{' (dirty)' if v.get('git_dirty') else ''}"
            for v in versions
        }
    )
    packages = ", ".join(
        f"{k} {versions[0][k]}"
        for k in ("python", "oscar", "torch", "mujoco", "numpy", "rsl_rl")
        if versions and k in versions[0]
    )
    machines = {}
    for s in data.get("sessions", []):
        m = s.get("machine")
        if not m:
            continue
        machines[m.get("host")] = (
            f"{m.get('host')}: {m.get('cpu', 'cpu unknown')}, "
            f"{m.get('cpus_usable')} usable of {m.get('cpus')} CPUs, "
            f"{m.get('memory_gib', '?')} GiB; {m.get('platform')}"
        )
    sessions = data.get("sessions", [])
    executors = ", ".join(
        f"{s['executor']} x{s.get('workers')}" for s in sessions if "executor" in s
    )
    src = data.get("source", {})
    counts: dict[str, int] = {}
    for c in res.cells:
        st = "done" if c.id in res.results else res.states.get(c.id, {}).get("status", "not run")
        counts[st] = counts.get(st, 0) + 1
    desc = spec.description.strip().split("\n\n")[0].replace("\n", " ")
    reused: dict[str, int] = {}
    for r in res.results.values():
        if r.get("reused_from"):
            reused[r["reused_from"]] = reused.get(r["reused_from"], 0) + 1
    copied = (
        [
            "- cells copied from other grids that ran the same commands (`--reuse`; their wall "
            "time is not in this grid's): "
            + ", ".join(f"{n} from `{src}`" for src, n in sorted(reused.items()))
        ]
        if reused
        else []
    )
    return [
        f"# Experiment report: {spec.name} (spec version {spec.version})",
        "",
        desc,
        "",
        f"- tasks {list(spec.tasks)}; controllers {list(spec.controllers)}; seeds {list(spec.seeds)};"
        f" preset {spec.preset}",
        f"- grid created {data.get('created')} at commit {src.get('git_commit')}"
        f"{' (dirty)' if src.get('git_dirty') else ''}; cells ran at {', '.join(commits) or '–'}",
        f"- packages: {packages or '–'}",
        f"- machine: {'; '.join(machines.values()) or '–'}",
        f"- wall time: {res.wall_minutes():.1f} min over {len(sessions)} session(s) ({executors or '–'})",
        f"- cells: {len(res.cells)}: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())),
        *copied,
        *_setup(res),
        "- every number below comes from the cells' `cells/<cell>/result.json`; the run "
        "directories named under each table are relative to the grid directory",
    ]


def _setup(res: Results) -> list[str]:
    """The header's lines on how the cells were trained: the torque baselines' gravity, the
    recipe, sizes still provisional."""
    spec = res.spec
    out = []
    by_gravity: dict[str, list[str]] = {}
    for v in spec.controllers:
        if (g := spec.gravity(v)) is not None:
            by_gravity.setdefault(g, []).append(variant_label(v))
    if by_gravity:
        words = {"links": "the arm's links alone, the paper's", "exact": "MuJoCo's exact"}
        out.append(
            "- the torque baselines' gravity compensation: "
            + "; ".join(
                f"{words[g]} ({', '.join(rows)})"
                for g, rows in sorted(by_gravity.items(), reverse=True)
            )
        )
    if spec.recipe:
        out.append(f"- train runs on the `{spec.recipe}` recipe (`oscar.rl.recipes`)")
    if spec.provisional:
        out.append(
            "- **the train and finetune budgets are provisional**: placeholders, not yet the "
            "budget measured for the grid's question"
        )
    return out


def build_report(out: str | os.PathLike, figures: bool = True) -> tuple[str, dict[str, Any]]:
    """The report's markdown and its headline figures; figures (PNG) written beside it."""
    res = Results(out)
    spec = res.spec
    root = res.grid.root
    lines = _header(res)
    zero_shot: dict[str, dict[str, Stat | None]] = {}
    for phase in spec_phases(spec):
        table, stats = metric_table(res, phase)
        if phase == "zero_shot":
            zero_shot = stats
            lines += ["", "## Table I: zero-shot (the task metric, mean ± std over seeds)", ""]
        else:
            lines += ["", f"## The task metric on {PHASES[phase]}", ""]
        if phase == "finetune" and spec.finetune:
            lines += [
                f"Finetuned {spec.finetune.iterations} iterations with {spec.finetune.num_envs} "
                f"envs on `{spec.finetune.distribution}`, evaluated there; env steps to 90 %: the "
                "finetune's env steps until its mean curve over seeds first reached 90 % of its "
                "final level.",
                "",
            ]
        lines += table + ["", "Sources:", *(sources(res, phase) or ["- none yet"])]
    if not zero_shot:
        zero_shot = {t: {v: None for v in spec.controllers} for t in spec.tasks}
    lines += [
        "",
        "## Episode return of the deterministic policy (mean ± std over seeds)",
        "",
        *return_table(res),
    ]
    lines += episode_sections(res)
    lines += ["", "## Reading", "", *_verdicts(res, zero_shot), *paper_orderings(res, zero_shot)]
    if spec.layout == "ablation":
        lines += [
            "",
            "## Table II: ablations (deterministic-policy return)",
            "",
            *ablation_table(res),
        ]
    lines += [
        "",
        "## The models against MuJoCo, on the states the policies visit",
        "",
        "H relative error ||H_hat - M||_F / ||M||_F and gravity error at the states of the "
        "deterministic policy, torque nMSE of H_hat qdd + c_hat + g_hat against the applied "
        "torque (`oscar.experiments.accuracy`); mean ± std over seeds.",
        "",
        *accuracy_table(res),
    ]
    if figures:
        figs = [
            ("train", "learning_curves_train.png"),
            ("finetune", "learning_curves_finetune.png"),
        ]
        drawn = [(k, p) for k, name in figs if (p := plot_curves(res, k, root / "figures" / name))]
        pre = plot_pretrain(res, root / "figures" / "pretrain_model_error.png")
        if drawn or pre:
            lines += ["", "## Learning curves (mean ± std over seeds)", ""]
            lines += [f"![{k}](figures/{p.name})" for k, p in drawn]
            if pre:
                lines.append(f"![pretraining](figures/{pre.name})")
    conv, not_converged = convergence_table(res)
    lines += [
        "",
        "## Convergence: the slope over the last fifth of each run",
        "",
        "Per seed, the least-squares change over the last fifth of the run's env steps as a "
        "share of the curve's 5-95 % range, of the task metric / the episode return (the "
        "training policy's records); a curve is still moving when its change is beyond "
        f"±{100 * THRESHOLD:.0f} % and its slope more than {T_MIN:g} standard errors from "
        'zero, flat otherwise ("within its noise" where the change is beyond the threshold '
        "but the slope's errors cover it); a cell is converged when both curves are flat "
        "(`oscar.experiments.analysis.convergence`).",
        "",
        *conv,
    ]
    lines += ["", "## Seconds per iteration, as measured", "", *timing_table(res)]
    failed = [
        (cid, s)
        for cid, s in res.states.items()
        if s.get("status") == "failed" and cid not in res.results
    ]
    if failed:
        lines += ["", "## Failed cells", ""]
        lines += [f"- `{cid}`: {s.get('error')} (log: `{s.get('log')}`)" for cid, s in failed]
    heads = headlines(res, zero_shot, not_converged)
    lines += [
        "",
        "## Headline figures",
        "",
        "```",
        *[f"{k} = {v}" for k, v in heads.items()],
        "```",
        "",
    ]
    return "\n".join(lines), heads


def write_report(out: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """Write `report.md` (and `figures/`) into the grid directory; returns its path and the
    headline figures."""
    text, heads = build_report(out)
    path = Path(out) / "report.md"
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))
    return path, heads
