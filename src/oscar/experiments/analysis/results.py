"""A grid's results as the analysis reads them: its spec, cells and the small result files of
the cells that are done (nothing else: no run directory, no checkpoint)."""

from __future__ import annotations

import os
from collections.abc import Mapping

from oscar.experiments.analysis.convergence import Convergence, convergence
from oscar.experiments.analysis.episodes import Episodes, episodes_of
from oscar.experiments.analysis.stats import Curve, Stat, mean_curve, steps_to_fraction
from oscar.experiments.scheduler.cells import Cell
from oscar.experiments.scheduler.griddir import open_grid
from oscar.experiments.specs import ExperimentSpec
from oscar.experiments.variants import VARIANTS
from oscar.tasks.registry import task_metric

PHASES = {
    "train": "the train distribution",
    "zero_shot": "the zero-shot distribution",
    "finetune_start": "the finetune distribution, before finetuning",
    "finetune": "the finetune distribution, after finetuning",
}
"""The evaluation phases a grid's tables show: the train and zero-shot distributions of the
trained runs, the finetune distribution of the trained runs (where the spec evaluates them
there: what finetuning starts from) and of the finetuned runs."""
PHASE_CELLS = {"finetune_start": "eval-finetune", "finetune": "finetune-eval"}
"""Phase -> the name of its evaluation cells, where it is not `eval-<phase>`."""


def spec_phases(spec: ExperimentSpec, first: tuple[str, ...] = ("zero_shot", "train")) -> list[str]:
    """The phases (`PHASES`) a grid's tables show, in order: the trained runs' distributions of
    `first` that the spec evaluates, the finetune distribution before finetuning (where the
    spec evaluates the trained runs there) and after (where it finetunes)."""
    phases = [p for p in first if p in spec.eval.distributions]
    if "finetune" in spec.eval.distributions:
        phases.append("finetune_start")
    return phases + (["finetune"] if spec.finetune is not None else [])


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
        """The finished evaluation cells of a phase (`PHASES`), by seed."""
        name = PHASE_CELLS.get(phase, f"eval-{phase}")
        out = []
        for seed in self.spec.seeds:
            c = self.cell(task, variant, seed, name)
            if c is not None and c.id in self.results:
                out.append((c, self.results[c.id]))
        return out

    def metric(self, task: str, variant: str, phase: str) -> tuple[Stat | None, list[str]]:
        """The task metric of a phase over seeds, and the run directories it came from."""
        m = task_metric(task)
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

    def episodes(self, task: str, variant: str, phase: str) -> list[Episodes]:
        """The episodes of a phase's evaluations that recorded them, by seed (the task metric
        in the tables' unit; `oscar.experiments.analysis.episodes`)."""
        m = task_metric(task)
        out = []
        for c, r in self.phase_cells(task, variant, phase):
            e = episodes_of(r.get("eval", {}), m.key, m.scale, c.seed)
            if e is not None:
                out.append(e)
        return out

    def convergence(self, task: str, variant: str, seed: int, kind: str) -> Convergence | None:
        """A done train or finetune cell's convergence flag (`oscar.experiments.analysis.
        convergence`); None where the cell is not done."""
        c = self.cell(task, variant, seed, kind)
        r = self.results.get(c.id) if c is not None else None
        if r is None:
            return None
        m = task_metric(task)
        return convergence(r, m.record_key, m.scale)

    def curve(self, task: str, variant: str, kind: str, key: str) -> Curve:
        """Mean +- std over seeds of a record key of the train or finetune runs (x: env steps;
        the task metric in the tables' unit)."""
        m = task_metric(task)
        scale = m.scale if key == m.record_key else 1.0
        curves = []
        for seed in self.spec.seeds:
            c = self.cell(task, variant, seed, kind)
            r = self.results.get(c.id) if c is not None else None
            if r is None:
                continue
            pts = [(p["env_steps"], p[key]) for p in r.get("curve", []) if key in p]
            if pts:
                x, y = zip(*pts, strict=True)
                curves.append((x, [scale * v for v in y]))
        return mean_curve(curves)

    def finetune_steps_to_90(self, task: str, variant: str) -> float | None:
        """Env steps the finetuning needed to reach 90 % of its final level (the mean curve over
        seeds of the task metric)."""
        m = task_metric(task)
        x, y, _ = self.curve(task, variant, "finetune", m.record_key)
        if not len(x):
            return None
        return steps_to_fraction(x, y, m.higher_is_better)

    def wall_minutes(self) -> float:
        """Wall time of the sessions that ran the grid (the cells' span if none recorded)."""
        sessions = self.data.get("sessions", [])
        if sessions:
            return sum(float(s.get("wall_s", 0.0)) for s in sessions) / 60.0
        walls = [r.get("timing", {}).get("wall_s", 0.0) for r in self.results.values()]
        return sum(walls) / 60.0


def variant_label(variant: str) -> str:
    """A variant's row name in the tables (the paper's where it has one)."""
    return VARIANTS[variant].label if variant in VARIANTS else variant
