"""A grid: a spec expanded into cells with dependencies, run on a local pool or on Ray.

Every cell is one command of the `oscar` CLI (`pretrain`, `train`, `finetune`, `eval`) or the
model-accuracy measurement (`oscar.experiments.accuracy`), run in a process of its own with its
own log, its cores and its thread counts. The grid knows nothing of training internals: it
passes the command line, reads the small files the command leaves (`metrics.json`,
`eval.json`, the accuracy JSON) and writes the cell's result file.

The grid directory (`--out`):

    grid.json                      the spec (name, version, every field), the cells and their
                                   dependencies, the sessions that ran it (host, executor, times)
    cells/<cell>/result.json       a finished cell's small result, written atomically: the
                                   report reads only these (commit them, not the runs)
    cells/<cell>/state.json        running / failed (exit code, error, log) / done, host, pid
    cells/<cell>/log.txt           the cell's full output, every attempt appended
    runs/<cell>/                   the run directory of a pretrain, train or finetune cell
                                   (checkpoints, TensorBoard, metrics.json, eval.json)
    report.md, figures/            `oscar experiment report`

Cell ids are paths: `pretrain/s1`, `trace/oscar/s1/train`, `trace/oscar/s1/eval-zero_shot`,
`trace/oscar/s1/accuracy-train`, `trace/oscar/s1/finetune`, `trace/oscar/s1/finetune-eval`.

Running is idempotent. A cell with a result file is skipped; a cell that another grid
(`RunOptions.reuse`) finished with the same command is copied (`oscar.experiments.reuse`). A run cell that was killed is
resumed with `--resume` from its last checkpoint (from scratch if it had none yet); an eval or
accuracy cell is rerun. A finished run cell whose run directory holds no checkpoint (its result
files committed without the runs, its directory deleted) is run again, from its seed, when a
cell still to run reads it (`with_lost_runs`). A cell that fails (non-zero exit) is recorded
with its error and log path, the cells that need it are blocked, and the rest of the grid goes
on; the next run retries it.

Executors, both in dependency order and nothing more:

- `local`: K cells at a time, each in its own process (by default forked from a server that has
  imported the package once, `multiprocessing`'s forkserver; `launcher="exec"` starts a fresh
  interpreter per cell). Each cell holds `cores` of the CPUs (the process's affinity, which
  MuJoCo's thread pool follows) and runs torch on as many threads, so K cells never
  oversubscribe the machine: with C cores, K = C // cpus_per_cell by default, and
  `workers=K` gives each cell max(1, C // K) cores.
- `ray`: each cell is a Ray task with `num_cpus=cpus_per_cell`, its dependencies passed as the
  upstream tasks' results (Ray schedules it once they are done), on an existing cluster
  (`address`) or a local Ray. The grid directory must be on a file system every node sees.

A cell's cores are leased with a lock file per core in the temporary directory, so that cells
of any grid on the same machine (and Ray tasks, which are given a CPU count but no cores) take
disjoint cores while there are enough.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import fnmatch
import importlib
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from oscar.errors import UserError
from oscar.experiments.specs import (
    ExperimentSpec,
    spec_diff,
    spec_from_dict,
    spec_to_dict,
)
from oscar.files import write_json

Kind = Literal["pretrain", "train", "eval", "finetune", "accuracy"]
RUN_KINDS = ("pretrain", "train", "finetune")
"""Kinds whose cell owns a run directory (and resumes from its checkpoints)."""

GRID_FILE, RESULT_FILE, STATE_FILE, LOG_FILE = "grid.json", "result.json", "state.json", "log.txt"
CURVE_POINTS = 300
"""Most records of a run's learning curve a result keeps (evenly spaced, the last included)."""
CLI_ENTRY, ACCURACY_ENTRY = "oscar.cli:main", "oscar.experiments.accuracy:main"


class GridError(UserError):
    """A grid cannot be run or read as asked (the message says why)."""


# -- cells ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One job of a grid."""

    id: str
    """Its id, a relative path (`trace/oscar/s1/train`)."""
    kind: Kind
    """pretrain, train, eval, finetune or accuracy."""
    seed: int
    """The seed of its runs."""
    task: str | None = None
    """Its task (None for pretraining)."""
    variant: str | None = None
    """Its controller variant (None for pretraining)."""
    distribution: str | None = None
    """The distribution evaluated or finetuned on (eval, accuracy, finetune)."""
    deps: tuple[str, ...] = ()
    """Ids of the cells it needs done first."""
    run: str = ""
    """The run directory it makes (pretrain, train, finetune) or reads (eval, accuracy), relative
    to the grid directory."""

    @property
    def owns_run(self) -> bool:
        return self.kind in RUN_KINDS


