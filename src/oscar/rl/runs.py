"""Run directories: what a training run writes where, who owns one, and reading it back.

A run directory holds, written before training starts: `config.json` (the resolved
`TrainConfig`), `versions.json` (Python, packages, git commit and dirty state); then TensorBoard
scalars and rsl_rl's `git/` diff, checkpoints `model_<i>.pt` and `metrics.json` (one record per
iteration), all but the event files written atomically (`oscar.files`). An evaluation adds
`eval.json`. While a process trains in it, the directory holds `.run.lock`.

A released model directory (`oscar.rl.release`) is a run directory reduced to what evaluating
and finetuning read: `config.json`, `versions.json` and one checkpoint without training state,
`model.pt` (`RELEASED_MODEL`), in place of the `model_<i>.pt`. `load_checkpoint` reads it where
a directory has no `model_<i>.pt`; no run trains in it (`RunLock` refuses it).

Ownership: one process at a time trains in a run directory (`RunLock`). The lock is an
exclusive `flock` on `.run.lock`, which holds the owner's pid and host; the system drops the
lock when its owner exits, also when it is killed, so a dead owner's lock is taken over by the
next run (saying so) and never has to be removed by hand.

Reading back survives a crash: `load_checkpoint` skips an unreadable (truncated, empty,
corrupt) checkpoint, naming it, for the newest intact one; `remove_temporaries` (`oscar.files`)
removes a save's temporary file that its killed writer left; `truncate_events` and
`read_records` drop what a killed run logged after its last checkpoint, so that a resumed
run's records are those of the run that was never interrupted.
"""

from __future__ import annotations

import datetime
import errno
import fcntl
import os
import platform
import shlex
import socket
import struct
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from oscar.errors import UserError, warn
from oscar.files import TEMP_PATTERN, atomic_write, read_json
from oscar.rl.config import TrainConfig, config_from_dict

CONFIG_FILE, VERSIONS_FILE, METRICS_FILE = "config.json", "versions.json", "metrics.json"
LOCK_FILE = ".run.lock"
"""The lock file of a run directory (`RunLock`)."""
EVENTS_GLOB = "events.out.tfevents.*"
"""TensorBoard's event files."""
RELEASED_MODEL = "model.pt"
"""The checkpoint of a released model directory (module docstring)."""


class RunError(UserError):
    """A run cannot be started as asked (bad directory, pretraining run, checkpoint...)."""


def load_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The `TrainConfig` a run directory was started with (a RunError naming the file if it is
    missing, does not parse, or holds fields this version does not know)."""
    path = Path(run_dir) / CONFIG_FILE
    if Path(run_dir).exists() and not Path(run_dir).is_dir():
        raise RunError(f"{run_dir} is a file, not a run directory")
    if not path.is_file():
        raise RunError(f"{run_dir} is not a run directory: it has no {CONFIG_FILE}")
    data = read_json(path)
    if not isinstance(data, dict):
        raise RunError(f"{path} is not a run config: it holds a {type(data).__name__}")
    try:
        return config_from_dict(data)
    except (TypeError, ValueError) as err:
        raise RunError(f"{path} is not a run config of this version: {err}") from None


# -- checkpoints ----------------------------------------------------------------------------------
def checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """The run's checkpoint files, oldest first (read or not)."""
    found = [p for p in Path(run_dir).glob("model_*.pt") if p.stem.split("_")[-1].isdigit()]
    return sorted(found, key=lambda p: int(p.stem.split("_")[-1]))


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """A checkpoint's contents, on the CPU; a RunError naming the file if it cannot be read
    (truncated, empty, corrupt) or is not a checkpoint of a run."""
    path = Path(path)
    if not path.is_file():
        raise RunError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, weights_only=False, map_location="cpu")
    except Exception as err:  # noqa: BLE001 - any failure to unpickle is an unreadable file
        size = path.stat().st_size if path.exists() else 0
        reason = "empty" if size == 0 else f"{type(err).__name__}: {str(err).splitlines()[0]}"
        raise RunError(f"checkpoint {path} is unreadable ({reason})") from None
    if not isinstance(state, dict) or "actor_state_dict" not in state:
        raise RunError(f"{path} is not a checkpoint of a run (no actor_state_dict)")
    return state


def is_released(run_dir: str | os.PathLike) -> bool:
    """Whether `run_dir` is a released model directory: its checkpoint is `model.pt`
    (`RELEASED_MODEL`), and it has no `model_<i>.pt`."""
    return (Path(run_dir) / RELEASED_MODEL).is_file() and not checkpoints(run_dir)


