"""Running a grid: a spec's cells (`cells`) in dependency order on an executor (`local`, a pool
of processes on this machine, or `ray_executor`), each in a process of its own with its own
log, its cores and its thread counts (`execute`, `launch`), its result in the grid directory
(`griddir`).

Running is idempotent. A cell with a result file is skipped; a cell that another grid
(`RunOptions.reuse`) finished with the same command is copied (`reuse`). A run cell that was
killed is resumed with `--resume` from its last checkpoint (from scratch if it had none yet); an
eval or accuracy cell is rerun. A finished run cell whose run directory holds no checkpoint (its
result files committed without the runs, its directory deleted) is run again, from its seed,
when a cell still to run reads it (`with_lost_runs`). A cell that fails (non-zero exit) is
recorded with its error and log path, the cells that need it are blocked, and the rest of the
grid goes on; the next run retries it.

The scheduler knows nothing of what is made of the results: `run_grid` calls its `on_finish`
with the grid directory when it ends (`oscar experiment run` writes the report there,
`oscar.experiments.analysis.report.write_report`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from oscar.experiments.scheduler.cells import Cell, GridError, expand, select
from oscar.experiments.scheduler.griddir import (
    GRID_FILE,
    GridDir,
    has_checkpoint,
    machine,
    now,
    prepare,
)
from oscar.experiments.scheduler.kinds import owns_run
from oscar.experiments.scheduler.local import run_local
from oscar.experiments.scheduler.options import (
    Display,
    RunOptions,
    Work,
    check_options,
    cores_per_cell,
    placement_args,
)
from oscar.experiments.scheduler.ray_executor import run_ray
from oscar.experiments.scheduler.reuse import reuse_cells
from oscar.experiments.specs import ExperimentSpec
from oscar.files import write_json

OnFinish = Callable[[Path], Any]
"""`on_finish(grid_root)`: called when a run of the grid ends with any cell done."""


def run_grid(
    spec: ExperimentSpec,
    out: str | os.PathLike,
    options: RunOptions | None = None,
    display: Display | None = None,
    on_finish: OnFinish | None = None,
) -> dict[str, Any]:
    """Run (or continue) a grid; returns {"done", "failed", "blocked", "skipped", "reused"} lists
    of ids ("skipped": done before this call, "reused" among them: taken from `options.reuse`).

    Idempotent (see the module docstring). `display(grid, cells, info)` is called every
    `refresh_s` seconds and at the end (`oscar.experiments.scheduler.status.LiveDisplay`);
    `on_finish(grid directory)` once the run has ended, if any cell of the grid is done.

    With the fork launcher, as with any `multiprocessing` start method but fork, a script that
    calls this must guard its own work with `if __name__ == "__main__":` (the cells' processes
    import the main module); the `oscar` command does.
    """
    opts = options or RunOptions()
    check_options(opts, str(out))  # before anything is written
    all_cells = expand(spec)
    cells = select(all_cells, opts.only)
    grid = prepare(spec, out)
    with _grid_lock(grid):
        reused: dict[str, str] = {}
        if opts.reuse:
            reused = reuse_cells(cells, spec, grid, opts.reuse, placement_args(opts))
        todo = with_lost_runs(cells, [c for c in cells if grid.result(c) is None], grid)
        skipped = [c.id for c in cells if c not in todo]
        session = {
            "started": now(),
            "executor": opts.executor,
            "launcher": opts.launcher,
            "machine": machine(),
            "only": list(opts.only),
        }
        if opts.reuse:
            session["reuse"] = [str(GridDir(r).root) for r in opts.reuse]
        t0 = time.time()
        workers, cpus = cores_per_cell(spec, opts.workers)
        info = {
            "spec": spec.name,
            "executor": opts.executor,
            "workers": workers,
            "cpus_per_cell": cpus,
            "started": t0,
            "events": [],
        }
        session.update(workers=workers, cpus_per_cell=cpus, wall_s=0.0)
        index = _append_session(grid, session)
        saved = [t0]

        def tick(grid: GridDir, cells: list[Cell], info: dict[str, Any]) -> None:
            """Keep the session's wall time current (a killed run still counts), then show."""
            if time.time() - saved[0] >= 30.0:
                _update_session(grid, index, {"wall_s": time.time() - t0})
                saved[0] = time.time()
            if display is not None:
                display(grid, cells, info)

        try:
            work = Work(todo, spec, grid, opts, info, all_cells, tick)
            if opts.executor == "local":
                outcome = run_local(work, workers, cpus)
            else:
                outcome = run_ray(work)
        finally:
            _update_session(grid, index, {"finished": now(), "wall_s": time.time() - t0})
        outcome["skipped"] = skipped
        outcome["reused"] = sorted(reused)
        if display is not None:
            display(grid, all_cells, {**info, "final": True})
    if on_finish is not None and any(grid.result(c) is not None for c in all_cells):
        on_finish(grid.root)
    return outcome


def with_lost_runs(cells: Sequence[Cell], todo: Sequence[Cell], grid: GridDir) -> list[Cell]:
    """`todo` and every finished run cell that a cell in it needs, directly or through other
    such cells, whose run directory holds no checkpoint; in the grid's order.

    A dependency counts as finished by its result file, but the cells after it read its run
    directory (a train cell reads its pretraining's model, an eval its train run's checkpoint),
    which a clone of committed results does not have. The run is made again from its command
    and seed; its new result replaces the old one when it finishes."""
    by_id = {c.id: c for c in cells}
    need = {c.id for c in todo}
    stack = list(todo)
    while stack:
        for dep_id in stack.pop().deps:
            dep = by_id.get(dep_id)
            if dep is None or dep_id in need:
                continue
            if owns_run(dep) and not has_checkpoint(grid.run_dir(dep)):
                need.add(dep_id)
                stack.append(dep)
    return [c for c in cells if c.id in need]


@contextlib.contextmanager
def _grid_lock(grid: GridDir) -> Iterator[None]:
    """Only one process runs a grid directory at a time."""
    path = grid.root / ".grid.lock"
    f = open(path, "a+")  # noqa: SIM115
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            raise GridError(
                f"{grid.root} is being run by another process ({f.read().strip() or 'unknown'});"
                " wait for it or stop it"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()} since {now()}")
        f.flush()
        yield
    finally:
        f.close()


def _append_session(grid: GridDir, session: dict[str, Any]) -> int:
    """Record a session in grid.json; returns its index."""
    data = grid.read_grid()
    data.setdefault("sessions", []).append(session)
    write_json(grid.root / GRID_FILE, data)
    return len(data["sessions"]) - 1


def _update_session(grid: GridDir, index: int, changes: dict[str, Any]) -> None:
    data = grid.read_grid()
    data["sessions"][index].update(changes)
    write_json(grid.root / GRID_FILE, data)