def expand(spec: ExperimentSpec) -> list[Cell]:
    """The spec's cells, every cell after its dependencies (see the module docstring)."""
    cells: list[Cell] = []
    variants = spec.variants()
    if any(v.pretrained for v in variants.values()):
        for seed in spec.seeds:
            cells.append(Cell(f"pretrain/s{seed}", "pretrain", seed, run=f"runs/pretrain/s{seed}"))
    for task in spec.tasks:
        for seed in spec.seeds:
            for name, v in variants.items():
                base = f"{task}/{name}/s{seed}"
                meta = dict(seed=seed, task=task, variant=name)
                train = Cell(f"{base}/train", "train", deps=(f"pretrain/s{seed}",) if v.pretrained
                             else (), run=f"runs/{base}/train", **meta)  # fmt: skip
                cells.append(train)
                for dist in spec.eval.distributions:
                    cells.append(Cell(f"{base}/eval-{dist}", "eval", distribution=dist,
                                      deps=(train.id,), run=train.run, **meta))  # fmt: skip
                if spec.accuracy is not None and v.model != "none":
                    for dist in spec.accuracy.distributions:
                        cells.append(Cell(f"{base}/accuracy-{dist}", "accuracy", distribution=dist,
                                          deps=(train.id,), run=train.run, **meta))  # fmt: skip
                if spec.finetune is not None:
                    ft = Cell(f"{base}/finetune", "finetune", distribution=spec.finetune.distribution,
                              deps=(train.id,), run=f"runs/{base}/finetune", **meta)  # fmt: skip
                    cells.append(ft)
                    cells.append(Cell(f"{base}/finetune-eval", "eval", distribution=ft.distribution,
                                      deps=(ft.id,), run=ft.run, **meta))  # fmt: skip
    return cells


def select(cells: Sequence[Cell], patterns: Sequence[str]) -> list[Cell]:
    """The cells whose ids match any of the glob patterns, with everything they depend on (in
    the grid's order); all cells if no pattern is given."""
    if not patterns:
        return list(cells)
    by_id = {c.id: c for c in cells}
    wanted = {c.id for c in cells if any(fnmatch.fnmatchcase(c.id, p) for p in patterns)}
    if not wanted:
        raise GridError(
            f"no cell matches {list(patterns)}; cells look like {[c.id for c in cells[:4]]}"
        )
    stack = list(wanted)
    while stack:
        for dep in by_id[stack.pop()].deps:
            if dep not in wanted:
                wanted.add(dep)
                stack.append(dep)
    return [c for c in cells if c.id in wanted]


# -- the grid directory -----------------------------------------------------------------------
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
            cached = (key, _read_json(path))
            self._results[path] = cached
        return cached[1]

    def state(self, cell: Cell | str) -> dict[str, Any] | None:
        return _read_json(self.state_path(cell))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def open_grid(out: str | os.PathLike) -> tuple[ExperimentSpec, list[Cell], GridDir]:
    """The spec, cells and files of an existing grid directory."""
    grid = GridDir(out)
    data = grid.read_grid()
    spec = spec_from_dict(data["spec"])
    return spec, expand(spec), grid


def prepare(spec: ExperimentSpec, out: str | os.PathLike) -> GridDir:
    """Create the grid directory for a spec, or check that an existing one holds the same spec
    (same version, same fields but the description): a grid of another spec or version is
    refused, not mixed."""
    grid = GridDir(out)
    mine = spec_to_dict(spec)
    path = grid.root / GRID_FILE
    if path.is_file():
        theirs = json.loads(path.read_text()).get("spec", {})
        diff = [k for k in spec_diff(theirs, mine) if k != "description"]  # words may change
        if diff:
            raise GridError(f"{grid.root} holds another grid ({theirs.get('name')!r} version "
                            f"{theirs.get('version')}): it differs from {spec.name!r} version "
                            f"{spec.version} in {diff}; use another --out")  # fmt: skip
        return grid
    if grid.root.exists() and any(grid.root.iterdir()):
        raise GridError(f"{grid.root} exists and is not a grid directory; use another --out")
    cells = expand(spec)
    write_json(path, {"spec": mine, "created": _now(), "source": _source_state(),
                      "cells": [dataclasses.asdict(c) for c in cells], "sessions": []})  # fmt: skip
    (grid.root / ".gitignore").write_text("# the runs (checkpoints, TensorBoard) and logs stay "
                                          "local; cells/*/result.json are the record\nruns/\n"
                                          "log.txt\n*.lock\n")  # fmt: skip
    return grid


def _now() -> str:
    return datetime.datetime.now().isoformat(timespec="seconds")


