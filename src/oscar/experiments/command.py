"""`oscar experiment list|run|status|report|summary`: the grids of `oscar.experiments.specs`
from the command line; `run` and `status` are the scheduler's (`oscar.experiments.scheduler`),
`report` and `summary` the analysis' (`oscar.experiments.analysis`), and `run` writes the report
when the grid's run ends.

    oscar experiment list                                      the registered specs
    oscar experiment run SPEC [--out DIR] [--executor local|ray] [--workers K] [--address ADDR]
                              [--only 'trace/oscar/*' ...] [--launcher fork|exec]
                              [--backend cpu|warp] [--device cpu|cuda|cuda:<index>]
                              [--gpus-per-cell G] [--reuse OTHER_DIR ...]
    oscar experiment status DIR [--watch]                      a running or stopped grid
    oscar experiment report DIR                                DIR/report.md, headlines last
    oscar experiment summary --grids DIR ... [--out FILE]      Table I across the grids' tasks

SPEC is a registered name or a spec's JSON file. A bad spec, controller or field is one line
naming the valid choices, and nothing is written.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated, Literal

import tyro


@dataclass
class ExperimentArgs:
    """Experiment grids: list the specs, run one (on a local pool or Ray), print a grid's status,
    write its report."""

    action: tyro.conf.Positional[Literal["list", "run", "status", "report", "summary"]]
    """list: the specs; run SPEC: run (or continue) a grid; status DIR; report DIR; summary
    --grids DIR ...: Table I with a column per task of the grids."""
    target: Annotated[tyro.conf.Positional[str | None], tyro.conf.arg(metavar="SPEC|DIR")] = None
    """run: the spec (a registered name or a JSON file); status, report: the grid directory."""
    out: str | None = None
    """run: the grid directory (default outputs/experiments/<spec>); rerunning skips what is
    done there, committed result files included. summary: the markdown file to write (printed
    only if not given)."""
    grids: tuple[str, ...] = ()
    """summary: the grid directories, each task's column read from the first that ran it."""
    executor: Literal["local", "ray"] = "local"
    """run: local, a pool of processes on this machine; ray, a Ray task per cell."""
    workers: int | None = None
    """run: cells at once (default: cores / the spec's cpus_per_cell); each cell gets
    cores / workers cores."""
    address: str | None = None
    """run --executor ray: the cluster ("auto", "ray://host:10001"); a local Ray if not given."""
    only: tuple[str, ...] = ()
    """run: glob patterns of the cell ids to run (with what they need), e.g. 'pretrain/*'."""
    launcher: Literal["fork", "exec"] = "fork"
    """run: fork cells from a server that imported the package once, or exec a fresh
    interpreter per cell."""
    backend: str | None = None
    """run: the simulator backend of the pretrain and train cells (cpu, warp); the preset's if
    not given. Their finetunes and evaluations run where the run's config says."""
    device: str | None = None
    """run: the device of those cells (cpu, cuda, cuda:<index>); the backend's default if not
    given."""
    gpus_per_cell: float | None = None
    """run --executor ray: GPUs each cell asks for (a fraction packs cells on one GPU); 1 with
    --device cuda, else 0."""
    reuse: tuple[str, ...] = ()
    """run: other grid directories whose finished cells with the same command (the shared
    pretraining, a spec's cells that another spec also has) are copied, not run again."""
    watch: bool = False
    """status: refresh the screen until interrupted."""


def experiment(args: ExperimentArgs) -> None:
    """Carry out `oscar experiment ...` (errors are `ValueError`s: one line, exit 2)."""
    from oscar.experiments import specs

    if args.action == "list":
        print(list_specs())
        return
    if args.action == "summary":
        from pathlib import Path

        from oscar.experiments.analysis.summary import summary
        from oscar.files import atomic_write

        text, _ = summary(args.grids)
        if args.out:
            atomic_write(Path(args.out), lambda tmp: Path(tmp).write_text(text))
        print(text)
        return
    if args.target is None:
        what = "a spec" if args.action == "run" else "a grid directory"
        raise specs.SpecError(
            f"oscar experiment {args.action} needs {what}; specs: {specs.spec_names()}"
        )
    if args.action == "run":
        from oscar.experiments.analysis.report import write_report
        from oscar.experiments.scheduler.options import RunOptions
        from oscar.experiments.scheduler.run import run_grid
        from oscar.experiments.scheduler.status import LiveDisplay

        spec = specs.load_spec(args.target)
        out = args.out or f"outputs/experiments/{spec.name}"
        opts = RunOptions(
            executor=args.executor,
            workers=args.workers,
            address=args.address,
            only=tuple(args.only),
            launcher=args.launcher,
            backend=args.backend,
            device=args.device,
            reuse=tuple(args.reuse),
            gpus_per_cell=args.gpus_per_cell,
        )
        outcome = run_grid(spec, out, opts, display=LiveDisplay(spec), on_finish=write_report)
        reused = f" ({len(outcome['reused'])} copied from --reuse)" if args.reuse else ""
        print(
            f"grid {out}: {len(outcome['done'])} cells done now, {len(outcome['skipped'])} "
            f"done before{reused}, {len(outcome['failed'])} failed, {len(outcome['blocked'])} blocked; "
            f"report: {out}/report.md"
        )
        if outcome["failed"]:
            raise SystemExit(1)
    elif args.action == "status":
        from oscar.experiments.scheduler.status import status_text

        while True:
            text = status_text(args.target)
            print(("\x1b[H\x1b[J" if args.watch else "") + text, flush=True)
            if not args.watch:
                break
            time.sleep(2.0)
    else:
        from oscar.experiments.analysis.report import write_report

        path, heads = write_report(args.target)
        print(f"report: {path}")
        for key, value in heads.items():
            print(f"{key} = {value}")


def list_specs() -> str:
    """The registered specs: name, version, sizes, cells and env steps, and what each is for."""
    from oscar.experiments.scheduler.cells import expand
    from oscar.experiments.scheduler.kinds import env_steps
    from oscar.experiments.specs import SPECS

    lines = []
    for name, factory in SPECS.items():
        spec = factory()
        cells = expand(spec)
        steps = sum(env_steps(spec, c) for c in cells)
        sizes = ", ".join(
            f"{t} {s.num_envs} envs x {s.iterations} it" for t, s in spec.train.items()
        )
        pre = (
            f"pretrain {spec.pretrain.num_envs} x {spec.pretrain.iterations}; "
            if spec.pretrain
            else ""
        )
        lines += [
            f"{name} (version {spec.version}): {len(cells)} cells, {steps / 1e6:.3g} M env steps "
            f"of training",
            f"    {len(spec.controllers)} controllers x {len(spec.seeds)} seeds; "
            f"{pre}{sizes}; preset {spec.preset}",
            "    " + spec.description.strip().split("\n\n")[0].replace("\n", " "),
        ]
    return "\n".join(lines)
