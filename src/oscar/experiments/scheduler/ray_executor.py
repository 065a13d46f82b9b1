"""The Ray executor: each cell a Ray task with `num_cpus=cpus_per_cell` (and its GPUs), its
dependencies passed as the upstream tasks' results (Ray schedules it once they are done), on an
existing cluster (`address`) or a local Ray. The grid directory must be on a file system every
node sees."""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

from oscar.experiments.scheduler.cells import Cell, GridError
from oscar.experiments.scheduler.execute import execute, lost
from oscar.experiments.scheduler.griddir import GridDir
from oscar.experiments.scheduler.options import (
    Work,
    cores_per_cell,
    gpus_per_cell,
    placement_args,
    record_event,
)
from oscar.experiments.specs import spec_from_dict, spec_to_dict


def _ray_cell(
    cell: dict[str, Any],
    spec: dict[str, Any],
    out: str,
    cpus: int,
    launcher: str,
    placement: tuple[str, ...],
    *deps: dict[str, Any],
) -> dict[str, Any]:
    """A cell as a Ray task: run it unless a dependency did not finish."""
    needs = [d["id"] for d in deps if d.get("status") != "done"]
    if needs:
        return {"id": cell["id"], "status": "blocked", "needs": needs}
    c = Cell(**{**cell, "deps": tuple(cell["deps"])})
    return execute(
        c, spec_from_dict(spec, check=False), GridDir(out), cpus, launcher, tuple(placement)
    )


def run_ray(work: Work) -> dict[str, Any]:
    """Run `work.todo` as Ray tasks; returns {"done", "failed", "blocked"} lists of ids."""
    todo, spec, grid, opts, info = work.todo, work.spec, work.grid, work.opts, work.info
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
        raise GridError(
            f"each cell asks for {gpus:g} GPU but the Ray cluster has "
            f"{resources.get('GPU', 0):g}; pass --address of a cluster with GPUs, or "
            "--gpus-per-cell 0"
        )
    info.update(workers=int(resources.get("CPU", 0)) // cpus, cpus_per_cell=cpus)
    remote = ray.remote(_ray_cell).options(num_cpus=cpus, num_gpus=gpus, max_retries=0)
    refs: dict[str, Any] = {}
    spec_dict = spec_to_dict(spec)
    for cell in todo:  # in dependency order
        dep_refs = [refs[d] for d in cell.deps if d in refs]
        refs[cell.id] = remote.remote(
            dataclasses.asdict(cell),
            spec_dict,
            str(grid.root),
            cpus,
            opts.launcher,
            placement_args(opts),
            *dep_refs,
        )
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
                    outcome = lost(grid, cid, f"the Ray task failed: {err}")
                status = outcome["status"]
                out[status if status in out else "failed"].append(cid)
                record_event(info, outcome)
            work.display(grid, work.all_cells, info)
    except BaseException:
        for ref in waiting:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    return out