def _source_state() -> dict[str, Any]:
    """The package's git commit and dirty flag (None outside a checkout)."""
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=src, capture_output=True,
                                text=True, timeout=10).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=src, capture_output=True,
                               text=True, timeout=10).stdout.strip()  # fmt: skip
        return {"git_commit": commit or None, "git_dirty": bool(dirty) if commit else None}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}


def machine() -> dict[str, Any]:
    """This machine: host, platform, CPU model and count, memory."""
    info: dict[str, Any] = {"host": socket.gethostname(), "platform": platform.platform(),
                            "python": platform.python_version(), "cpus": os.cpu_count(),
                            "cpus_usable": len(usable_cores())}  # fmt: skip
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    with contextlib.suppress(OSError, ValueError, IndexError):
        mem = Path("/proc/meminfo").read_text().split("\n", 1)[0].split()
        info["memory_gib"] = round(int(mem[1]) / 2**20, 1)
    return info


# -- what a cell runs -------------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    """How a cell's process is started."""

    entry: str
    """`module:function` called with the argument list (`oscar.cli:main` for the CLI)."""
    argv: tuple[str, ...]
    """Its arguments."""
    locks: tuple[str, ...] = ()
    """Files the process holds an exclusive lock on while it runs (two evals of one run
    rewrite the same eval.json)."""

    def shell(self) -> str:
        """The command as a user would type it."""
        head = "oscar" if self.entry == CLI_ENTRY else f"python -m {self.entry.split(':')[0]}"
        return " ".join([head, *self.argv])


def command(cell: Cell, spec: ExperimentSpec, grid: GridDir, threads: int, resume: bool,
            placement: tuple[str, ...] = ()) -> Command:  # fmt: skip
    """The command of a cell (`resume`: continue its run from the last checkpoint; `placement`:
    the `--backend` / `--device` options of the pretrain and train runs, `placement_args`; the
    other cells run where their run's config says)."""
    run = str(grid.run_dir(cell))
    common = ["--preset", spec.preset, "--seed", str(cell.seed), "--run-dir", run,
              "--torch-threads", str(threads), *placement]  # fmt: skip
    if cell.kind == "pretrain":
        assert spec.pretrain is not None
        size = [
            "--num-envs",
            str(spec.pretrain.num_envs),
            "--iterations",
            str(spec.pretrain.iterations),
        ]
        return Command(CLI_ENTRY, ("pretrain", *common, *size, *(["--resume"] if resume else [])))
    if cell.kind == "train":
        assert cell.task is not None and cell.variant is not None
        v = spec.variants()[cell.variant]
        size = spec.train[cell.task]
        args = ["train", "--task", cell.task, "--controller", v.controller, *common,
                "--num-envs", str(size.num_envs), "--iterations", str(size.iterations),
                *v.train_args()]  # fmt: skip
        if v.pretrained:
            args += ["--pretrained", str(grid.root / f"runs/pretrain/s{cell.seed}")]
        return Command(CLI_ENTRY, (*args, *(["--resume"] if resume else [])))
    if cell.kind == "finetune":
        ft = spec.finetune
        assert ft is not None
        if resume:  # a finetune run continues like any run
            return Command(CLI_ENTRY, ("train", "--resume", "--run-dir", run, "--iterations",
                                       str(ft.iterations), "--torch-threads", str(threads)))  # fmt: skip
        source = str(grid.root / cell.run.rsplit("/", 1)[0] / "train")
        return Command(CLI_ENTRY, ("finetune", source, "--distribution", ft.distribution,
                                   "--num-envs", str(ft.num_envs), "--iterations",
                                   str(ft.iterations), "--run-dir", run))  # fmt: skip
    if cell.kind == "eval":
        finetuned = cell.id.endswith("/finetune-eval")
        episodes, envs = ((spec.finetune.episodes, spec.finetune.num_envs)
                          if finetuned and spec.finetune else (spec.eval.episodes, spec.eval.num_envs))  # fmt: skip
        return Command(CLI_ENTRY, ("eval", run, "--distribution", str(cell.distribution),
                                   "--episodes", str(episodes), "--num-envs", str(envs)),
                       locks=(str(Path(run) / ".eval.lock"),))  # fmt: skip
    if cell.kind == "accuracy":
        acc = spec.accuracy
        assert acc is not None
        out = str(grid.cell_dir(cell) / "accuracy.json")
        return Command(ACCURACY_ENTRY, (run, "--distribution", str(cell.distribution), "--steps",
                                        str(acc.steps), "--num-envs", str(acc.num_envs), "--out", out))  # fmt: skip
    raise GridError(f"unknown cell kind {cell.kind!r}")


