"""A grid's status from its files: what is done, running, queued, blocked or failed, the running
cells' iteration and metric, and an ETA; one screen, refreshed in place while a grid runs
(`LiveDisplay`) or printed once for a grid that runs elsewhere or has stopped
(`oscar experiment status DIR`).

Everything is read from the grid directory (`oscar.experiments.scheduler.griddir`): result and
state files, and the `metrics.json` a running run rewrites every iteration. A cell recorded as running on
this host whose process is gone is shown as interrupted (the next run resumes it).

ETA: each unfinished cell's remaining seconds, summed and divided by the workers (the
dependency order is ignored, so it is a lower bound while few cells are ready). A run cell's
seconds are its remaining iterations times the median seconds per iteration, its own once it
runs, else of finished or running cells of the same kind, task and controller (then kind and
task, then kind); an eval or accuracy cell's are the median wall time of finished cells of its
kind. Cells with no such figure yet are counted, not guessed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TextIO

from oscar.experiments.scheduler.cells import Cell
from oscar.experiments.scheduler.griddir import GridDir, open_grid
from oscar.experiments.scheduler.kinds import owns_run, run_size
from oscar.experiments.scheduler.launch import pid_alive
from oscar.experiments.specs import ExperimentSpec
from oscar.tasks.registry import task_metrics

PRETRAIN_METRIC = "model/H_rel_err"
"""The metric a running pretraining cell shows (its product is the model); a task's cells show
its headline metric (`oscar.tasks.task_metrics`), else the mean return."""


@dataclass
class CellStatus:
    """One cell's state, as the files say."""

    cell: Cell
    status: str
    """done, running, interrupted, queued (its dependencies are done), waiting, blocked (a
    dependency failed) or failed."""
    iteration: int | None = None
    """Iterations done (run cells that have started)."""
    iterations: int | None = None
    """Iterations in total (run cells)."""
    metric: tuple[str, float] | None = None
    """The last value of the cell's metric (running run cells)."""
    elapsed_s: float | None = None
    """Seconds since it started (running) or its wall time (done)."""
    remaining_s: float | None = None
    """Estimated seconds to its end (None: no estimate yet)."""
    error: str | None = None
    """A failed cell's error."""
    log: str | None = None
    """Its log, relative to the grid directory."""
    iteration_s: float | None = None
    """Median seconds per iteration it measured (run cells)."""


def _iterations(spec: ExperimentSpec, cell: Cell) -> int | None:
    size = run_size(spec, cell)
    return None if size is None else size.iterations


