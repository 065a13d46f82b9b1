"""The report's tables, as markdown lines, from a grid's results (`Results`).

- Table I's layout for a phase (a row per controller, a column per task: the task metric's mean
  +- std over seeds, the best in bold, the "Δ over the best baseline" row; on the zero-shot
  distribution the paper's numbers beside ours; after finetuning the env steps each
  controller's finetuning needed to reach 90 % of its final level);
- Table II's layout for an ablation spec (the train return and the zero-shot degradation, the
  zero-shot return minus the train return);
- the deterministic policy's return per phase, the model accuracy, and the seconds per
  iteration each phase measured.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from oscar.experiments.analysis import paper
from oscar.experiments.analysis.results import PHASES, Results, spec_phases, variant_label
from oscar.experiments.analysis.stats import (
    Stat,
    best_variant,
    bold_best,
    delta_of_means,
    delta_over_best,
)
from oscar.experiments.scheduler.kinds import owns_run
from oscar.tasks.registry import task_metric

Table = tuple[list[str], dict[str, dict[str, Stat | None]]]
"""Markdown lines and the numbers: task -> variant -> stat."""


def pct(x: float) -> str:
    """A fraction as a signed percentage ("+18.0 %"; "n/a" where it is not finite)."""
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def _delta(stats: Mapping[str, Stat | None], reference: str, higher_is_better: bool) -> str:
    """The "Δ over the best baseline" cell of the reference's stat ("–" without one)."""
    ref = stats.get(reference)
    others = {v: s for v, s in stats.items() if v != reference}
    b = best_variant(others, higher_is_better)
    if not ref or not b:
        return "–"
    return pct(delta_over_best(ref.mean, others[b].mean, higher_is_better))  # type: ignore[union-attr]


def metric_table(res: Results, phase: str) -> Table:
    """Table I's layout for a phase (markdown lines) and the numbers: task -> variant -> stat."""
    spec = res.spec
    return table_i({t: [res] for t in spec.tasks}, spec.controllers, spec.reference, phase)


def row_grid(grids: Sequence[Results], variant: str) -> Results:
    """Of a task column's grids, the one a controller's row is read from: the first that ran
    it (the first grid where none did, whose cells then give "–")."""
    return next((g for g in grids if variant in g.spec.controllers), grids[0])


def table_i(
    columns: Mapping[str, Sequence[Results]],
    controllers: Sequence[str],
    reference: str,
    phase: str,
) -> Table:
    """Table I's layout for a phase, a column per task read from its grids (`columns`: task ->
    grids, each row from the first that ran its controller: `row_grid`), a row per controller
    (those no grid ran show "–"); markdown lines and the numbers: task -> variant -> stat."""
    tasks = list(columns)
    src = {t: {v: row_grid(columns[t], v) for v in controllers} for t in tasks}
    stats = {t: {v: src[t][v].metric(t, v, phase)[0] for v in controllers} for t in tasks}
    paper_column = phase == "zero_shot"
    head = ["controller"]
    for t in tasks:
        m = task_metric(t)
        head.append(f"{t}: {m.label} {'↑' if m.higher_is_better else '↓'}")
        if paper_column:
            head.append("paper")
        if phase == "finetune":
            head.append("env steps to 90 %")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    best = {t: bold_best(stats[t], task_metric(t).higher_is_better) for t in tasks}
    for v in controllers:
        row = [variant_label(v)]
        for t in tasks:
            s = stats[t][v]
            cell = s.text(1, len(src[t][v].spec.seeds)) if s else "–"
            row.append(f"**{cell}**" if s and best[t] == v else cell)
            if paper_column:
                p = paper.TABLE_I.get(t, {}).get(v)
                row.append(f"{p[0]:.1f} ± {p[1]:.1f}" if p else "–")
            if phase == "finetune":
                steps = src[t][v].finetune_steps_to_90(t, v)
                row.append(f"{steps / 1e3:.0f} k" if steps is not None else "–")
        lines.append("| " + " | ".join(row) + " |")
    row = ["Δ over the best baseline"]
    for t in tasks:
        m = task_metric(t)
        row.append(_delta(stats[t], reference, m.higher_is_better))
        if paper_column:
            pp = paper.TABLE_I.get(t, {})
            if "oscar" in pp and reference == "oscar":
                means = {k: v[0] for k, v in pp.items()}
                row.append(pct(delta_of_means(means, "oscar", m.higher_is_better)))
            else:
                row.append("–")
        if phase == "finetune":
            row.append("")
    lines.append("| " + " | ".join(row) + " |")
    return lines, stats