def has_checkpoint(run_dir: Path) -> bool:
    """Whether a run directory holds a checkpoint (`model_<iteration>.pt`)."""
    return any(p.stem.split("_")[-1].isdigit() for p in run_dir.glob("model_*.pt"))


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
            if dep.owns_run and not has_checkpoint(grid.run_dir(dep)):
                need.add(dep_id)
                stack.append(dep)
    return [c for c in cells if c.id in need]


# -- cores ------------------------------------------------------------------------------------
def usable_cores() -> list[int]:
    """The CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


@contextlib.contextmanager
def lease_cores(n: int) -> Iterator[list[int]]:
    """Hold n of the usable cores while the block runs: free ones first (a lock file per core
    in the temporary directory), topped up with taken ones when fewer are free (then cells
    share cores, which only happens when more cells run than there are cores)."""
    cores = usable_cores()
    n = max(1, min(n, len(cores)))
    lock_dir = (
        Path(tempfile.gettempdir()) / f"oscar-cores-{os.getuid() if hasattr(os, 'getuid') else 0}"
    )
    lock_dir.mkdir(exist_ok=True)
    held: list[tuple[int, Any]] = []
    try:
        for core in cores:
            if len(held) == n:
                break
            f = open(lock_dir / f"core{core}.lock", "w")  # noqa: SIM115
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held.append((core, f))
            except OSError:
                f.close()
        chosen = [c for c, _ in held]
        chosen += [c for c in cores if c not in chosen][: n - len(chosen)]
        yield sorted(chosen)
    finally:
        for _, f in held:
            f.close()


# -- one cell's process -----------------------------------------------------------------------
def _die_with_parent() -> None:
    """Linux: have the kernel send SIGTERM when the parent dies (an exec'd cell's parent is the
    grid process)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def pid_alive(pid: int) -> bool:
    """Whether process `pid` exists on this machine (another user's counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _die_with_grid(grid_pid: int, every_s: float = 1.0) -> None:
    """Terminate this cell (SIGTERM to itself) once the grid process `grid_pid` is gone.

    A forked cell's parent is the fork server, not the grid, and the server outlives a killed
    grid while its children run, so `_die_with_parent` alone would leave the cell running. A
    daemon thread polls the grid's pid instead."""

    def watch() -> None:
        while pid_alive(grid_pid):
            time.sleep(every_s)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="die-with-grid", daemon=True).start()


def cell_main(entry: str, argv: Sequence[str], log: str, cores: Sequence[int], threads: int,
              locks: Sequence[str] = (), grid_pid: int | None = None) -> None:  # fmt: skip
    """The body of a cell's process: pin to `cores`, send all output to `log`, set the thread
    counts, take the locks, then call `entry(argv)`; it ends when the grid process `grid_pid`
    does (a killed grid leaves no orphaned cells behind)."""
    _die_with_parent()
    if grid_pid is not None:
        _die_with_grid(grid_pid)
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(cores))
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(line_buffering=True)  # type: ignore[union-attr]
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)
    held = []  # open until the process ends
    for path in locks:
        f = open(path, "w")  # noqa: SIM115
        fcntl.flock(f, fcntl.LOCK_EX)
        held.append(f)
    module, func = entry.split(":")
    fn = getattr(importlib.import_module(module), func)
    sys.argv = [entry, *argv]
    fn(list(argv))


def _exec_main() -> None:
    """Entry of a cell started with `launcher="exec"`: the arguments of `cell_main` as JSON."""
    kwargs = json.loads(sys.argv[1])
    cell_main(**kwargs)


_FORK_CONTEXT: Any = None
_FORK_LOCK = threading.Lock()


def _fork_context() -> Any:
    """multiprocessing's forkserver, with the CLI imported once in the server."""
    global _FORK_CONTEXT
    with _FORK_LOCK:
        if _FORK_CONTEXT is None:
            import multiprocessing

            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["oscar.cli", "oscar.experiments.accuracy"])
            _FORK_CONTEXT = ctx
        return _FORK_CONTEXT


