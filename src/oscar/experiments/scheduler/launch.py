"""A cell's process: started forked from a server that imported the package once
(`multiprocessing`'s forkserver, `launcher="fork"`) or as a fresh interpreter (`"exec"`); pinned
to its cores, its output in its log, its thread counts set, ending with the grid process.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from oscar.experiments.scheduler.cells import GridError

LAUNCHERS = ("fork", "exec")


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


def cell_main(
    entry: str,
    argv: Sequence[str],
    log: str,
    cores: Sequence[int],
    threads: int,
    locks: Sequence[str] = (),
    grid_pid: int | None = None,
) -> None:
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


def exec_main() -> None:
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


class CellProcess:
    """A started cell process (forked or exec'd): wait for it, or stop it."""

    def __init__(self, launcher: str, kwargs: dict[str, Any]):
        """`kwargs`: the arguments of `cell_main`."""
        self.launcher = launcher
        if launcher == "fork":
            self._proc = _fork_context().Process(target=cell_main, kwargs=kwargs, daemon=False)
            self._proc.start()
            self.pid = self._proc.pid
        elif launcher == "exec":
            code = f"from {__name__} import exec_main; exec_main()"
            with open(kwargs["log"], "a") as log:  # what fails before cell_main redirects
                self._popen = subprocess.Popen(
                    [sys.executable, "-c", code, json.dumps(kwargs)],
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=log,
                )
            self.pid = self._popen.pid
        else:
            raise GridError(f"unknown launcher {launcher!r}; valid: {list(LAUNCHERS)}")
        with _RUNNING_LOCK:
            _RUNNING.add(self)

    def wait(self) -> int:
        """Wait for the process to end; its exit code (negative: killed by that signal)."""
        try:
            if self.launcher == "fork":
                self._proc.join()
                code = self._proc.exitcode
                return 1 if code is None else code
            return self._popen.wait()
        finally:
            with _RUNNING_LOCK:
                _RUNNING.discard(self)

    def terminate(self) -> None:
        with contextlib.suppress(OSError, ProcessLookupError, AttributeError):
            if self.launcher == "fork":
                self._proc.terminate()
            else:
                self._popen.terminate()


_RUNNING: set[CellProcess] = set()
"""The cell processes this process has running (stopped on an interrupt)."""
_RUNNING_LOCK = threading.Lock()


def stop_running() -> None:
    """Terminate every cell process this process started."""
    with _RUNNING_LOCK:
        procs = list(_RUNNING)
    for proc in procs:
        proc.terminate()
