"""The CPUs a cell runs on: leased with a lock file per core in the temporary directory, so that
cells of any grid on the same machine (and Ray tasks, which are given a CPU count but no cores)
take disjoint cores while there are enough."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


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
