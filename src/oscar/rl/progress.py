"""One line per training iteration on the terminal, built from the iteration's record.

    trace_oscar_1  it 12/60  73,728 steps  1,930 steps/s  return -12.34  tracking 45.2 mm
    H err 0.712  ETA 4m12s

(one line): the run's name (its directory), iteration / total, env steps so far, steps per
second of the iteration, the mean episode return, the task's metric (trace: the tracking error;
push: completion; pour: the fill fraction), for OSCAR the learned mass matrix's relative error,
and the time left at this session's mean iteration time. Fields a record lacks (no episode
ended yet, no learned model) are left out. `set_progress_every(k)` prints only every k-th
iteration's line, and the session's first and last (`oscar quick` prints every 10th).

What rsl_rl prints (its observation sets and model dumps as a runner is built, its git-diff
banner as learning starts, its 30-line block per iteration) reaches the terminal only under
`--verbose` (`set_verbose`), in place of the line; TensorBoard and `metrics.json` get
everything either way (`oscar.rl.rsl_rl_compat.RecordingLogger`). rsl_rl has no option for these
prints, so `rsl_rl_block` redirects stdout around the calls that make them.

Both settings are the process's terminal, not a run's: the `oscar` command sets them from its
options (`--verbose`), `console` sets them for a block of code.
"""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Iterator, Sequence
from typing import Any

from oscar.tasks.registry import task_metrics

TASK_METRICS: dict[str, tuple[str, str]] = {
    m.record_key: (m.short, m.fmt) for m in task_metrics().values()
}
"""Record key -> (label, format) of each task's headline metric (`oscar.tasks.task_metrics`)."""

_verbose = False
_every = 1


def set_verbose(verbose: bool) -> None:
    """Print what rsl_rl prints, its full block per iteration included (True), or only the one
    line per iteration (False, the default), for the runs and evaluations of this process."""
    global _verbose
    _verbose = bool(verbose)


def is_verbose() -> bool:
    """Whether rsl_rl's output is printed, its block instead of the line (`set_verbose`)."""
    return _verbose


def set_progress_every(every: int) -> None:
    """Print the line of every `every`-th iteration (and of a session's first and last), for
    the runs of this process; 1 (the default): every iteration's."""
    global _every
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"progress_every must be an integer >= 1, got {every!r}")
    _every = every


@contextlib.contextmanager
def console(verbose: bool, progress_every: int = 1) -> Iterator[None]:
    """`set_verbose` and `set_progress_every` for the block, the previous settings restored
    after it."""
    before = _verbose, _every
    set_progress_every(progress_every)
    set_verbose(verbose)
    try:
        yield
    finally:
        set_verbose(before[0])
        set_progress_every(before[1])


def format_duration(seconds: float) -> str:
    """`1h02m`, `4m12s` or `37s`."""
    s = max(int(round(seconds)), 0)
    hours, rest = divmod(s, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


def eta_seconds(records: Sequence[dict[str, Any]], start: int, total: int) -> float | None:
    """Seconds left for the iterations after the last record, up to `total`, at the mean time
    (collect + learn) of the records of iterations >= `start` (this session's); None without
    such a record."""
    session = [r for r in records if r["iteration"] >= start]
    if not session:
        return None
    mean = sum(r["collect_s"] + r["learn_s"] for r in session) / len(session)
    return mean * max(total - (session[-1]["iteration"] + 1), 0)


def progress_line(
    record: dict[str, Any], total: int, eta_s: float | None = None, name: str | None = None
) -> str:
    """The line of one iteration's record (one of `OscarRunner.records`: "iteration" from 0,
    "env_steps", "steps_per_s", optional "mean_return", task metrics and "model/H_rel_err")."""
    fields = [name] if name else []
    width = len(str(total))
    fields += [
        f"it {record['iteration'] + 1:>{width}}/{total}",
        f"{record['env_steps']:,} steps",
        f"{record['steps_per_s']:,.0f} steps/s",
    ]
    if "mean_return" in record:
        fields.append(f"return {record['mean_return']:.2f}")
    for key, (label, fmt) in TASK_METRICS.items():
        if key in record:
            fields.append(f"{label} {fmt.format(record[key])}")
    if "model/H_rel_err" in record:
        fields.append(f"H err {record['model/H_rel_err']:.3f}")
    if eta_s is not None:
        fields.append(f"ETA {format_duration(eta_s)}")
    return "  ".join(fields)


@contextlib.contextmanager
def rsl_rl_block() -> Iterator[None]:
    """Around a call into rsl_rl that prints (`OnPolicyRunner.__init__`,
    `Logger.init_logging_writer`, `Logger.log`): what it prints goes to the terminal only under
    `--verbose` (everything else it does happens either way)."""
    if _verbose:
        yield
        return
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def print_progress(
    record: dict[str, Any],
    records: Sequence[dict[str, Any]],
    start: int,
    total: int,
    name: str | None = None,
) -> None:
    """Print an iteration's line (not under `--verbose`, where rsl_rl's block says it): the
    session's first (`start`) and last, and every `set_progress_every`-th."""
    it = record["iteration"]
    if not _verbose and (it == start or it + 1 == total or (it + 1) % _every == 0):
        print(
            progress_line(record, total, eta_seconds(records, start, total), name),
            file=sys.stdout,
            flush=True,
        )


__all__ = [
    "TASK_METRICS",
    "console",
    "eta_seconds",
    "format_duration",
    "is_verbose",
    "print_progress",
    "progress_line",
    "rsl_rl_block",
    "set_progress_every",
    "set_verbose",
]