class _Process:
    """A started cell process (forked or exec'd): wait for it, or stop it."""

    def __init__(self, launcher: str, kwargs: dict[str, Any]):
        self.launcher = launcher
        if launcher == "fork":
            self._proc = _fork_context().Process(target=cell_main, kwargs=kwargs, daemon=False)
            self._proc.start()
            self.pid = self._proc.pid
        elif launcher == "exec":
            code = "from oscar.experiments.grid import _exec_main; _exec_main()"
            with open(kwargs["log"], "a") as log:  # what fails before cell_main redirects
                self._popen = subprocess.Popen([sys.executable, "-c", code, json.dumps(kwargs)],
                                               stdin=subprocess.DEVNULL, stdout=log, stderr=log)  # fmt: skip
            self.pid = self._popen.pid
        else:
            raise GridError(f"unknown launcher {launcher!r}; valid: ['fork', 'exec']")

    def wait(self) -> int:
        if self.launcher == "fork":
            self._proc.join()
            code = self._proc.exitcode
            return 1 if code is None else code
        return self._popen.wait()

    def terminate(self) -> None:
        with contextlib.suppress(OSError, ProcessLookupError, AttributeError):
            if self.launcher == "fork":
                self._proc.terminate()
            else:
                self._popen.terminate()


_RUNNING: dict[str, _Process] = {}
"""The cells this process has running, by id (stopped on an interrupt)."""
_RUNNING_LOCK = threading.Lock()


def stop_running() -> None:
    """Terminate every cell process this process started."""
    with _RUNNING_LOCK:
        procs = list(_RUNNING.values())
    for proc in procs:
        proc.terminate()


# -- running one cell -------------------------------------------------------------------------
def execute(cell: Cell, spec: ExperimentSpec, grid: GridDir, cpus: int,
            launcher: str = "fork", placement: tuple[str, ...] = ()) -> dict[str, Any]:  # fmt: skip
    """Run one cell to its end (resuming a killed run) and record the outcome; returns
    {"id", "status": "done" | "failed", ...}. Never raises for a failing cell."""
    cell_dir = grid.cell_dir(cell)
    cell_dir.mkdir(parents=True, exist_ok=True)
    log = grid.log_path(cell)
    previous = grid.state(cell) or {}
    attempt = int(previous.get("attempt", 0)) + 1
    resume = False
    grid.result_path(cell).unlink(missing_ok=True)  # a lost run made again is not done until it is
    if cell.owns_run:
        run_dir = grid.run_dir(cell)
        if has_checkpoint(run_dir):
            resume = True
        elif run_dir.exists():  # killed before its first checkpoint: start it again
            shutil.rmtree(run_dir)
    with lease_cores(cpus) as cores:
        cmd = command(cell, spec, grid, threads=len(cores), resume=resume, placement=placement)
        started = time.time()
        with open(log, "a") as f:
            f.write(f"\n=== attempt {attempt} on {socket.gethostname()} at {_now()}, cores "
                    f"{cores}{', resuming' if resume else ''}:\n=== {cmd.shell()}\n")  # fmt: skip
        kwargs = dict(entry=cmd.entry, argv=list(cmd.argv), log=str(log), cores=cores,
                      threads=len(cores), locks=list(cmd.locks), grid_pid=os.getpid())  # fmt: skip
        proc = _Process(launcher, kwargs)
        with _RUNNING_LOCK:
            _RUNNING[cell.id] = proc
        state = {"status": "running", "host": socket.gethostname(), "pid": proc.pid,
                 "started": started, "attempt": attempt, "cores": cores, "resumed": resume,
                 "command": cmd.shell(), "log": str(log.relative_to(grid.root))}  # fmt: skip
        write_json(grid.state_path(cell), state)
        try:
            code = proc.wait()
        finally:
            with _RUNNING_LOCK:
                _RUNNING.pop(cell.id, None)
    state["finished"] = time.time()
    wall = state["finished"] - started
    if code == 0:
        try:
            result = collect(cell, grid)
        except Exception as err:  # noqa: BLE001 - a cell's files, not the grid, are broken
            code, error = -1, f"the command succeeded but its results cannot be read: {err}"
        else:
            result.update(cell=cell.id, kind=cell.kind, task=cell.task, variant=cell.variant,
                          seed=cell.seed, distribution=cell.distribution, run=cell.run,
                          command=cmd.shell(), timing={**result.get("timing", {}), "wall_s": wall,
                          "host": state["host"], "cores": len(cores), "finished": _now()})  # fmt: skip
            write_json(grid.result_path(cell), result)
            write_json(grid.state_path(cell), {**state, "status": "done", "wall_s": wall})
            return {"id": cell.id, "status": "done", "wall_s": wall}
    else:
        error = log_error(log, code)
    write_json(grid.state_path(cell), {**state, "status": "failed", "exit_code": code,
                                       "error": error, "wall_s": wall})  # fmt: skip
    return {"id": cell.id, "status": "failed", "error": error, "log": str(log), "wall_s": wall}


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


