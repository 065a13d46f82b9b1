"""Table I across grids: one column per task, each read from the grid that ran that task.

The `-cpu` specs run one task each (trace-cpu, pour-cpu, push-cpu), so each report has one
column of the paper's Table I. `oscar experiment summary --grids A B C [--out FILE]` puts them
side by side: a row per controller of the grids that give a column (the paper's order, then the
others; "–" where a grid did not run a controller), the zero-shot and the train distribution,
the paper's numbers beside ours, the best in bold and the "Δ over the best baseline" row, as
`oscar.experiments.analysis.tables.table_i` computes them for one grid. A task run by several
grids takes each controller's row from the first comparison grid given that ran it (an ablation
grid only where no comparison grid has the task): a second grid adds the rows the first lacks
(extra rows of the same task, such as exact-gravity baselines run later), never replaces one.

It ends with `T_oscar_vs_best_baseline_zero_shot = value` per task (below 1: OSCAR is better).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from oscar.experiments.analysis.paper import TABLE_I_ROWS
from oscar.experiments.analysis.results import Results
from oscar.experiments.analysis.stats import reference_ratio
from oscar.experiments.analysis.tables import row_grid, table_i
from oscar.experiments.scheduler.cells import GridError
from oscar.tasks.registry import task_metric


def columns(grids: Sequence[Results]) -> dict[str, list[Results]]:
    """Task -> the grids its column is read from, in order (module docstring)."""
    out: dict[str, list[Results]] = {}
    for res in grids:
        if res.spec.layout == "comparison":
            for t in res.spec.tasks:
                out.setdefault(t, []).append(res)
    for res in grids:
        if res.spec.layout == "ablation":
            for t in res.spec.tasks:
                if t not in out:
                    out[t] = [res]
    return out


def summary(dirs: Sequence[str | os.PathLike]) -> tuple[str, dict[str, Any]]:
    """The markdown of the combined tables and the headline figures."""
    if not dirs:
        raise GridError("summary needs at least one grid directory (--grids DIR ...)")
    grids = [Results(d) for d in dirs]
    cols = columns(grids)
    reference = grids[0].spec.reference
    seen = [v for col in cols.values() for res in col for v in res.spec.controllers]
    controllers = [v for v in TABLE_I_ROWS if v in seen]
    controllers += [v for v in dict.fromkeys(seen) if v not in controllers]
    lines = [
        "# Table I across grids",
        "",
        "Each task's column comes from the grids listed for it, each row from the first of "
        "them that ran its controller (mean ± std over that grid's seeds, the seed count where "
        "fewer are done); the paper's numbers are its Table I (zero-shot).",
        "",
    ]
    for t, col in cols.items():
        for i, res in enumerate(col):
            what = t
            if i:  # a later grid: the rows it gives
                rows = [v for v in controllers if row_grid(col, v) is res]
                what += f", the rows {', '.join(rows)}" if rows else ", no rows (listed before)"
            lines.append(
                f"- {what}: `{os.path.relpath(res.grid.root)}` ({res.spec.name}, version "
                f"{res.spec.version}, {len(res.results)} of {len(res.cells)} cells done)"
            )
    heads: dict[str, Any] = {}
    for phase, title in (("zero_shot", "zero-shot"), ("train", "the train distribution")):
        table, stats = table_i(cols, controllers, reference, phase)
        lines += ["", f"## {title}", "", *table]
        if phase == "zero_shot":
            for t, by in stats.items():
                ratio = reference_ratio(by, reference, task_metric(t).higher_is_better)
                heads[f"{t}_{reference}_vs_best_baseline_zero_shot"] = round(ratio, 3)
    lines += ["", "```", *[f"{k} = {v}" for k, v in heads.items()], "```", ""]
    return "\n".join(lines), heads
