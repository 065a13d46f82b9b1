"""The kinds of cell, in one table: what each runs, what it leaves, whether it owns a run.

    pretrain   per seed, if a controller starts from a pretrained base   `oscar pretrain`
    train      per task x controller x seed                              `oscar train`
    finetune   per trained run, on the spec's finetune distribution      `oscar finetune`
    eval       per trained or finetuned run and distribution             `oscar eval`
    accuracy   per run whose controller reads a model, per distribution  `python -m
                                                                         oscar.experiments.accuracy`

A cell that owns a run (pretrain, train, finetune) makes a run directory: killed, it resumes
from its last checkpoint. The others read their dependency's run and are run again from the
start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from oscar.experiments.scheduler.cells import Cell, GridError
from oscar.experiments.scheduler.collect import collect_accuracy, collect_eval, collect_run
from oscar.experiments.scheduler.commands import (
    Command,
    CommandInput,
    accuracy_command,
    eval_command,
    finetune_command,
    pretrain_command,
    train_command,
)
from oscar.experiments.scheduler.griddir import GridDir
from oscar.experiments.specs import ExperimentSpec, Size
from oscar.rl.config import PPOConfig, finetune_ppo, preset


def _no_run(spec: ExperimentSpec, cell: Cell) -> Size | None:
    return None


def _no_horizon(spec: ExperimentSpec) -> int:
    return 0


def _pretrain_horizon(spec: ExperimentSpec) -> int:
    """The preset's pretraining rollout (quick and paper: the original's 32)."""
    return preset(spec.preset, phase="pretrain").ppo.num_steps_per_env


def _train_horizon(spec: ExperimentSpec) -> int:
    """The spec's recipe's rollout, else the preset's task phase's (quick: the `cpu` recipe's
    16, paper: the original's 32)."""
    if spec.recipe is not None:
        from oscar.rl.recipes import get_recipe

        return get_recipe(spec.recipe).ppo.num_steps_per_env
    return preset(spec.preset, phase="train").ppo.num_steps_per_env


def _finetune_horizon(spec: ExperimentSpec) -> int:
    """The original's finetune rollout (`finetune_ppo`: 1024), whatever the trained run's."""
    return finetune_ppo(PPOConfig()).num_steps_per_env


@dataclass(frozen=True)
class CellKind:
    """What one kind of cell is."""

    owns_run: bool
    """It makes a run directory and resumes from its checkpoints (see the module docstring)."""
    command: Callable[[CommandInput], Command]
    """Its command (`oscar.experiments.scheduler.commands`)."""
    collect: Callable[[Cell, GridDir], dict[str, Any]]
    """Its result, read from the files its command left (`oscar.experiments.scheduler.collect`)."""
    size: Callable[[ExperimentSpec, Cell], Size | None] = _no_run
    """The envs and iterations of the run it makes (None: it makes none)."""
    horizon: Callable[[ExperimentSpec], int] = _no_horizon
    """Policy steps per env in one iteration of that run, as the spec's preset (and recipe)
    give them for the run's phase."""


def _pretrain_size(spec: ExperimentSpec, cell: Cell) -> Size | None:
    return spec.pretrain


def _train_size(spec: ExperimentSpec, cell: Cell) -> Size | None:
    return spec.train[cell.task] if cell.task is not None else None


def _finetune_size(spec: ExperimentSpec, cell: Cell) -> Size | None:
    ft = spec.finetune
    return None if ft is None else Size(ft.num_envs, ft.iterations)


KINDS: dict[str, CellKind] = {
    "pretrain": CellKind(True, pretrain_command, collect_run, _pretrain_size, _pretrain_horizon),
    "train": CellKind(True, train_command, collect_run, _train_size, _train_horizon),
    "finetune": CellKind(True, finetune_command, collect_run, _finetune_size, _finetune_horizon),
    "eval": CellKind(False, eval_command, collect_eval),
    "accuracy": CellKind(False, accuracy_command, collect_accuracy),
}
"""Cell kind -> what it is (`oscar.experiments.scheduler.cells.Kind` names them)."""


def kind(cell: Cell) -> CellKind:
    """The kind of a cell (a GridError naming the valid kinds for another)."""
    try:
        return KINDS[cell.kind]
    except KeyError:
        raise GridError(f"unknown cell kind {cell.kind!r}; valid: {list(KINDS)}") from None


def owns_run(cell: Cell) -> bool:
    """Whether the cell makes a run directory (pretrain, train, finetune)."""
    return kind(cell).owns_run


def command(
    cell: Cell,
    spec: ExperimentSpec,
    grid: GridDir,
    threads: int,
    resume: bool,
    placement: tuple[str, ...] = (),
) -> Command:
    """The command of a cell (`resume`: continue its run from the last checkpoint; `placement`:
    the `--backend` / `--device` options of the pretrain and train runs, `placement_args`; the
    other cells run where their run's config says)."""
    return kind(cell).command(CommandInput(cell, spec, grid, threads, resume, placement))


def collect(cell: Cell, grid: GridDir) -> dict[str, Any]:
    """The small result of a finished cell, from the files its command wrote."""
    return kind(cell).collect(cell, grid)


def run_size(spec: ExperimentSpec, cell: Cell) -> Size | None:
    """The envs and iterations of the run a cell makes (None: it makes none)."""
    return kind(cell).size(spec, cell)


def env_steps(spec: ExperimentSpec, cell: Cell) -> int:
    """The env steps of training a cell takes (0 for a cell that makes no run): its envs x
    iterations x the rollout of its phase (`CellKind.horizon`: a train run on the spec's
    recipe, else on the preset's task phase; a pretraining run on the preset's pretraining)."""
    size = run_size(spec, cell)
    if size is None:
        return 0
    return size.num_envs * size.iterations * kind(cell).horizon(spec)