# -- what a finished cell leaves --------------------------------------------------------------
def collect(cell: Cell, grid: GridDir) -> dict[str, Any]:
    """The small result of a finished cell, from the files its command wrote."""
    run_dir = grid.run_dir(cell)
    if cell.kind in RUN_KINDS:
        records = json.loads((run_dir / "metrics.json").read_text())
        out: dict[str, Any] = {"iterations": len(records), "curve": curve(records),
                               "final": _record(records[-1]) if records else {},
                               "timing": _timing(records)}  # fmt: skip
        versions = _read_json(run_dir / "versions.json")
        if versions is not None:
            out["versions"] = versions
        return out
    if cell.kind == "eval":
        table = json.loads((run_dir / "eval.json").read_text())
        if cell.distribution not in table:
            raise GridError(f"{run_dir / 'eval.json'} has no {cell.distribution!r} entry")
        summary = dict(table[cell.distribution])
        if "checkpoint" in summary:
            summary["checkpoint"] = Path(summary["checkpoint"]).name
        return {"eval": summary}
    if cell.kind == "accuracy":
        return {"accuracy": json.loads((grid.cell_dir(cell) / "accuracy.json").read_text())}
    raise GridError(f"unknown cell kind {cell.kind!r}")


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


# -- running a grid ---------------------------------------------------------------------------
@dataclass
class RunOptions:
    """How `run_grid` runs a grid."""

    executor: Literal["local", "ray"] = "local"
    """local: a pool of processes on this machine; ray: Ray tasks."""
    workers: int | None = None
    """Cells at once (local; for ray, a local Ray's CPUs in cells): cores // cpus_per_cell if
    None."""
    address: str | None = None
    """Ray cluster address ("auto", "ray://host:10001"); None starts a local Ray."""
    only: tuple[str, ...] = ()
    """Glob patterns of cell ids to run (with their dependencies); all if empty."""
    launcher: Literal["fork", "exec"] = "fork"
    """fork: cells forked from a server that imported the package once; exec: a fresh
    interpreter per cell."""
    backend: str | None = None
    """Simulator backend of the pretrain and train cells (`oscar.sim.backend_names()`; their
    finetunes and evaluations follow the run's config); None: the spec preset's default."""
    device: str | None = None
    """Device of those cells ("cpu", "cuda", "cuda:<index>"); None: the backend's default."""
    refresh_s: float = 2.0
    """Seconds between status updates."""
    report: bool = True
    """Write the report when the run ends."""
    gpus_per_cell: float | None = None
    """ray: the GPUs each cell asks Ray for (a fraction packs several cells on one GPU); None:
    1 where `device` names a CUDA device, else 0. Ray then gives the cell its GPU (its
    CUDA_VISIBLE_DEVICES), so `--device cuda` is the cell's own."""
    reuse: tuple[str, ...] = ()
    """Other grid directories whose finished cells with the same command are copied instead of
    run again (`oscar.experiments.reuse`)."""


def placement_args(opts: RunOptions) -> tuple[str, ...]:
    """The `--backend` / `--device` options of `opts` (checked: a GridError names the valid
    backends, or the device a backend cannot use)."""
    from oscar.sim.registry import backend_device, backend_names

    args: tuple[str, ...] = ()
    if opts.backend is not None:
        if opts.backend not in backend_names():
            raise GridError(f"unknown backend {opts.backend!r}; valid: {backend_names()}")
        args += ("--backend", opts.backend)
    if opts.device is not None:
        try:
            backend_device(opts.backend or "cpu", opts.device)
        except (ValueError, RuntimeError) as err:
            raise GridError(f"--device {opts.device!r}: {err}") from None
        args += ("--device", opts.device)
    return args


def gpus_per_cell(opts: RunOptions) -> float:
    """The GPUs a Ray cell asks for (`RunOptions.gpus_per_cell`), checked."""
    if opts.gpus_per_cell is not None:
        if opts.gpus_per_cell < 0:
            raise GridError(f"--gpus-per-cell must be >= 0, got {opts.gpus_per_cell}")
        return float(opts.gpus_per_cell)
    return 1.0 if (opts.device or "").startswith("cuda") else 0.0