def load_checkpoint(
    run_dir: str | os.PathLike, required: bool = True
) -> tuple[Path, dict[str, Any]] | None:
    """The run's newest intact checkpoint and its contents (a released model directory's
    `model.pt`). Unreadable newer ones are skipped with a warning that names them. None if
    there is none and not `required`; else a RunError."""
    bad = []
    found = checkpoints(run_dir)
    if not found and (Path(run_dir) / RELEASED_MODEL).is_file():
        found = [Path(run_dir) / RELEASED_MODEL]
    for path in reversed(found):
        try:
            state = read_checkpoint(path)
        except RunError as err:
            bad.append(str(err))
            continue
        for message in bad:
            warn(f"{message}; using {path.name}, the newest intact one")
        return path, state
    if not required:
        for message in bad:
            warn(message)
        return None
    if bad:
        raise RunError(f"no intact checkpoint in {run_dir}: {'; '.join(bad)}")
    raise RunError(f"no checkpoint (model_*.pt, or a released {RELEASED_MODEL}) in {run_dir}")


def latest_checkpoint(run_dir: str | os.PathLike) -> Path:
    """The run's newest intact checkpoint (`load_checkpoint`; a RunError if it has none)."""
    found = load_checkpoint(run_dir)
    assert found is not None
    return found[0]


# -- records and TensorBoard events ---------------------------------------------------------------
def read_records(run_dir: str | os.PathLike, upto: int) -> list[dict[str, Any]]:
    """The run's per-iteration records of the iterations before `upto` ([] without a file; a
    RunError naming metrics.json if it does not parse)."""
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return []
    records = read_json(path)
    if not isinstance(records, list) or not all(
        isinstance(r, dict) and "iteration" in r for r in records
    ):
        raise RunError(f"{path} is not a list of per-iteration records: repair or remove it")
    return [r for r in records if r["iteration"] < upto]


def _event_records(path: Path) -> Iterator[tuple[bytes, bytes]]:
    """The records of a TensorBoard event file (TFRecord framing: length, its CRC, data, its
    CRC) as (the whole record, its data); a record cut off at the end is left out."""
    with open(path, "rb") as f:
        while True:
            header = f.read(12)
            if len(header) < 12:
                return
            (length,) = struct.unpack("<Q", header[:8])
            rest = f.read(length + 4)
            if len(rest) < length + 4:
                return
            yield header + rest, rest[:length]


def truncate_events(run_dir: str | os.PathLike, iterations: int) -> None:
    """Cut the run's TensorBoard event files down to the iterations before `iterations`.

    An event file is written in order, iteration by iteration, and flushed at each checkpoint;
    what follows the first scalar of an iteration >= `iterations` (its step; the "…/time"
    scalars are on the wall-time axis and follow their iteration's) was logged after the
    checkpoint a resumed run starts from, and the resumed run logs it again. That tail, and a
    record the kill cut off, are removed; a file left with no scalars is deleted."""
    from tensorboard.compat.proto import event_pb2

    for path in sorted(Path(run_dir).glob(EVENTS_GLOB)):
        kept: list[bytes] = []
        scalars = 0
        for raw, data in _event_records(path):
            event = event_pb2.Event.FromString(data)
            if event.HasField("summary"):
                tags = [v.tag for v in event.summary.value]
                if event.step >= iterations and any(not t.endswith("/time") for t in tags):
                    break
                scalars += 1
            kept.append(raw)
        if scalars == 0:
            path.unlink()
        elif sum(map(len, kept)) != path.stat().st_size:
            blob = b"".join(kept)
            atomic_write(path, lambda tmp, blob=blob: Path(tmp).write_bytes(blob))


def event_scalars(run_dir: str | os.PathLike) -> list[tuple[str, int, float]]:
    """The run's TensorBoard scalars on the iteration axis as sorted (tag, step, value), without
    the timings (rsl_rl 5.5's "Perf/…", 6.1's "Performance/…", "…/time"); duplicates are kept,
    so a resume that logged an iteration twice shows."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.util.tensor_util import make_ndarray

    out = []
    for path in sorted(Path(run_dir).glob(EVENTS_GLOB)):
        for event in EventFileLoader(str(path)).Load():  # scalars as tensors, not simple_value
            for v in event.summary.value:
                if not v.tag.startswith(("Perf/", "Performance/")) and not v.tag.endswith("/time"):
                    value = (
                        float(make_ndarray(v.tensor)) if v.HasField("tensor") else v.simple_value
                    )
                    out.append((v.tag, event.step, value))
    return sorted(out)


def remove_temporaries(run_dir: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of saves that were killed (`oscar.files.remove_temporaries`),
    also those of the `mkstemp` names of earlier versions (`.model_3.pt.k2j4_x9a`) of the
    files only the run writes; returns the removed paths."""
    from oscar.files import remove_temporaries as remove

    removed = remove(run_dir)
    owned = ("model_", CONFIG_FILE, VERSIONS_FILE, METRICS_FILE)
    for entry in Path(run_dir).glob(".*"):
        name = entry.name[1:]
        head, _, tail = name.rpartition(".")
        if (
            entry.is_file()
            and not TEMP_PATTERN.match(entry.name)
            and len(tail) == 8
            and head.startswith(owned)
            and (head.endswith(".pt") or head.endswith(".json"))
        ):
            entry.unlink()
            removed.append(entry)
    return removed


