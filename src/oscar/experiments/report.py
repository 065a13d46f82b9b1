"""A grid's report (`report.md` and `figures/`), built from the cells' small result files only,
so that it can be rebuilt from what is committed, without checkpoints.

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
- the seconds per iteration each phase measured (what the specs' sizes are derived from);
- a header with the spec, the commit, package versions, machine and wall time; under every table
  the run directories its numbers came from; failed cells with their errors and logs.

It ends with its headline figures, one `key = value` per line: `cells_total`, `cells_done`,
`cells_failed`, `grid_wall_minutes`, and per task T and controller C `T_zero_shot_C` (the Table
I number) and `T_oscar_vs_best_baseline_zero_shot`: the reference controller's metric over the
best other controller's, oriented so that below 1 means the reference is better.

Statistics: a seed's number is its evaluation's mean over episodes; the table gives the mean
over seeds and their sample standard deviation (n - 1; 0 for one seed), with the seed count
where fewer seeds than the spec's are done. "Delta over the best baseline" is the paper's:
(reference - best) / |best| where higher is better, (best - reference) / |best| where lower is.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oscar.experiments.grid import Cell, open_grid
from oscar.experiments.specs import VARIANTS
from oscar.files import atomic_write


@dataclass(frozen=True)
class TaskMetric:
    """How a task's Table I number is read from an evaluation."""

    key: str
    """The episode metric's name in eval.json (and `Metric/<key>` in metrics.json)."""
    scale: float
    """Factor to the table's unit."""
    label: str
    """Column heading."""
    higher_is_better: bool


TASK_METRICS = {
    "trace": TaskMetric("tracking_error_mm", 1.0, "tracking error (mm)", False),
    "pour": TaskMetric("fill_fraction", 100.0, "% filled", True),
    "push": TaskMetric("completed", 100.0, "% completed", True),
}
"""Task -> its Table I metric (the paper: trace MSE in mm, pour % filled, push % completed)."""

PAPER_TABLE_I = {
    "trace": {"joint_position": (24.4, 34.2), "joint_velocity": (482.2, 175.4),
              "joint_torque": (37.5, 10.8), "ik": (27.0, 6.1), "osc_fixed": (44.6, 7.4),
              "osc": (26.1, 5.3), "oscar": (20.0, 2.3)},
    "pour": {"joint_position": (1.9, 2.7), "joint_velocity": (0.0, 0.0), "joint_torque": (0.0, 0.0),
             "ik": (0.0, 0.0), "osc_fixed": (0.4, 0.4), "osc": (0.6, 0.2), "oscar": (73.8, 9.2)},
    "push": {"joint_position": (22.8, 16.1), "joint_velocity": (0.9, 0.5), "joint_torque": (8.4, 5.9),
             "ik": (33.4, 1.1), "osc_fixed": (7.7, 2.1), "osc": (46.5, 5.3), "oscar": (76.0, 14.2)},
}  # fmt: skip
"""The paper's Table I (zero-shot, mean +- std over 3 seeds): task -> controller -> (mean, std)."""

PAPER_TABLE_II = {
    "oscar": (844, 19, -62), "oscar_additive": (813, 24, -109), "oscar_no_extrinsics": (845, 45, -171),
    "oscar_base_finetune": (711, 76, -166), "oscar_base_frozen": (774, 99, -105),
    "oscar_base_scratch": (760, 20, -95),
}  # fmt: skip
"""The paper's Table II (cup pouring): variant -> (train return mean, std, zero-shot
degradation)."""

PHASES = {"train": "the train distribution", "zero_shot": "the zero-shot distribution",
          "finetune": "the finetune distribution, after finetuning"}  # fmt: skip


# -- statistics -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stat:
    """A number over seeds."""

    mean: float
    std: float
    n: int

    @classmethod
    def of(cls, values: Sequence[float]) -> Stat | None:
        values = [v for v in values if v is not None and math.isfinite(v)]
        if not values:
            return None
        a = np.asarray(values, dtype=float)
        return cls(float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0, int(a.size))

    def text(self, digits: int = 1, seeds: int | None = None) -> str:
        out = f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"
        return out + (f" ({self.n}/{seeds})" if seeds is not None and self.n < seeds else "")