def cores_per_cell(spec: ExperimentSpec, workers: int | None) -> tuple[int, int]:
    """(workers, cores per cell) of a local pool on this machine."""
    cores = len(usable_cores())
    if workers is None:
        cpus = min(spec.cpus_per_cell, cores)
        return max(1, cores // cpus), cpus
    if workers < 1:
        raise GridError(f"--workers must be >= 1, got {workers}")
    return workers, max(1, cores // workers)


Display = Callable[[GridDir, list[Cell], dict[str, Any]], None]
"""`display(grid, cells, info)`: shows a running grid's status (`oscar.experiments.status`)."""


def run_grid(
    spec: ExperimentSpec,
    out: str | os.PathLike,
    options: RunOptions | None = None,
    display: Display | None = None,
) -> dict[str, Any]:
    """Run (or continue) a grid; returns {"done", "failed", "blocked", "skipped", "reused"} lists
    of ids ("skipped": done before this call, "reused" among them: taken from `options.reuse`).

    Idempotent (see the module docstring). `display(grid, cells, info)` is called every
    `refresh_s` seconds and at the end (`oscar.experiments.status.LiveDisplay`).

    With the fork launcher, as with any `multiprocessing` start method but fork, a script that
    calls this must guard its own work with `if __name__ == "__main__":` (the cells' processes
    import the main module); the `oscar` command does.
    """
    opts = options or RunOptions()
    if opts.executor not in ("local", "ray"):
        raise GridError(f"unknown executor {opts.executor!r}; valid: ['local', 'ray']")
    if opts.launcher not in ("fork", "exec"):
        raise GridError(f"unknown launcher {opts.launcher!r}; valid: ['fork', 'exec']")
    placement_args(opts)  # a bad backend or device before anything is written
    gpus_per_cell(opts)
    for source in opts.reuse:  # and a --reuse that is not another grid
        if GridDir(source).root == GridDir(out).root:
            raise GridError(f"--reuse {source}: that is the grid being run")
        GridDir(source).read_grid()
    all_cells = expand(spec)
    cells = select(all_cells, opts.only)
    grid = prepare(spec, out)
    with _grid_lock(grid):
        reused: dict[str, str] = {}
        if opts.reuse:
            from oscar.experiments.reuse import reuse_cells

            reused = reuse_cells(cells, spec, grid, opts.reuse, placement_args(opts))
        todo = with_lost_runs(cells, [c for c in cells if grid.result(c) is None], grid)
        skipped = [c.id for c in cells if c not in todo]
        session = {"started": _now(), "executor": opts.executor, "launcher": opts.launcher,
                   "machine": machine(), "only": list(opts.only)}  # fmt: skip
        if opts.reuse:
            session["reuse"] = [str(GridDir(r).root) for r in opts.reuse]
        t0 = time.time()
        workers, cpus = cores_per_cell(spec, opts.workers)
        info = {"spec": spec.name, "executor": opts.executor, "workers": workers,
                "cpus_per_cell": cpus, "started": t0, "events": []}  # fmt: skip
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
            if opts.executor == "local":
                outcome = _run_local(todo, spec, grid, workers, cpus, opts, info, all_cells, tick)
            else:
                outcome = _run_ray(todo, spec, grid, opts, info, all_cells, tick)
        finally:
            _update_session(grid, index, {"finished": _now(), "wall_s": time.time() - t0})
        outcome["skipped"] = skipped
        outcome["reused"] = sorted(reused)
        if display is not None:
            display(grid, all_cells, {**info, "final": True})
    if opts.report and any(grid.result(c) is not None for c in all_cells):
        from oscar.experiments.report import write_report

        write_report(grid.root)
    return outcome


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
            raise GridError(f"{grid.root} is being run by another process ({f.read().strip() or 'unknown'});"
                            " wait for it or stop it") from None  # fmt: skip
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()} since {_now()}")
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


def _lost(grid: GridDir, cid: str, error: str) -> dict[str, Any]:
    """Record a cell that could not be run at all as failed; returns its outcome."""
    state = {**(grid.state(cid) or {}), "status": "failed", "error": error, "finished": time.time()}
    state.setdefault("log", str(grid.log_path(cid).relative_to(grid.root)))
    write_json(grid.state_path(cid), state)
    return {"id": cid, "status": "failed", "error": error, "log": str(grid.log_path(cid))}


def _event(info: dict[str, Any], outcome: dict[str, Any]) -> None:
    if outcome["status"] == "done":
        text = f"done     {outcome['id']} ({outcome['wall_s']:.0f} s)"
    elif outcome["status"] == "blocked":
        text = f"blocked  {outcome['id']} (needs {outcome.get('needs')})"
    else:
        text = f"FAILED   {outcome['id']}: {outcome.get('error')} (log: {outcome.get('log')})"
    info["events"].append(text)


def _run_local(todo: list[Cell], spec: ExperimentSpec, grid: GridDir, workers: int, cpus: int,
               opts: RunOptions, info: dict[str, Any], all_cells: list[Cell],
               display: Display) -> dict[str, Any]:  # fmt: skip
    pending = {c.id: c for c in todo}
    todo_ids = set(pending)
    done: list[str] = []
    failed: list[str] = []
    blocked: list[str] = []
    futures: dict[Future, str] = {}
    bad: set[str] = set()  # failed or blocked
    last = 0.0
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cell") as pool:
        try:
            while pending or futures:
                for cid, cell in list(pending.items()):
                    deps = [d for d in cell.deps if d in todo_ids]
                    failed_deps = [d for d in deps if d in bad]
                    if failed_deps:
                        del pending[cid]
                        bad.add(cid)
                        blocked.append(cid)
                        _event(info, {"id": cid, "status": "blocked", "needs": failed_deps})
                    elif all(d in done for d in deps):
                        del pending[cid]
                        futures[pool.submit(execute, cell, spec, grid, cpus, opts.launcher,
                                            placement_args(opts))] = cid  # fmt: skip
                if not futures:
                    if pending:  # cannot happen for cells in dependency order
                        raise GridError(f"cells wait on each other: {sorted(pending)}")
                    continue
                finished, _ = wait(
                    list(futures), timeout=opts.refresh_s, return_when=FIRST_COMPLETED
                )
                for fut in finished:
                    cid = futures.pop(fut)
                    try:
                        outcome = fut.result()
                    except Exception as err:  # noqa: BLE001 - the grid's own files, not the cell
                        outcome = _lost(grid, cid, f"the grid could not run the cell: {err!r}")
                    (done if outcome["status"] == "done" else failed).append(cid)
                    if outcome["status"] != "done":
                        bad.add(cid)
                    _event(info, outcome)
                if finished or time.time() - last >= opts.refresh_s:
                    display(grid, all_cells, info)
                    last = time.time()
        except BaseException:
            pending.clear()
            for fut in futures:
                fut.cancel()
            stop_running()
            raise
    return {"done": done, "failed": failed, "blocked": blocked}


def _ray_cell(cell: dict[str, Any], spec: dict[str, Any], out: str, cpus: int, launcher: str,
              placement: tuple[str, ...], *deps: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """A cell as a Ray task: run it unless a dependency did not finish."""
    needs = [d["id"] for d in deps if d.get("status") != "done"]
    if needs:
        return {"id": cell["id"], "status": "blocked", "needs": needs}
    c = Cell(**{**cell, "deps": tuple(cell["deps"])})
    return execute(c, spec_from_dict(spec, check=False), GridDir(out), cpus, launcher,
                   tuple(placement))  # fmt: skip


def _run_ray(todo: list[Cell], spec: ExperimentSpec, grid: GridDir, opts: RunOptions,
             info: dict[str, Any], all_cells: list[Cell], display: Display) -> dict[str, Any]:  # fmt: skip
    try:
        import ray
    except ImportError:
        raise GridError("the ray executor needs Ray: pip install 'oscar-mujoco[ray]'") from None
    started_here = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if opts.address:
            kwargs["address"] = opts.address
        else:
            workers, cpus = cores_per_cell(spec, opts.workers)
            kwargs["num_cpus"] = workers * cpus
        ray.init(**kwargs)
        started_here = True
    cpus, gpus = spec.cpus_per_cell, gpus_per_cell(opts)
    resources = ray.cluster_resources()
    if gpus > 0 and resources.get("GPU", 0) < gpus:
        if started_here:
            ray.shutdown()
        raise GridError(f"each cell asks for {gpus:g} GPU but the Ray cluster has "
                        f"{resources.get('GPU', 0):g}; pass --address of a cluster with GPUs, or "
                        "--gpus-per-cell 0")  # fmt: skip
    info.update(workers=int(resources.get("CPU", 0)) // cpus, cpus_per_cell=cpus)
    remote = ray.remote(_ray_cell).options(num_cpus=cpus, num_gpus=gpus, max_retries=0)
    refs: dict[str, Any] = {}
    spec_dict = spec_to_dict(spec)
    for cell in todo:  # in dependency order
        dep_refs = [refs[d] for d in cell.deps if d in refs]
        refs[cell.id] = remote.remote(dataclasses.asdict(cell), spec_dict, str(grid.root), cpus,
                                      opts.launcher, placement_args(opts), *dep_refs)  # fmt: skip
    waiting = {ref: cid for cid, ref in refs.items()}
    out: dict[str, list[str]] = {"done": [], "failed": [], "blocked": []}
    try:
        while waiting:
            ready, _ = ray.wait(list(waiting), num_returns=1, timeout=opts.refresh_s)
            for ref in ready:
                cid = waiting.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - a task that Ray itself lost
                    outcome = _lost(grid, cid, f"the Ray task failed: {err}")
                status = outcome["status"]
                out[status if status in out else "failed"].append(cid)
                _event(info, outcome)
            display(grid, all_cells, info)
    except BaseException:
        for ref in waiting:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    return out