def _progress(
    grid: GridDir, cell: Cell
) -> tuple[int | None, float | None, tuple[str, float] | None]:
    """(iterations done, median s per iteration, last metric) of a run cell's metrics.json."""
    try:
        records = json.loads((grid.run_dir(cell) / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None, None, None
    if not records:
        return 0, None, None
    its = sorted(r.get("collect_s", 0.0) + r.get("learn_s", 0.0) for r in records)
    headline = task_metrics().get(str(cell.task))
    key = PRETRAIN_METRIC if cell.kind == "pretrain" else headline.record_key if headline else None
    metric = None
    for r in reversed(records):
        for k in (key, "mean_return"):
            if k is not None and k in r:
                metric = (k.split("/")[-1], float(r[k]))
                break
        if metric:
            break
    return int(records[-1]["iteration"]) + 1, its[len(its) // 2], metric


def cell_statuses(spec: ExperimentSpec, cells: Sequence[Cell], grid: GridDir) -> list[CellStatus]:
    """Every cell's status (in the grid's order), with progress and remaining-time estimates."""
    host = socket.gethostname()
    now = time.time()
    out: dict[str, CellStatus] = {}
    for cell in cells:
        result, state = grid.result(cell), grid.state(cell) or {}
        st = CellStatus(cell, "waiting", iterations=_iterations(spec, cell), log=state.get("log"))
        if result is not None:
            st.status = "done"
            st.elapsed_s = result.get("timing", {}).get("wall_s")
            st.iteration_s = result.get("timing", {}).get("iteration_s")
            st.iteration = result.get("iterations")
        elif state.get("status") == "running":
            gone = state.get("host") == host and not pid_alive(int(state.get("pid", 0)))
            st.status = "interrupted" if gone else "running"
            st.elapsed_s = now - float(state.get("started", now))
        elif state.get("status") == "failed":
            st.status, st.error = "failed", state.get("error")
        if st.status != "done":
            deps = [out[d] for d in cell.deps if d in out]
            if st.status == "waiting":
                if any(d.status in ("failed", "blocked") for d in deps):
                    st.status = "blocked"
                elif all(d.status == "done" for d in deps):
                    st.status = "queued"
            if owns_run(cell) and st.status in ("running", "interrupted", "queued", "waiting"):
                st.iteration, st.iteration_s, st.metric = _progress(grid, cell)
        out[cell.id] = st
    _estimate(list(out.values()))
    return list(out.values())


def _median(values: list[float]) -> float | None:
    values = sorted(values)
    return values[len(values) // 2] if values else None


def _estimate(statuses: list[CellStatus]) -> None:
    """Fill `remaining_s` of unfinished cells (see the module docstring)."""
    per_it: dict[tuple, list[float]] = {}
    walls: dict[tuple, list[float]] = {}
    for s in statuses:
        c = s.cell
        if s.iteration_s is not None:
            for key in ((c.kind, c.task, c.variant), (c.kind, c.task), (c.kind,)):
                per_it.setdefault(key, []).append(s.iteration_s)
        if s.status == "done" and not owns_run(c) and s.elapsed_s is not None:
            for key in ((c.kind, c.task), (c.kind,)):
                walls.setdefault(key, []).append(s.elapsed_s)
    for s in statuses:
        c = s.cell
        if s.status in ("done", "failed", "blocked"):
            continue
        if owns_run(c) and s.iterations is not None:
            rate = s.iteration_s
            for key in ((c.kind, c.task, c.variant), (c.kind, c.task), (c.kind,)):
                if rate is None and key in per_it:
                    rate = _median(per_it[key])
            if rate is not None:
                s.remaining_s = rate * max(0, s.iterations - (s.iteration or 0))
        else:
            for key in ((c.kind, c.task), (c.kind,)):
                if s.remaining_s is None and key in walls:
                    wall = _median(walls[key]) or 0.0
                    s.remaining_s = (
                        max(0.0, wall - (s.elapsed_s or 0.0)) if s.status == "running" else wall
                    )


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def summarize(statuses: Sequence[CellStatus]) -> dict[str, int]:
    """Cells by status."""
    counts = {
        k: 0 for k in ("done", "running", "queued", "waiting", "interrupted", "blocked", "failed")
    }
    for s in statuses:
        counts[s.status] += 1
    return counts


def render(
    spec: ExperimentSpec,
    grid: GridDir,
    statuses: Sequence[CellStatus],
    info: dict[str, Any] | None = None,
    height: int | None = None,
) -> str:
    """The status screen as text (at most `height` lines)."""
    info = info or {}
    counts = summarize(statuses)
    workers = max(1, int(info.get("workers") or 1))
    left = [s for s in statuses if s.status not in ("done", "failed", "blocked")]
    known = [s.remaining_s for s in left if s.remaining_s is not None]
    eta = sum(known) / workers if left else 0.0
    unknown = len(left) - len(known)
    if "started" in info:
        elapsed = time.time() - info["started"]
        where = f"{info.get('executor')}, {workers} workers x {info.get('cpus_per_cell')} cores"
    else:
        sessions = _read_sessions(grid)
        elapsed = sum(float(s.get("wall_s", 0.0)) for s in sessions)
        where = f"{len(sessions)} sessions so far"
    lines = [
        f"grid {spec.name} (version {spec.version}) in {grid.root}",
        f"{where}; {_duration(elapsed)} of wall time",
        f"cells {len(statuses)}: {counts['done']} done, {counts['running']} running, "
        f"{counts['queued'] + counts['waiting']} queued, {counts['interrupted']} interrupted, "
        f"{counts['blocked']} blocked, {counts['failed']} failed",
        f"ETA {_duration(eta)}"
        + (f" + {unknown} cells not estimated yet" if unknown and left else "")
        + ("" if left else " (nothing left)"),
    ]
    running = [s for s in statuses if s.status in ("running", "interrupted")]
    if running:
        lines.append("running:")
        for s in running:
            its = f"it {s.iteration or 0}/{s.iterations}" if s.iterations else ""
            metric = f"{s.metric[0]} {s.metric[1]:.4g}" if s.metric else ""
            tag = " INTERRUPTED" if s.status == "interrupted" else ""
            lines.append(
                f"  {s.cell.id:<42} {its:<12} {metric:<28} {_duration(s.elapsed_s):>8}"
                f"  left {_duration(s.remaining_s)}{tag}"
            )
    failed = [s for s in statuses if s.status == "failed"]
    if failed:
        lines.append("failed:")
        for s in failed:
            lines.append(f"  {s.cell.id}: {s.error}  (log: {s.log})")
    events = info.get("events") or []
    if events:
        lines.append("recent:")
        lines += [f"  {e}" for e in events[-5:]]
    if height is not None and len(lines) > height:
        lines = lines[: height - 1] + [f"... {len(lines) - height + 1} more lines"]
    return "\n".join(lines)


def _read_sessions(grid: GridDir) -> list[dict[str, Any]]:
    with contextlib.suppress(Exception):
        return list(grid.read_grid().get("sessions", []))
    return []


def status_text(out: str | os.PathLike) -> str:
    """The status screen of a grid directory (running elsewhere, or stopped)."""
    spec, cells, grid = open_grid(out)
    return render(spec, grid, cell_statuses(spec, cells, grid))


class LiveDisplay:
    """The status screen of a running grid: redrawn in place on a terminal; elsewhere (a log
    file, CI) each event on a line of its own and the counts every `every_s` seconds."""

    def __init__(self, spec: ExperimentSpec, stream: TextIO | None = None, every_s: float = 60.0):
        self.spec = spec
        self.stream = stream or sys.stdout
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._printed = 0
        self._last = 0.0

    def __call__(self, grid: GridDir, cells: list[Cell], info: dict[str, Any]) -> None:
        statuses = cell_statuses(self.spec, cells, grid)
        if self.tty:
            rows = shutil.get_terminal_size((120, 40)).lines
            text = render(self.spec, grid, statuses, info, height=rows - 1)
            self.stream.write("\x1b[H\x1b[J" + text + "\n")
        else:
            events = info.get("events", [])
            for e in events[self._printed :]:
                self.stream.write(e + "\n")
            self._printed = len(events)
            if info.get("final") or time.time() - self._last >= self.every_s:
                self.stream.write(render(self.spec, grid, statuses, info).split("\n", 3)[2] + "\n")
                self._last = time.time()
            if info.get("final"):
                self.stream.write(render(self.spec, grid, statuses, info) + "\n")
        self.stream.flush()
