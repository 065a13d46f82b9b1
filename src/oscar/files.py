"""Writing result files so that a crash never leaves a truncated one.

`atomic_write(path, write)` has `write` fill a temporary file beside `path` and then renames it
over `path` (`os.replace`, atomic on one file system): a reader sees the old file or the new
one, never a part. `write_json` does that for JSON (indented, non-JSON values as `str`).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> None:
    """Write through `write(tmp_path)` to a temporary file beside `path`, then rename it over
    `path` (its folder is created if missing; the temporary file is removed on failure)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """`data` as indented JSON at `path`, atomically (values JSON cannot hold as `str`)."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=str)

    atomic_write(path, write)


__all__ = ["atomic_write", "write_json"]
