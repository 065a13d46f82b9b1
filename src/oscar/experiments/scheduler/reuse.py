"""Taking finished cells from other grids: one pretraining (or one training run) for many specs.

Grids of different specs share cells: every `-cpu` spec pretrains the same base per seed
(`pretrain/s1` is the same command in trace-cpu, pour-cpu, push-cpu and ablation-trace-cpu),
and ablation-trace-cpu's `oscar` and `osc_nominal` cells are trace-cpu's. `oscar experiment run
SPEC --reuse OTHER_DIR` copies such cells instead of running them again.

A cell of this grid is taken from a source grid when

- the source has a result for the cell with the same id;
- the source ran the same command: the two command lines are equal once each grid's directory
  is replaced by a placeholder and the options that do not change what is computed are dropped
  (`--torch-threads N`, `--resume`); a torque baseline's train command recorded without
  `--baseline-gravity` (before the scheduler passed it) ran with MuJoCo's exact gravity and
  reads as `--baseline-gravity exact`; a train command recorded without `--recipe` ran with its
  grid's spec's recipe (that of a grid saved before the spec had one, when the quick preset
  trained on the original's PPO: `original`, `oscar.experiments.specs.legacy_values`) and
  reads as `--recipe` of it;
- every dependency of the cell is done here and was itself taken from that source (an eval of a
  train run is only taken with that train run);
- for a cell that owns a run (pretrain, train, finetune), the source still has the run directory
  with a checkpoint (the cells after it read the checkpoint): the run directory is copied.

The copied `result.json` records `reused_from` (the source grid, relative to this one), so the
report can say which numbers were computed elsewhere.
"""

from __future__ import annotations

import os
import shlex
import shutil
from collections.abc import Sequence
from pathlib import Path

from oscar.controllers.registry import controller_names
from oscar.experiments.scheduler.cells import Cell, GridError
from oscar.experiments.scheduler.griddir import (
    LOG_FILE,
    RESULT_FILE,
    STATE_FILE,
    GridDir,
    has_checkpoint,
)
from oscar.experiments.scheduler.kinds import command, owns_run
from oscar.experiments.specs import ExperimentSpec, spec_from_dict
from oscar.experiments.variants import reads_baseline_gravity
from oscar.files import write_json

_IGNORED_FLAGS = {"--torch-threads": 1, "--resume": 0}
"""Flags that do not change what a cell computes, with the number of values each takes."""


_GRAVITY_FLAG, _LEGACY_GRAVITY = "--baseline-gravity", "exact"
"""A torque baseline's train command without the flag ran before the default became "links"."""

_RECIPE_FLAG = "--recipe"


def normalized_command(shell: str, root: Path, recipe: str | None = None) -> tuple[str, ...]:
    """A cell's command line with the grid directory `root` replaced by `<grid>` and the flags
    of `_IGNORED_FLAGS` dropped; a torque baseline's `train` command with its
    `--baseline-gravity` last (`_LEGACY_GRAVITY` where it has none), then its `--recipe`
    (`recipe`, the recipe of its grid's spec, where it has none: `grid_recipe`)."""
    words = shlex.split(shell.replace(str(root), "<grid>"))
    out: list[str] = []
    skip = 0
    gravity = given_recipe = None
    for i, w in enumerate(words):
        if skip:
            skip -= 1
        elif w in _IGNORED_FLAGS:
            skip = _IGNORED_FLAGS[w]
        elif w == _GRAVITY_FLAG and i + 1 < len(words):
            gravity, skip = words[i + 1], 1
        elif w == _RECIPE_FLAG and i + 1 < len(words):
            given_recipe, skip = words[i + 1], 1
        else:
            out.append(w)
    train = out[1:2] == ["train"] and "--controller" in out[:-1]  # a new train run's
    if train:
        controller = out[out.index("--controller") + 1]
        if controller in controller_names() and reads_baseline_gravity(controller):
            out += [_GRAVITY_FLAG, gravity or _LEGACY_GRAVITY]
    elif gravity is not None:
        out += [_GRAVITY_FLAG, gravity]
    if given_recipe is not None or (train and recipe is not None):
        out += [_RECIPE_FLAG, given_recipe or str(recipe)]
    return tuple(out)


def grid_recipe(grid: GridDir) -> str | None:
    """The recipe of a grid's saved spec (`spec_from_dict(saved=True)`: "original" for a
    quick-preset grid saved before specs had one)."""
    return spec_from_dict(grid.read_grid()["spec"], check=False, saved=True).recipe


def reuse_cells(
    cells: Sequence[Cell],
    spec: ExperimentSpec,
    grid: GridDir,
    sources: Sequence[str | os.PathLike],
    placement: tuple[str, ...] = (),
) -> dict[str, str]:
    """Copy into `grid` every cell of `cells` (in dependency order) that a source grid has done
    with the same command (module docstring). Returns {cell id: source directory}."""
    srcs = []
    for s in sources:
        src = GridDir(s)
        if src.root == grid.root:
            raise GridError(f"--reuse {s}: that is the grid being run")
        src.read_grid()  # a GridError if it is not a grid directory
        srcs.append(src)
    recipes = [grid_recipe(src) for src in srcs]
    origin: dict[str, str] = {}  # cell id -> source root, for every done cell taken from one
    for cell in cells:
        mine = grid.result(cell)
        if mine is not None:
            if mine.get("reused_from"):
                origin[cell.id] = str((grid.root / mine["reused_from"]).resolve())
            continue
        wanted = normalized_command(
            command(cell, spec, grid, threads=1, resume=False, placement=placement).shell(),
            grid.root,
            spec.recipe,
        )
        for src, src_recipe in zip(srcs, recipes, strict=True):
            theirs = src.result(cell)
            if theirs is None or any(origin.get(d) != str(src.root) for d in cell.deps):
                continue
            if normalized_command(str(theirs.get("command", "")), src.root, src_recipe) != wanted:
                continue
            if owns_run(cell) and not has_checkpoint(src.run_dir(cell)):
                continue
            _copy_cell(cell, src, grid, theirs)
            origin[cell.id] = str(src.root)
            break
    return {
        cid: src
        for cid, src in origin.items()
        if (grid.result(cid) or {}).get("reused_from") is not None
    }


def _copy_cell(cell: Cell, src: GridDir, grid: GridDir, result: dict) -> None:
    """Copy a finished cell (its run directory first, the result file last, so that a crash
    leaves the cell not done)."""
    if owns_run(cell):
        dest = grid.run_dir(cell)
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(src.run_dir(cell), dest)
    cell_dir = grid.cell_dir(cell)
    cell_dir.mkdir(parents=True, exist_ok=True)
    for f in src.cell_dir(cell).iterdir():
        if f.is_file() and f.name not in (RESULT_FILE, STATE_FILE, LOG_FILE):
            shutil.copy2(f, cell_dir / f.name)  # e.g. accuracy.json
    relative = os.path.relpath(src.root, grid.root)
    state = {**(src.state(cell) or {}), "status": "done", "reused_from": relative}
    write_json(grid.state_path(cell), state)
    write_json(grid.result_path(cell), {**result, "reused_from": relative})
