"""Files that a crash never leaves half-written, and paths checked before any work starts.

`atomic_write(path, write)` has `write` fill a temporary file beside `path`, flushes it to the
disk and renames it over `path` (`os.replace`, atomic on one file system): a reader sees the
old file or the new one, never a part, also after a power loss. The temporary file is named
`.<name>.<pid>-<8 hex>.tmp[<suffix>]`, so that one left by a process that was killed while
writing is recognized and removed (`remove_temporaries`). Files are created with the mode the
umask gives (as any other program's, and as TensorBoard's event files), not 0600.
`write_json` / `read_json` do that for JSON; `read_json` names the file that does not parse.

`check_dir_path` and `check_file_path` tell, without creating anything, whether a directory or
a file can be written at a path (a `UserError` naming the option and the reason if not).
"""

from __future__ import annotations

import json
import os
import re
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

from oscar.errors import UserError

TEMP_PATTERN = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-[0-9a-f]{8}\.tmp(\.\w+)?$")
"""The name of `atomic_write`'s temporary file: `.<name>.<pid>-<8 hex>.tmp[<suffix>]`."""


def atomic_write(path: str | os.PathLike, write: Callable[[str], None], suffix: str = "") -> None:
    """Write through `write(tmp_path)` to a temporary file beside `path`, flush it to the disk,
    then rename it over `path` (its folder is created if missing; the temporary file is removed
    on failure). `suffix` ends the temporary file's name (for writers that choose the format
    by the extension, e.g. ".mp4")."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{suffix}"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # mode: 0666 & ~umask
    try:
        write(str(tmp))
        _fsync(tmp)
        os.replace(tmp, path)
        _fsync(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def _fsync(path: Path) -> None:
    """Flush a file's (or a directory's entries') data to the disk, where the system can."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot fsync a directory
        pass
    finally:
        os.close(fd)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """`data` as indented JSON at `path`, atomically (values JSON cannot hold as `str`)."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=str)

    atomic_write(path, write)


def read_json(path: str | os.PathLike) -> Any:
    """The JSON in `path`; a `UserError` naming the file if it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise UserError(f"{path} is not valid JSON ({err}): repair or remove it") from None
    except UnicodeDecodeError:
        raise UserError(f"{path} is not valid JSON (not UTF-8 text): repair or remove it") from None
    except OSError as err:
        raise UserError(f"cannot read {path}: {err.strerror}") from None


def _alive(pid: int) -> bool:
    """Whether a process of that id runs on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by someone else
        return True
    return True


def remove_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of `atomic_write` in `folder` that no running process writes
    (their writer was killed, or is this process); returns the removed paths."""
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for entry in sorted(folder.iterdir()):
        match = TEMP_PATTERN.match(entry.name)
        if match is None or not entry.is_file():
            continue
        pid = int(match["pid"])
        if pid != os.getpid() and _alive(pid):
            continue
        entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


def _nearest_existing(path: Path) -> Path:
    """`path` or its nearest ancestor that exists."""
    path = Path(os.path.abspath(path))
    while not os.path.lexists(path) and path != path.parent:
        path = path.parent
    return path


def check_dir_path(path: str | os.PathLike, option: str) -> None:
    """A `UserError` unless a directory is, or can be created, at `path` and written to."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{option} {path} is a file, not a directory")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise UserError(f"{option} {path} cannot be created: {base} is a file, not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        what = "" if base == Path(os.path.abspath(p)) else f"{base} "
        raise UserError(f"{option} {path} cannot be written: {what}is not writable")


def check_file_path(path: str | os.PathLike, option: str) -> None:
    """A `UserError` unless a file can be written at `path` (its folder created if missing)."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{option} {path} is a directory, not a file")
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise UserError(f"{option} {path} cannot be written: {base} is a file, not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path} cannot be written: {base} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise UserError(f"{option} {path} cannot be written: it is read-only")


__all__ = [
    "TEMP_PATTERN",
    "atomic_write",
    "check_dir_path",
    "check_file_path",
    "read_json",
    "remove_temporaries",
    "write_json",
]
