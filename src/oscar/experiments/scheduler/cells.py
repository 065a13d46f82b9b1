"""A grid's cells: a spec expanded into jobs with their dependencies, and the selection of some.

Cell ids are paths: `pretrain/s1`, `trace/oscar/s1/train`, `trace/oscar/s1/eval-zero_shot`,
`trace/oscar/s1/accuracy-train`, `trace/oscar/s1/finetune`, `trace/oscar/s1/finetune-eval`.
What each kind of cell runs and leaves is the table `oscar.experiments.scheduler.kinds.KINDS`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from oscar.errors import UserError
from oscar.experiments.specs import ExperimentSpec

Kind = Literal["pretrain", "train", "eval", "finetune", "accuracy"]


class GridError(UserError):
    """A grid cannot be run or read as asked (the message says why)."""


@dataclass(frozen=True)
class Cell:
    """One job of a grid."""

    id: str
    """Its id, a relative path (`trace/oscar/s1/train`)."""
    kind: Kind
    """pretrain, train, eval, finetune or accuracy (`oscar.experiments.scheduler.kinds`)."""
    seed: int
    """The seed of its runs."""
    task: str | None = None
    """Its task (None for pretraining)."""
    variant: str | None = None
    """Its controller variant (None for pretraining)."""
    distribution: str | None = None
    """The distribution evaluated or finetuned on (eval, accuracy, finetune)."""
    deps: tuple[str, ...] = ()
    """Ids of the cells it needs done first."""
    run: str = ""
    """The run directory it makes (pretrain, train, finetune) or reads (eval, accuracy), relative
    to the grid directory."""


def expand(spec: ExperimentSpec) -> list[Cell]:
    """The spec's cells, every cell after its dependencies (see the module docstring)."""
    cells: list[Cell] = []
    variants = spec.variants()
    if any(v.pretrained for v in variants.values()):
        for seed in spec.seeds:
            cells.append(Cell(f"pretrain/s{seed}", "pretrain", seed, run=f"runs/pretrain/s{seed}"))
    for task in spec.tasks:
        for seed in spec.seeds:
            for name, v in variants.items():
                base = f"{task}/{name}/s{seed}"
                needs = (f"pretrain/s{seed}",) if v.pretrained else ()
                train = Cell(
                    f"{base}/train", "train", seed, task, name, None, needs, f"runs/{base}/train"
                )
                cells.append(train)
                cells += [_after(train, f"eval-{d}", "eval", d) for d in spec.eval.distributions]
                if spec.accuracy is not None and v.model != "none":
                    cells += [
                        _after(train, f"accuracy-{d}", "accuracy", d)
                        for d in spec.accuracy.distributions
                    ]
                if spec.finetune is not None:
                    dist = spec.finetune.distribution
                    ft = _after(train, "finetune", "finetune", dist, f"runs/{base}/finetune")
                    cells += [ft, _after(ft, "finetune-eval", "eval", dist)]
    return cells


def _after(dep: Cell, job: str, kind: Kind, distribution: str | None, run: str = "") -> Cell:
    """The cell `job` of `dep`'s task, variant and seed, after `dep`; it reads `dep`'s run
    unless it makes its own (`run`)."""
    prefix = dep.id.rsplit("/", 1)[0]
    return dataclasses.replace(
        dep,
        id=f"{prefix}/{job}",
        kind=kind,
        distribution=distribution,
        deps=(dep.id,),
        run=run or dep.run,
    )


def select(cells: Sequence[Cell], patterns: Sequence[str]) -> list[Cell]:
    """The cells whose ids match any of the glob patterns, with everything they depend on (in
    the grid's order); all cells if no pattern is given."""
    if not patterns:
        return list(cells)
    by_id = {c.id: c for c in cells}
    wanted = {c.id for c in cells if any(fnmatch.fnmatchcase(c.id, p) for p in patterns)}
    if not wanted:
        raise GridError(
            f"no cell matches {list(patterns)}; cells look like {[c.id for c in cells[:4]]}"
        )
    stack = list(wanted)
    while stack:
        for dep in by_id[stack.pop()].deps:
            if dep not in wanted:
                wanted.add(dep)
                stack.append(dep)
    return [c for c in cells if c.id in wanted]
