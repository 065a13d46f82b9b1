"""How a grid is run (`RunOptions`), checked before anything is written, and what the options
mean on this machine: the cells at once and the cores of each, the placement of the runs, the
GPUs a Ray cell asks for."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from oscar.experiments.scheduler.cells import Cell, GridError
from oscar.experiments.scheduler.cores import usable_cores
from oscar.experiments.scheduler.griddir import GridDir
from oscar.experiments.scheduler.launch import LAUNCHERS
from oscar.experiments.specs import ExperimentSpec

EXECUTORS = ("local", "ray")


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
    gpus_per_cell: float | None = None
    """ray: the GPUs each cell asks Ray for (a fraction packs several cells on one GPU); None:
    1 where `device` names a CUDA device, else 0. Ray then gives the cell its GPU (its
    CUDA_VISIBLE_DEVICES), so `--device cuda` is the cell's own."""
    reuse: tuple[str, ...] = ()
    """Other grid directories whose finished cells with the same command are copied instead of
    run again (`oscar.experiments.scheduler.reuse`)."""


def check_options(opts: RunOptions, out: str) -> None:
    """A GridError for the first bad option (executor, launcher, backend, device, GPUs, a
    `--reuse` that is not another grid), before anything is written."""
    if opts.executor not in EXECUTORS:
        raise GridError(f"unknown executor {opts.executor!r}; valid: {list(EXECUTORS)}")
    if opts.launcher not in LAUNCHERS:
        raise GridError(f"unknown launcher {opts.launcher!r}; valid: {list(LAUNCHERS)}")
    placement_args(opts)
    gpus_per_cell(opts)
    for source in opts.reuse:
        if GridDir(source).root == GridDir(out).root:
            raise GridError(f"--reuse {source}: that is the grid being run")
        GridDir(source).read_grid()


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
    """(workers, cores per cell) of a local pool on this machine: with C cores, K = C //
    cpus_per_cell cells at once by default, and `workers=K` gives each max(1, C // K) cores."""
    cores = len(usable_cores())
    if workers is None:
        cpus = min(spec.cpus_per_cell, cores)
        return max(1, cores // cpus), cpus
    if workers < 1:
        raise GridError(f"--workers must be >= 1, got {workers}")
    return workers, max(1, cores // workers)


Display = Callable[[GridDir, list[Cell], dict[str, Any]], None]
"""`display(grid, cells, info)`: shows a running grid's status (`oscar.experiments.scheduler.
status.LiveDisplay`); `info` holds the executor, workers, start time and the events so far."""


@dataclass
class Work:
    """What an executor runs (`local.run_local`, `ray_executor.run_ray`)."""

    todo: list[Cell]
    """The cells to run, every cell after its dependencies."""
    spec: ExperimentSpec
    """The grid's spec."""
    grid: GridDir
    """The grid directory."""
    opts: RunOptions
    """How the grid is run."""
    info: dict[str, Any]
    """What the display shows: the executor, the workers and cores per cell, the start time,
    the events so far (`record_event`)."""
    all_cells: list[Cell]
    """Every cell of the grid (the display shows them all)."""
    display: Display
    """Called with the grid's status every `opts.refresh_s` seconds and when a cell ends."""


def record_event(info: dict[str, Any], outcome: dict[str, Any]) -> None:
    """Add a finished, failed or blocked cell's line to `info["events"]`."""
    if outcome["status"] == "done":
        text = f"done     {outcome['id']} ({outcome['wall_s']:.0f} s)"
    elif outcome["status"] == "blocked":
        text = f"blocked  {outcome['id']} (needs {outcome.get('needs')})"
    else:
        text = f"FAILED   {outcome['id']}: {outcome.get('error')} (log: {outcome.get('log')})"
    info["events"].append(text)
