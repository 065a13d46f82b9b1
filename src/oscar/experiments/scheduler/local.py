"""The local executor: K cells at a time on this machine, each in its own process, in
dependency order. Each cell holds its cores (`oscar.experiments.scheduler.cores`) and runs torch
on as many threads, so K cells never oversubscribe the machine.

A cell is started only when a worker is free, and then the first ready cell of `Work.todo`'s
order (the grid's: a train cell, then its evaluations and finetuning, then the next
controller's), so that the evaluations of a finished run start before the next long training
does: a grid stopped midway has whole controllers done rather than trainings without their
results, whose runs a restart without the run directories would have to make again."""

from __future__ import annotations

import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from typing import Any

from oscar.experiments.scheduler.cells import GridError
from oscar.experiments.scheduler.execute import execute, lost
from oscar.experiments.scheduler.launch import stop_running
from oscar.experiments.scheduler.options import Work, placement_args, record_event


def run_local(work: Work, workers: int, cpus: int) -> dict[str, Any]:
    """Run `work.todo` (in dependency order) with `workers` cells at once of `cpus` cores each;
    returns {"done", "failed", "blocked"} lists of ids. A failed cell blocks the cells that
    need it, the others go on; an interrupt stops every cell process."""
    todo, spec, grid, opts, info = work.todo, work.spec, work.grid, work.opts, work.info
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
                        record_event(info, {"id": cid, "status": "blocked", "needs": failed_deps})
                    elif len(futures) < workers and all(d in done for d in deps):
                        del pending[cid]
                        futures[
                            pool.submit(
                                execute, cell, spec, grid, cpus, opts.launcher, placement_args(opts)
                            )
                        ] = cid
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
                        outcome = lost(grid, cid, f"the grid could not run the cell: {err!r}")
                    (done if outcome["status"] == "done" else failed).append(cid)
                    if outcome["status"] != "done":
                        bad.add(cid)
                    record_event(info, outcome)
                if finished or time.time() - last >= opts.refresh_s:
                    work.display(grid, work.all_cells, info)
                    last = time.time()
        except BaseException:
            pending.clear()
            for fut in futures:
                fut.cancel()
            stop_running()
            raise
    return {"done": done, "failed": failed, "blocked": blocked}
