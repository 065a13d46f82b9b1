"""Running one cell to its end: its cores leased, its process launched, its outcome recorded.

A run cell with a checkpoint is resumed (`--resume`); one killed before its first checkpoint is
started again from scratch; an eval or accuracy cell is rerun. A cell that fails (non-zero
exit) is recorded with its error (`log_error`) and log path; `execute` never raises for it.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from oscar.experiments.scheduler.cells import Cell
from oscar.experiments.scheduler.cores import lease_cores
from oscar.experiments.scheduler.griddir import GridDir, has_checkpoint, now
from oscar.experiments.scheduler.kinds import collect, command, owns_run
from oscar.experiments.scheduler.launch import CellProcess
from oscar.experiments.specs import ExperimentSpec
from oscar.files import write_json

RECORDED = ("kind", "task", "variant", "seed", "distribution", "run")
"""The cell's fields its result records (with its id as "cell", its command and timing)."""


def execute(
    cell: Cell,
    spec: ExperimentSpec,
    grid: GridDir,
    cpus: int,
    launcher: str = "fork",
    placement: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Run one cell to its end (resuming a killed run) and record the outcome; returns
    {"id", "status": "done" | "failed", ...}. Never raises for a failing cell."""
    cell_dir = grid.cell_dir(cell)
    cell_dir.mkdir(parents=True, exist_ok=True)
    log = grid.log_path(cell)
    previous = grid.state(cell) or {}
    attempt = int(previous.get("attempt", 0)) + 1
    resume = False
    grid.result_path(cell).unlink(missing_ok=True)  # a lost run made again is not done until it is
    if owns_run(cell):
        run_dir = grid.run_dir(cell)
        if has_checkpoint(run_dir):
            resume = True
        elif run_dir.exists():  # killed before its first checkpoint: start it again
            shutil.rmtree(run_dir)
    with lease_cores(cpus) as cores:
        cmd = command(cell, spec, grid, threads=len(cores), resume=resume, placement=placement)
        started = time.time()
        with open(log, "a") as f:
            f.write(
                f"\n=== attempt {attempt} on {socket.gethostname()} at {now()}, cores "
                f"{cores}{', resuming' if resume else ''}:\n=== {cmd.shell()}\n"
            )
        kwargs = dict(
            entry=cmd.entry,
            argv=list(cmd.argv),
            log=str(log),
            cores=cores,
            threads=len(cores),
            locks=list(cmd.locks),
            grid_pid=os.getpid(),
        )
        proc = CellProcess(launcher, kwargs)
        state = {
            "status": "running",
            "host": socket.gethostname(),
            "pid": proc.pid,
            "started": started,
            "attempt": attempt,
            "cores": cores,
            "resumed": resume,
            "command": cmd.shell(),
            "log": str(log.relative_to(grid.root)),
        }
        write_json(grid.state_path(cell), state)
        code = proc.wait()
    state["finished"] = time.time()
    wall = state["finished"] - started
    if code == 0:
        try:
            result = collect(cell, grid)
        except Exception as err:  # noqa: BLE001 - a cell's files, not the grid, are broken
            code, error = -1, f"the command succeeded but its results cannot be read: {err}"
        else:
            timing = {"wall_s": wall, "host": state["host"], "cores": len(cores), "finished": now()}
            result.update(
                cell=cell.id,
                **{k: getattr(cell, k) for k in RECORDED},
                command=cmd.shell(),
                timing={**result.get("timing", {}), **timing},
            )
            write_json(grid.result_path(cell), result)
            write_json(grid.state_path(cell), {**state, "status": "done", "wall_s": wall})
            return {"id": cell.id, "status": "done", "wall_s": wall}
    else:
        error = log_error(log, code)
    write_json(
        grid.state_path(cell),
        {**state, "status": "failed", "exit_code": code, "error": error, "wall_s": wall},
    )
    return {"id": cell.id, "status": "failed", "error": error, "log": str(log), "wall_s": wall}


def lost(grid: GridDir, cid: str, error: str) -> dict[str, Any]:
    """Record a cell that could not be run at all as failed; returns its outcome."""
    state = {**(grid.state(cid) or {}), "status": "failed", "error": error, "finished": time.time()}
    state.setdefault("log", str(grid.log_path(cid).relative_to(grid.root)))
    write_json(grid.state_path(cid), state)
    return {"id": cid, "status": "failed", "error": error, "log": str(grid.log_path(cid))}


def log_error(log: Path, code: int) -> str:
    """The error a failed cell's log ends with: the CLI's one-line error, else the exception
    line of the last traceback, else the last line; with the exit code."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    attempt = max((i for i, ln in enumerate(lines) if ln.startswith("=== attempt")), default=-1)
    lines = lines[attempt + 1 :]
    what = "killed" if code < 0 else f"exit code {code}"
    for ln in reversed(lines):
        if ln.startswith("oscar: error:"):
            return f"{ln} ({what})"
    for ln in reversed(lines):
        head = ln.split(":", 1)[0]
        if head.endswith(("Error", "Exception", "Interrupt")) and " " not in head:
            return f"{ln} ({what})"
    return f"{lines[-1] if lines else 'no output'} ({what})"