def ablation_table(res: Results) -> list[str]:
    """Table II's layout per task: train return and zero-shot degradation, mean +- std."""
    spec = res.spec
    lines: list[str] = []
    for t in spec.tasks:
        train, degr = {}, {}
        for v in spec.controllers:
            tr, zs = res.returns(t, v, "train"), res.returns(t, v, "zero_shot")
            train[v] = Stat.of(list(tr.values()))
            degr[v] = Stat.of([zs[s] - tr[s] for s in tr if s in zs])
        paper_columns = t == paper.TABLE_II_TASK
        head = ["variant", "train return ↑", "zero-shot degradation ↑"]
        head += ["paper: train return", "paper: degradation"] if paper_columns else []
        lines += [
            f"**{t}**"
            + (
                ""
                if paper_columns
                else f" (the paper's Table II is on "
                f"{paper.TABLE_II_TASK}: no published numbers to set beside these)"
            ),
            "",
            "| " + " | ".join(head) + " |",
            "|" + "---|" * len(head),
        ]
        bt, bd = bold_best(train, True), bold_best(degr, True)
        for v in spec.controllers:
            row = [variant_label(v)]
            for stats, best in ((train, bt), (degr, bd)):
                s = stats[v]
                cell = s.text(0, len(spec.seeds)) if s else "–"
                row.append(f"**{cell}**" if s and best == v else cell)
            if paper_columns:
                p = paper.TABLE_II.get(v)
                row += [f"{p[0]} ± {p[1]}", f"{p[2]}"] if p else ["–", "–"]
            lines.append("| " + " | ".join(row) + " |")
        row = ["Δ over the best baseline"]
        row += [_delta(stats, spec.reference, True) for stats in (train, degr)]
        if paper_columns:  # the paper's own rows: its reference is OSCAR
            for column in (0, 2):  # train return, degradation
                means = {k: v[column] for k, v in paper.TABLE_II.items()}
                row.append(pct(delta_of_means(means, "oscar", True)))
        lines += ["| " + " | ".join(row) + " |", ""]
    return lines


def return_table(res: Results) -> list[str]:
    """The deterministic policy's episode return per phase, mean +- std over seeds: a ranking
    where the task metric cannot give one (no controller completing a task at a small budget)."""
    spec = res.spec
    phases = spec_phases(spec, first=("train", "zero_shot"))
    head = ["task", "controller", *[f"{PHASES[p].removeprefix('the ')} ↑" for p in phases]]
    rows = []
    for t in spec.tasks:
        stats = {
            p: {v: Stat.of(list(res.returns(t, v, p).values())) for v in spec.controllers}
            for p in phases
        }
        best = {p: bold_best(stats[p], True) for p in phases}
        for v in spec.controllers:
            cells = []
            for p in phases:
                st = stats[p][v]
                cell = st.text(1, len(spec.seeds)) if st else "–"
                cells.append(f"**{cell}**" if st and best[p] == v else cell)
            if any(c != "–" for c in cells):
                rows.append("| " + " | ".join([t, variant_label(v), *cells]) + " |")
    if not rows:
        return ["No evaluation is done yet."]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows]


def accuracy_table(res: Results) -> list[str]:
    """The model-accuracy numbers, mean +- std over seeds, per task and controller."""
    spec = res.spec
    dists = spec.accuracy.distributions if spec.accuracy else ()
    rows = []
    for t in spec.tasks:
        for v in spec.controllers:
            cols, any_value = [], False
            for d in dists:
                vals: dict[str, list[float]] = {
                    "H_rel_err": [],
                    "gravity_err_nm": [],
                    "torque_nmse": [],
                }
                for seed in spec.seeds:
                    c = res.cell(t, v, seed, f"accuracy-{d}")
                    r = res.results.get(c.id, {}).get("accuracy", {}) if c else {}
                    for k in vals:
                        if k in r:
                            vals[k].append(float(r[k]))
                for k, digits in (("H_rel_err", 3), ("gravity_err_nm", 2), ("torque_nmse", 3)):
                    s = Stat.of(vals[k])
                    any_value |= s is not None
                    cols.append(s.text(digits) if s else "–")
            if any_value:
                rows.append("| " + " | ".join([t, variant_label(v), *cols]) + " |")
    if not rows:
        return ["No model-accuracy cell is done yet."]
    head = ["task", "controller"]
    for d in dists:
        head += [f"{d}: H rel. error", f"{d}: gravity error (N m)", f"{d}: torque nMSE"]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows]


