"""The grid directory (`--out`): its files, how it is created, and how an existing one is opened.

grid.json                      the spec (name, version, every field), the cells and their
                               dependencies, the sessions that ran it (host, executor, times)
cells/<cell>/result.json       a finished cell's small result, written atomically: the
                               report reads only these (commit them, not the runs)
cells/<cell>/state.json        running / failed (exit code, error, log) / done, host, pid
cells/<cell>/log.txt           the cell's full output, every attempt appended
runs/<cell>/                   the run directory of a pretrain, train or finetune cell
                               (checkpoints, TensorBoard, metrics.json, eval.json)
report.md, figures/            `oscar experiment report` (`oscar.experiments.analysis`)
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import platform
import socket
import subprocess
from pathlib import Path
from typing import Any

from oscar.experiments.scheduler.cells import Cell, GridError, expand
from oscar.experiments.scheduler.cores import usable_cores
from oscar.experiments.specs import ExperimentSpec, spec_diff, spec_from_dict, spec_to_dict
from oscar.files import write_json

GRID_FILE, RESULT_FILE, STATE_FILE, LOG_FILE = "grid.json", "result.json", "state.json", "log.txt"


class GridDir:
    """The files of a grid directory (see the module docstring)."""

    def __init__(self, out: str | os.PathLike):
        self.root = Path(out).resolve()
        self._results: dict[Path, tuple[tuple[int, int], Any]] = {}

    def cell_dir(self, cell: Cell | str) -> Path:
        return self.root / "cells" / (cell if isinstance(cell, str) else cell.id)

    def result_path(self, cell: Cell | str) -> Path:
        return self.cell_dir(cell) / RESULT_FILE

    def state_path(self, cell: Cell | str) -> Path:
        return self.cell_dir(cell) / STATE_FILE

    def log_path(self, cell: Cell | str) -> Path:
        return self.cell_dir(cell) / LOG_FILE

    def run_dir(self, cell: Cell) -> Path:
        return self.root / cell.run

    def read_grid(self) -> dict[str, Any]:
        path = self.root / GRID_FILE
        if not path.is_file():
            raise GridError(f"{self.root} is not a grid directory: it has no {GRID_FILE}")
        return json.loads(path.read_text())

    def result(self, cell: Cell | str) -> dict[str, Any] | None:
        """A cell's result (None until it is done); read again only when the file changes."""
        path = self.result_path(cell)
        try:
            st = path.stat()
        except FileNotFoundError:
            return None
        key = (st.st_mtime_ns, st.st_size)
        cached = self._results.get(path)
        if cached is None or cached[0] != key:
            cached = (key, read_json(path))
            self._results[path] = cached
        return cached[1]

    def state(self, cell: Cell | str) -> dict[str, Any] | None:
        return read_json(self.state_path(cell))


def read_json(path: Path) -> Any:
    """A JSON file's contents, None where it is missing or not (yet) valid JSON."""
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def has_checkpoint(run_dir: Path) -> bool:
    """Whether a run directory holds a checkpoint (`model_<iteration>.pt`)."""
    return any(p.stem.split("_")[-1].isdigit() for p in run_dir.glob("model_*.pt"))


def open_grid(out: str | os.PathLike) -> tuple[ExperimentSpec, list[Cell], GridDir]:
    """The spec, cells and files of an existing grid directory."""
    grid = GridDir(out)
    data = grid.read_grid()
    spec = spec_from_dict(data["spec"], saved=True)
    return spec, expand(spec), grid


def prepare(spec: ExperimentSpec, out: str | os.PathLike) -> GridDir:
    """Create the grid directory for a spec, or check that an existing one holds the same spec
    (same version, same fields but the description): a grid of another spec or version is
    refused, not mixed."""
    grid = GridDir(out)
    mine = spec_to_dict(spec)
    path = grid.root / GRID_FILE
    if path.is_file():
        saved = json.loads(path.read_text()).get("spec", {})
        # its fields as this version reads them: a field added since takes its legacy value
        theirs = spec_to_dict(spec_from_dict(saved, check=False, saved=True))
        diff = [k for k in spec_diff(theirs, mine) if k != "description"]  # words may change
        if diff:
            raise GridError(
                f"{grid.root} holds another grid ({theirs.get('name')!r} version "
                f"{theirs.get('version')}): it differs from {spec.name!r} version "
                f"{spec.version} in {diff}; use another --out"
            )
        return grid
    if grid.root.exists() and any(grid.root.iterdir()):
        raise GridError(f"{grid.root} exists and is not a grid directory; use another --out")
    cells = expand(spec)
    write_json(
        path,
        {
            "spec": mine,
            "created": now(),
            "source": _source_state(),
            "cells": [dataclasses.asdict(c) for c in cells],
            "sessions": [],
        },
    )
    (grid.root / ".gitignore").write_text(
        "# the runs (checkpoints, TensorBoard) and logs stay "
        "local; cells/*/result.json are the record\nruns/\n"
        "log.txt\n*.lock\n"
    )
    return grid


def now() -> str:
    """The local time, to the second (ISO 8601)."""
    return datetime.datetime.now().isoformat(timespec="seconds")


def _source_state() -> dict[str, Any]:
    """The package's git commit and dirty flag (None outside a checkout)."""
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=src, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        return {"git_commit": commit or None, "git_dirty": bool(dirty) if commit else None}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}


def machine() -> dict[str, Any]:
    """This machine: host, platform, CPU model and count, memory."""
    info: dict[str, Any] = {
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "cpus_usable": len(usable_cores()),
    }
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    with contextlib.suppress(OSError, ValueError, IndexError):
        mem = Path("/proc/meminfo").read_text().split("\n", 1)[0].split()
        info["memory_gib"] = round(int(mem[1]) / 2**20, 1)
    return info