def delta_over_best(reference: float, best: float, higher_is_better: bool) -> float:
    """The paper's "Delta over the best baseline" as a fraction (0.18 = +18 %)."""
    if best == 0:
        return math.inf if reference != best else 0.0
    return ((reference - best) if higher_is_better else (best - reference)) / abs(best)


def reference_ratio(stats: Mapping[str, Stat | None], reference: str,
                    higher_is_better: bool) -> float:  # fmt: skip
    """`ratio_to_best` of the reference's mean over the best other variant's (nan if either is
    missing)."""
    ref = stats.get(reference)
    others = {v: s for v, s in stats.items() if v != reference}
    b = best_variant(others, higher_is_better)
    if ref is None or b is None:
        return float("nan")
    return ratio_to_best(ref.mean, others[b].mean, higher_is_better)  # type: ignore[union-attr]


def ratio_to_best(reference: float, best: float, higher_is_better: bool) -> float:
    """The reference's metric over the best baseline's, below 1 when the reference is better."""
    num, den = (best, reference) if higher_is_better else (reference, best)
    if den == 0:
        return math.inf if num > 0 else 1.0
    return num / den


def steps_to_fraction(steps: Sequence[float], values: Sequence[float], higher_is_better: bool,
                      fraction: float = 0.9) -> float | None:  # fmt: skip
    """The first env step at which a curve reaches `fraction` of its final level: value >=
    fraction * final where higher is better, value <= final / fraction where lower is; the
    final level is the mean of the last tenth of the curve (at least one point)."""
    if not len(values):
        return None
    v = np.asarray(values, dtype=float)
    final = float(v[-max(1, len(v) // 10) :].mean())
    reached = v >= fraction * final if higher_is_better else v <= final / fraction
    idx = np.flatnonzero(reached)
    return float(steps[int(idx[0])]) if idx.size else None


Curve = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(x, mean, std) of a curve over seeds."""


def mean_curve(curves: Sequence[tuple[Sequence[float], Sequence[float]]]) -> Curve:
    """(x, mean, std) of curves (x, y) over seeds, on the first curve's x up to where every
    curve has data (the others interpolated)."""
    curves = [(np.asarray(x, float), np.asarray(y, float)) for x, y in curves if len(x)]
    if not curves:
        return np.array([]), np.array([]), np.array([])
    x = curves[0][0]
    x = x[x <= min(c[0][-1] for c in curves)]
    ys = np.stack([np.interp(x, cx, cy) for cx, cy in curves])
    return x, ys.mean(0), ys.std(0, ddof=1) if len(ys) > 1 else np.zeros_like(x)


# -- reading a grid ---------------------------------------------------------------------------
class Results:
    """A grid's spec, cells and the results of its finished cells."""

    def __init__(self, out: str | os.PathLike):
        self.spec, self.cells, self.grid = open_grid(out)
        self.by_id = {c.id: c for c in self.cells}
        self.results = {c.id: r for c in self.cells if (r := self.grid.result(c)) is not None}
        self.states = {c.id: s for c in self.cells if (s := self.grid.state(c)) is not None}
        self.data = self.grid.read_grid()

    def cell(self, task: str, variant: str, seed: int, name: str) -> Cell | None:
        return self.by_id.get(f"{task}/{variant}/s{seed}/{name}")

    def phase_cells(self, task: str, variant: str, phase: str) -> list[tuple[Cell, dict]]:
        """The finished evaluation cells of a phase (train, zero_shot, finetune), by seed."""
        name = "finetune-eval" if phase == "finetune" else f"eval-{phase}"
        out = []
        for seed in self.spec.seeds:
            c = self.cell(task, variant, seed, name)
            if c is not None and c.id in self.results:
                out.append((c, self.results[c.id]))
        return out

    def metric(self, task: str, variant: str, phase: str) -> tuple[Stat | None, list[str]]:
        """The task metric of a phase over seeds, and the run directories it came from."""
        m = TASK_METRICS[task]
        values, runs = [], []
        for c, r in self.phase_cells(task, variant, phase):
            entry = r.get("eval", {}).get(m.key)
            if isinstance(entry, Mapping) and "mean" in entry:
                values.append(m.scale * float(entry["mean"]))
                runs.append(c.run)
        return Stat.of(values), runs

    def returns(self, task: str, variant: str, phase: str) -> dict[int, float]:
        """Seed -> the deterministic policy's mean return on a phase's distribution."""
        out = {}
        for c, r in self.phase_cells(task, variant, phase):
            entry = r.get("eval", {}).get("return")
            if isinstance(entry, Mapping) and "mean" in entry:
                out[c.seed] = float(entry["mean"])
        return out

    def wall_minutes(self) -> float:
        """Wall time of the sessions that ran the grid (the cells' span if none recorded)."""
        sessions = self.data.get("sessions", [])
        if sessions:
            return sum(float(s.get("wall_s", 0.0)) for s in sessions) / 60.0
        walls = [r.get("timing", {}).get("wall_s", 0.0) for r in self.results.values()]
        return sum(walls) / 60.0


def _label(variant: str) -> str:
    return VARIANTS[variant].label if variant in VARIANTS else variant


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def best_variant(stats: Mapping[str, Stat | None], higher_is_better: bool) -> str | None:
    """The variant with the best mean (None if no stat)."""
    have = {k: s.mean for k, s in stats.items() if s is not None}
    if not have:
        return None
    return (max if higher_is_better else min)(have, key=have.__getitem__)


def bold_best(stats: Mapping[str, Stat | None], higher_is_better: bool) -> str | None:
    """The variant to set in bold: the best mean if no other variant ties it (None if tied,
    as when no controller scores at all)."""
    b = best_variant(stats, higher_is_better)
    if b is None:
        return None
    ties = [k for k, st in stats.items() if st is not None and st.mean == stats[b].mean]  # type: ignore[union-attr]
    return b if len(ties) == 1 else None


# -- tables -----------------------------------------------------------------------------------
def metric_table(res: Results, phase: str) -> tuple[list[str], dict[str, dict[str, Stat | None]]]:
    """Table I's layout for a phase (markdown lines) and the numbers: task -> variant -> stat."""
    spec = res.spec
    return table_i({t: res for t in spec.tasks}, spec.controllers, spec.reference, phase)


def table_i(columns: Mapping[str, Results], controllers: Sequence[str], reference: str,
            phase: str) -> tuple[list[str], dict[str, dict[str, Stat | None]]]:  # fmt: skip
    """Table I's layout for a phase, a column per task read from its grid (`columns`: task ->
    grid), a row per controller (those a grid did not run show "–"); markdown lines and the
    numbers: task -> variant -> stat."""
    tasks = list(columns)
    stats = {t: {v: columns[t].metric(t, v, phase)[0] for v in controllers} for t in tasks}
    paper = phase == "zero_shot"
    head = ["controller"]
    for t in tasks:
        m = TASK_METRICS[t]
        head.append(f"{t}: {m.label} {'↑' if m.higher_is_better else '↓'}")
        if paper:
            head.append("paper")
        if phase == "finetune":
            head.append("env steps to 90 %")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    best = {t: bold_best(stats[t], TASK_METRICS[t].higher_is_better) for t in tasks}
    for v in controllers:
        row = [_label(v)]
        for t in tasks:
            s = stats[t][v]
            cell = s.text(1, len(columns[t].spec.seeds)) if s else "–"
            row.append(f"**{cell}**" if s and best[t] == v else cell)
            if paper:
                p = PAPER_TABLE_I.get(t, {}).get(v)
                row.append(f"{p[0]:.1f} ± {p[1]:.1f}" if p else "–")
            if phase == "finetune":
                steps = finetune_steps_to_90(columns[t], t, v)
                row.append(f"{steps / 1e3:.0f} k" if steps is not None else "–")
        lines.append("| " + " | ".join(row) + " |")
    row = ["Δ over the best baseline"]
    for t in tasks:
        m = TASK_METRICS[t]
        ref = stats[t].get(reference)
        others = {v: s for v, s in stats[t].items() if v != reference}
        b = best_variant(others, m.higher_is_better)
        row.append(_pct(delta_over_best(ref.mean, others[b].mean, m.higher_is_better))
                   if ref and b else "–")  # fmt: skip
        if paper:
            pp = PAPER_TABLE_I.get(t, {})
            if "oscar" in pp and reference == "oscar":
                pb = (max if m.higher_is_better else min)(
                    v[0] for k, v in pp.items() if k != "oscar"
                )
                row.append(_pct(delta_over_best(pp["oscar"][0], pb, m.higher_is_better)))
            else:
                row.append("–")
        if phase == "finetune":
            row.append("")
    lines.append("| " + " | ".join(row) + " |")
    return lines, stats


def finetune_steps_to_90(res: Results, task: str, variant: str) -> float | None:
    """Env steps the finetuning needed to reach 90 % of its final level (the mean curve over
    seeds of the task metric)."""
    x, y, _ = res_curve(res, task, variant, "finetune", f"Metric/{TASK_METRICS[task].key}")
    if not len(x):
        return None
    return steps_to_fraction(x, y, TASK_METRICS[task].higher_is_better)


def res_curve(res: Results, task: str, variant: str, kind: str, key: str) -> Curve:
    """Mean +- std over seeds of a curve key of the train or finetune runs (x: env steps)."""
    curves = []
    for seed in res.spec.seeds:
        c = res.cell(task, variant, seed, kind)
        r = res.results.get(c.id) if c is not None else None
        if r is None:
            continue
        pts = [(p["env_steps"], p[key]) for p in r.get("curve", []) if key in p]
        if pts:
            x, y = zip(*pts, strict=True)
            scale = TASK_METRICS[task].scale if key == f"Metric/{TASK_METRICS[task].key}" else 1.0
            curves.append((x, [scale * v for v in y]))
    return mean_curve(curves)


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
        paper = t == "pour"
        head = ["variant", "train return ↑", "zero-shot degradation ↑"]
        head += ["paper: train return", "paper: degradation"] if paper else []
        lines += [f"**{t}**" + ("" if paper else " (the paper's Table II is on pour: no published "
                                "numbers to set beside these)"), "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
        bt, bd = bold_best(train, True), bold_best(degr, True)
        for v in spec.controllers:
            row = [_label(v)]
            for stats, best in ((train, bt), (degr, bd)):
                s = stats[v]
                cell = s.text(0, len(spec.seeds)) if s else "–"
                row.append(f"**{cell}**" if s and best == v else cell)
            if paper:
                p = PAPER_TABLE_II.get(v)
                row += [f"{p[0]} ± {p[1]}", f"{p[2]}"] if p else ["–", "–"]
            lines.append("| " + " | ".join(row) + " |")
        row = ["Δ over the best baseline"]
        for stats in (train, degr):
            ref = stats.get(spec.reference)
            others = {v: s for v, s in stats.items() if v != spec.reference}
            b = best_variant(others, True)
            row.append(_pct(delta_over_best(ref.mean, others[b].mean, True)) if ref and b else "–")
        if paper:
            row += ["-0.1 %", "+34.7 %"]
        lines += ["| " + " | ".join(row) + " |", ""]
    return lines


def return_table(res: Results) -> list[str]:
    """The deterministic policy's episode return per phase, mean +- std over seeds: a ranking
    where the task metric cannot give one (no controller completing a task at a small budget)."""
    spec = res.spec
    phases = [p for p in ("train", "zero_shot") if p in spec.eval.distributions]
    phases += ["finetune"] if spec.finetune else []
    head = ["task", "controller", *[f"{PHASES[p].removeprefix('the ')} ↑" for p in phases]]
    rows = []
    for t in spec.tasks:
        stats = {p: {v: Stat.of(list(res.returns(t, v, p).values())) for v in spec.controllers}
                 for p in phases}  # fmt: skip
        best = {p: bold_best(stats[p], True) for p in phases}
        for v in spec.controllers:
            cells = []
            for p in phases:
                st = stats[p][v]
                cell = st.text(1, len(spec.seeds)) if st else "–"
                cells.append(f"**{cell}**" if st and best[p] == v else cell)
            if any(c != "–" for c in cells):
                rows.append("| " + " | ".join([t, _label(v), *cells]) + " |")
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
                rows.append("| " + " | ".join([t, _label(v), *cols]) + " |")
    if not rows:
        return ["No model-accuracy cell is done yet."]
    head = ["task", "controller"]
    for d in dists:
        head += [f"{d}: H rel. error", f"{d}: gravity error (N m)", f"{d}: torque nMSE"]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows]


def timing_table(res: Results) -> list[str]:
    """Median seconds per iteration of every phase (the figure sizes are derived from)."""
    groups: dict[tuple, list[dict]] = {}
    for cid, r in res.results.items():
        c = res.by_id[cid]
        if c.owns_run:
            groups.setdefault((c.kind, c.task or "pretrain", c.variant or "oscar"), []).append(r)
    if not groups:
        return ["No run cell is done yet."]
    lines = ["| phase | task | controller | runs | s per iteration (median) | env steps/s | wall min (mean) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (kind, task, v), rs in sorted(groups.items()):
        its = [r["timing"]["iteration_s"] for r in rs if "iteration_s" in r.get("timing", {})]
        sps = [r["timing"]["steps_per_s"] for r in rs if "steps_per_s" in r.get("timing", {})]
        wall = [r["timing"]["wall_s"] / 60 for r in rs if "wall_s" in r.get("timing", {})]
        med = lambda a: f"{sorted(a)[len(a) // 2]:.3g}" if a else "–"  # noqa: E731
        lines.append(f"| {kind} | {task} | {_label(v)} | {len(rs)} | {med(its)} | {med(sps)} | "
                     f"{(sum(wall) / len(wall)) if wall else float('nan'):.1f} |")  # fmt: skip
    return lines


def _sources(res: Results, phase: str) -> list[str]:
    out = []
    for t in res.spec.tasks:
        for v in res.spec.controllers:
            runs = res.metric(t, v, phase)[1]
            if runs:
                out.append(f"- {t}, {_label(v)}: " + ", ".join(f"`{r}`" for r in runs))
    return out


# -- figures ----------------------------------------------------------------------------------
def _plot_curves(res: Results, kind: str, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = res.spec
    keys = (None, "mean_return")  # None: the task metric
    fig, axes = plt.subplots(2, len(spec.tasks), figsize=(5.5 * len(spec.tasks), 7), squeeze=False)
    drawn = False
    for j, t in enumerate(spec.tasks):
        m = TASK_METRICS[t]
        for i, key in enumerate(keys):
            ax = axes[i][j]
            k = f"Metric/{m.key}" if key is None else key
            for v in spec.controllers:
                x, y, sd = res_curve(res, t, v, kind, k)
                if len(x):
                    drawn = True
                    (line,) = ax.plot(x / 1e6, y, label=_label(v))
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


def _plot_pretrain(res: Results, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    drawn = False
    for ax, key, label in zip(axes, ("model/H_rel_err", "model/gravity_err_nm"),
                              ("H relative error", "gravity error (N m)"), strict=True):  # fmt: skip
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


# -- the report -------------------------------------------------------------------------------
def headlines(res: Results, zero_shot: Mapping[str, Mapping[str, Stat | None]]) -> dict[str, Any]:
    """The report's headline figures (see the module docstring)."""
    spec = res.spec
    failed = sum(1 for cid, s in res.states.items() if s.get("status") == "failed"
                 and cid not in res.results)  # fmt: skip
    out: dict[str, Any] = {
        "cells_total": len(res.cells),
        "cells_done": len(res.results),
        "cells_failed": failed,
        "grid_wall_minutes": round(res.wall_minutes(), 1),
    }
    for t in spec.tasks:
        m = TASK_METRICS[t]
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
        m = TASK_METRICS[t]
        ref = zero_shot[t].get(spec.reference)
        others = {v: s for v, s in zero_shot[t].items() if v != spec.reference}
        b = best_variant(others, m.higher_is_better)
        if not ref or not b:
            out.append(f"- {t}: not enough finished cells to compare.")
            continue
        better = ratio_to_best(ref.mean, others[b].mean, m.higher_is_better) < 1
        overlap = abs(ref.mean - others[b].mean) <= ref.std + others[b].std
        out.append(f"- {t}: {_label(spec.reference)} {ref.mean:.1f} against the best baseline, "
                   f"{_label(b)}, {others[b].mean:.1f} ({m.label}): {_label(spec.reference)} is "
                   f"{'better' if better else 'not better'}"
                   + (" (within one std of each other)" if overlap else "") + ".")  # fmt: skip
    return out


def _header(res: Results) -> list[str]:
    spec = res.spec
    data = res.data
    versions = [r["versions"] for r in res.results.values() if "versions" in r]
    commits = sorted({f"{v.get('git_commit') or 'unknown'}{' (dirty)' if v.get('git_dirty') else ''}"
                      for v in versions})  # fmt: skip
    packages = ", ".join(f"{k} {versions[0][k]}" for k in ("python", "oscar", "torch", "mujoco",
                         "numpy", "rsl_rl") if versions and k in versions[0])  # fmt: skip
    machines = {}
    for s in data.get("sessions", []):
        m = s.get("machine")
        if not m:
            continue
        machines[m.get("host")] = (f"{m.get('host')}: {m.get('cpu', 'cpu unknown')}, "
                                   f"{m.get('cpus_usable')} usable of {m.get('cpus')} CPUs, "
                                   f"{m.get('memory_gib', '?')} GiB; {m.get('platform')}")  # fmt: skip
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
    copied = (["- cells copied from other grids that ran the same commands (`--reuse`; their wall "
               "time is not in this grid's): " + ", ".join(f"{n} from `{src}`" for src, n in
                                                         sorted(reused.items()))]
              if reused else [])  # fmt: skip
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
        "- every number below comes from the cells' `cells/<cell>/result.json`; the run "
        "directories named under each table are relative to the grid directory",
    ]  # fmt: skip


def build_report(out: str | os.PathLike, figures: bool = True) -> tuple[str, dict[str, Any]]:
    """The report's markdown and its headline figures; figures (PNG) written beside it."""
    res = Results(out)
    spec = res.spec
    root = res.grid.root
    lines = _header(res)
    zero_shot: dict[str, dict[str, Stat | None]] = {}
    phases = ["zero_shot", "train"] + (["finetune"] if spec.finetune else [])
    for phase in phases:
        if phase != "finetune" and phase not in spec.eval.distributions:
            continue
        table, stats = metric_table(res, phase)
        if phase == "zero_shot":
            zero_shot = stats
            lines += ["", "## Table I: zero-shot (the task metric, mean ± std over seeds)", ""]
        else:
            lines += ["", f"## The task metric on {PHASES[phase]}", ""]
        if phase == "finetune" and spec.finetune:
            lines += [f"Finetuned {spec.finetune.iterations} iterations with {spec.finetune.num_envs} "
                      f"envs on `{spec.finetune.distribution}`, evaluated there; env steps to 90 %: the "
                      "finetune's env steps until its mean curve over seeds first reached 90 % of its "
                      "final level.", ""]  # fmt: skip
        lines += table + ["", "Sources:", *(_sources(res, phase) or ["- none yet"])]
    if not zero_shot:
        zero_shot = {t: {v: None for v in spec.controllers} for t in spec.tasks}
    lines += ["", "## Episode return of the deterministic policy (mean ± std over seeds)", "",
              *return_table(res)]  # fmt: skip
    lines += ["", "## Reading", "", *_verdicts(res, zero_shot)]
    if spec.layout == "ablation":
        lines += [
            "",
            "## Table II: ablations (deterministic-policy return)",
            "",
            *ablation_table(res),
        ]
    lines += ["", "## The models against MuJoCo, on the states the policies visit", "",
              "H relative error ||H_hat - M||_F / ||M||_F and gravity error at the states of the "
              "deterministic policy, torque nMSE of H_hat qdd + c_hat + g_hat against the applied "
              "torque (`oscar.experiments.accuracy`); mean ± std over seeds.", "",
              *accuracy_table(res)]  # fmt: skip
    if figures:
        figs = [
            ("train", "learning_curves_train.png"),
            ("finetune", "learning_curves_finetune.png"),
        ]
        drawn = [(k, p) for k, name in figs if (p := _plot_curves(res, k, root / "figures" / name))]
        pre = _plot_pretrain(res, root / "figures" / "pretrain_model_error.png")
        if drawn or pre:
            lines += ["", "## Learning curves (mean ± std over seeds)", ""]
            lines += [f"![{k}](figures/{p.name})" for k, p in drawn]
            if pre:
                lines.append(f"![pretraining](figures/{pre.name})")
    lines += ["", "## Seconds per iteration, as measured", "", *timing_table(res)]
    failed = [(cid, s) for cid, s in res.states.items() if s.get("status") == "failed"
              and cid not in res.results]  # fmt: skip
    if failed:
        lines += ["", "## Failed cells", ""]
        lines += [f"- `{cid}`: {s.get('error')} (log: `{s.get('log')}`)" for cid, s in failed]
    heads = headlines(res, zero_shot)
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