def convergence_table(res: Results) -> tuple[list[str], int]:
    """Per task, controller and run phase (train, finetune), each seed's change over the last
    fifth of its run as a share of its curve's range, of the task metric / the return, and
    its flag (`oscar.experiments.analysis.convergence`); markdown lines and the count of done
    run cells that are not converged (those too short to tell included)."""
    spec = res.spec
    kinds = ["train"] + (["finetune"] if spec.finetune else [])
    rows, not_converged = [], 0
    mark = {True: "flat", False: "**not converged**", None: "too short to tell"}
    for t in spec.tasks:
        for v in spec.controllers:
            for kind in kinds:
                cells, done = [], 0
                for seed in spec.seeds:
                    conv = res.convergence(t, v, seed, kind)
                    if conv is None:
                        cells.append("–")
                        continue
                    done += 1
                    not_converged += conv.converged is not True
                    flag = "flat within its noise" if conv.within_noise else mark[conv.converged]
                    cells.append(f"{pct(conv.metric.change)} / {pct(conv.ret.change)}: {flag}")
                if done:
                    rows.append("| " + " | ".join([t, variant_label(v), kind, *cells]) + " |")
    if not rows:
        return ["No train or finetune cell is done yet."], 0
    head = ["task", "controller", "phase", *[f"seed {s}" for s in spec.seeds]]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows], not_converged


def paper_orderings(res: Results, zero_shot: Mapping[str, Mapping[str, Stat | None]]) -> list[str]:
    """Per task, the zero-shot ordering (best first) of the controllers the paper's Table I
    has, ours and the paper's (`oscar.experiments.analysis.paper`)."""
    out = []
    for t in res.spec.tasks:
        m = task_metric(t)
        ours = {
            v: s.mean
            for v, s in zero_shot.get(t, {}).items()
            if s and v in paper.TABLE_I.get(t, {})
        }
        if len(ours) < 2:
            continue
        theirs = {v: paper.TABLE_I[t][v][0] for v in ours}
        a, b = _order(ours, m.higher_is_better), _order(theirs, m.higher_is_better)
        out.append(
            f"- {t}, zero-shot, best first: ours {_ordered(a, ours)}; the paper's "
            f"{_ordered(b, theirs)}" + (" (the same order)." if a == b else ".")
        )
    return out


def _order(means: Mapping[str, float], higher_is_better: bool) -> list[str]:
    return sorted(means, key=means.__getitem__, reverse=higher_is_better)


def _ordered(order: Sequence[str], means: Mapping[str, float]) -> str:
    """Controllers in order, "=" between equal means, "," between others."""
    out = variant_label(order[0])
    for prev, v in zip(order, order[1:], strict=False):
        out += (" = " if means[v] == means[prev] else ", ") + variant_label(v)
    return out


def timing_table(res: Results) -> list[str]:
    """Median seconds per iteration of every phase (the figure sizes are derived from)."""
    groups: dict[tuple, list[dict]] = {}
    for cid, r in res.results.items():
        c = res.by_id[cid]
        if owns_run(c):
            groups.setdefault((c.kind, c.task or "pretrain", c.variant or "oscar"), []).append(r)
    if not groups:
        return ["No run cell is done yet."]
    lines = [
        "| phase | task | controller | runs | s per iteration (median) | env steps/s | wall min (mean) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (kind, task, v), rs in sorted(groups.items()):
        its = [r["timing"]["iteration_s"] for r in rs if "iteration_s" in r.get("timing", {})]
        sps = [r["timing"]["steps_per_s"] for r in rs if "steps_per_s" in r.get("timing", {})]
        wall = [r["timing"]["wall_s"] / 60 for r in rs if "wall_s" in r.get("timing", {})]
        med = lambda a: f"{sorted(a)[len(a) // 2]:.3g}" if a else "–"  # noqa: E731
        lines.append(
            f"| {kind} | {task} | {variant_label(v)} | {len(rs)} | {med(its)} | {med(sps)} | "
            f"{(sum(wall) / len(wall)) if wall else float('nan'):.1f} |"
        )
    return lines


def sources(res: Results, phase: str) -> list[str]:
    out = []
    for t in res.spec.tasks:
        for v in res.spec.controllers:
            runs = res.metric(t, v, phase)[1]
            if runs:
                out.append(f"- {t}, {variant_label(v)}: " + ", ".join(f"`{r}`" for r in runs))
    return out