# -- ownership ------------------------------------------------------------------------------------
class RunLock:
    """The exclusive right of this process to train in a run directory (module docstring).

    `with RunLock(run_dir):` creates the directory if missing, takes `.run.lock` (a RunError
    naming the owner if another live process holds it; a dead owner's is taken over, with a
    warning) and removes it on leaving. A released model directory is refused: its checkpoint
    has no training state to continue."""

    def __init__(self, run_dir: str | os.PathLike):
        """Args: run_dir: the run directory."""
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def acquire(self) -> None:
        """Take the lock (see the class docstring)."""
        if is_released(self.run_dir):
            raise RunError(
                f"{self.run_dir} is a released model directory ({RELEASED_MODEL}: "
                "weights without optimizer or env state), which no run trains in: "
                f"evaluate it (`oscar eval {self.run_dir}`) or finetune it into a "
                f"new run (`oscar finetune {self.run_dir} --run-dir NEW`)"
            )
        self.run_dir.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                owner = os.pread(fd, 512, 0).decode(errors="replace").strip() or "another process"
                os.close(fd)
                if err.errno in (errno.EAGAIN, errno.EACCES):
                    raise RunError(
                        f"run directory {self.run_dir} is in use by {owner} "
                        f"({self.path}): wait for it to finish or stop it"
                    ) from None
                raise
            try:  # the file may have been removed by its last owner between open and flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = os.pread(fd, 512, 0).decode(errors="replace").strip()
        if previous:
            warn(f"took over {self.path} from {previous}, which is no longer running")
        me = f"pid {os.getpid()} on {socket.gethostname()} since "
        me += datetime.datetime.now().isoformat(timespec="seconds")
        os.ftruncate(fd, 0)
        os.pwrite(fd, (me + "\n").encode(), 0)
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file and drop the lock (nothing if not held)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None


def is_fresh(run_dir: str | os.PathLike) -> bool:
    """Whether a new run may start in `run_dir`: it does not exist, or holds nothing but a lock
    file and temporary files of killed saves."""
    path = Path(run_dir)
    if not path.is_dir():
        return not path.exists()
    return all(e.name == LOCK_FILE or TEMP_PATTERN.match(e.name) for e in path.iterdir())


# -- names ----------------------------------------------------------------------------------------
def resume_command(cfg: TrainConfig, run_dir: str | os.PathLike) -> str:
    """The command that continues the run in `run_dir` (of `cfg`'s phase)."""
    where = f"--resume --run-dir {shlex.quote(str(run_dir))}"
    if cfg.phase == "finetune":
        return f"oscar finetune {shlex.quote(str(cfg.init_from))} {where}"
    return f"oscar {'pretrain' if cfg.phase == 'pretrain' else 'train'} {where}"


def default_run_dir(cfg: TrainConfig) -> Path:
    """runs/<phase>_<task>_<controller>_s<seed>_<date>-<time>."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.phase}_{cfg.task}_{cfg.controller}_s{cfg.seed}_{stamp}"


def versions() -> dict[str, Any]:
    """Python, package versions and the git state of the source tree."""
    import mujoco
    import numpy

    import oscar
    from oscar.rl.rsl_rl_compat import installed_version

    out: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "oscar": oscar.__version__,
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "rsl_rl": installed_version(),
        "time": datetime.datetime.now().isoformat(timespec="seconds"),
    }
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=10
        )
        status = subprocess.run(
            ["git", "status", "--porcelain"], cwd=src, capture_output=True, text=True, timeout=10
        )
        out["git_commit"] = commit.stdout.strip() or None
        out["git_dirty"] = bool(status.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        out["git_commit"], out["git_dirty"] = None, None
    return out


__all__ = [
    "CONFIG_FILE",
    "LOCK_FILE",
    "METRICS_FILE",
    "RELEASED_MODEL",
    "VERSIONS_FILE",
    "RunError",
    "RunLock",
    "checkpoints",
    "default_run_dir",
    "is_fresh",
    "is_released",
    "latest_checkpoint",
    "load_checkpoint",
    "load_config",
    "read_checkpoint",
    "read_records",
    "remove_temporaries",
    "resume_command",
    "truncate_events",
    "versions",
]
