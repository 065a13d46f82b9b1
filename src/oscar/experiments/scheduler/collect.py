"""What a finished cell leaves: its small result, read from the files its command wrote.

A run cell's result holds its iteration count, learning curve (at most `CURVE_POINTS` records),
last record, timing and package versions (`metrics.json`, `versions.json`); an eval cell's its
distribution's entry of `eval.json`; an accuracy cell's the numbers of its `accuracy.json`.
`oscar.experiments.scheduler.kinds` says which collector reads each kind of cell.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from oscar.experiments.scheduler.cells import Cell, GridError
from oscar.experiments.scheduler.griddir import GridDir, read_json

CURVE_POINTS = 300
"""Most records of a run's learning curve a result keeps (evenly spaced, the last included)."""


def collect_run(cell: Cell, grid: GridDir) -> dict[str, Any]:
    """A pretrain, train or finetune cell's result, from its run's records and versions."""
    run_dir = grid.run_dir(cell)
    records = json.loads((run_dir / "metrics.json").read_text())
    out: dict[str, Any] = {
        "iterations": len(records),
        "curve": curve(records),
        "final": _record(records[-1]) if records else {},
        "timing": _timing(records),
    }
    versions = read_json(run_dir / "versions.json")
    if versions is not None:
        out["versions"] = versions
    return out


def collect_eval(cell: Cell, grid: GridDir) -> dict[str, Any]:
    """An eval cell's result: its distribution's summary in the run's `eval.json`."""
    run_dir = grid.run_dir(cell)
    table = json.loads((run_dir / "eval.json").read_text())
    if cell.distribution not in table:
        raise GridError(f"{run_dir / 'eval.json'} has no {cell.distribution!r} entry")
    summary = dict(table[cell.distribution])
    if "checkpoint" in summary:
        summary["checkpoint"] = Path(summary["checkpoint"]).name
    return {"eval": summary}


def collect_accuracy(cell: Cell, grid: GridDir) -> dict[str, Any]:
    """An accuracy cell's result: the numbers its command wrote into the cell's folder."""
    return {"accuracy": json.loads((grid.cell_dir(cell) / "accuracy.json").read_text())}


def _record(r: dict[str, Any]) -> dict[str, Any]:
    keep = ("iteration", "env_steps", "mean_return")
    return {k: v for k, v in r.items() if k in keep or k.startswith(("Metric/", "model/"))}


def curve(records: Sequence[dict[str, Any]], points: int = CURVE_POINTS) -> list[dict[str, Any]]:
    """A run's learning curve: at most `points` records (evenly spaced, the first and last
    kept), each with the iteration, env steps, mean return, episode metrics and model errors."""
    n = len(records)
    if n <= points:
        idx = range(n)
    else:
        idx = sorted({round(i * (n - 1) / (points - 1)) for i in range(points)})
    return [_record(records[i]) for i in idx]


def _timing(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Median seconds per iteration and env steps per second of a run's records."""
    its = sorted(r.get("collect_s", 0.0) + r.get("learn_s", 0.0) for r in records)
    sps = sorted(r["steps_per_s"] for r in records if "steps_per_s" in r)
    out: dict[str, Any] = {}
    if its:
        out["iteration_s"] = its[len(its) // 2]
    if sps:
        out["steps_per_s"] = sps[len(sps) // 2]
    return out
