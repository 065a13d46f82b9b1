"""Taking finished cells from another grid (`--reuse`): a cell is copied only when the other
grid ran the same command on the same dependencies, and the copy gives the results the cell
would have had."""

import dataclasses
import json
import os

import pytest

from oscar.experiments.analysis.report import write_report
from oscar.experiments.scheduler.cells import GridError, expand, select
from oscar.experiments.scheduler.griddir import GridDir, prepare
from oscar.experiments.scheduler.options import RunOptions
from oscar.experiments.scheduler.reuse import normalized_command, reuse_cells
from oscar.experiments.scheduler.run import run_grid
from oscar.experiments.specs import Size, get_spec

SMOKE = get_spec("smoke")
ONLY = ("trace/osc_nominal/s1/accuracy-zero_shot",)
TRAIN, ACCURACY = "trace/osc_nominal/s1/train", "trace/osc_nominal/s1/accuracy-zero_shot"
OTHER = dataclasses.replace(SMOKE, name="smoke-other", description="another spec")


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    out = tmp_path_factory.mktemp("source") / "grid"
    outcome = run_grid(SMOKE, out, RunOptions(workers=2, only=ONLY))
    assert sorted(outcome["done"]) == sorted([TRAIN, ACCURACY])
    return out


def test_normalized_command_drops_the_grid_directory_threads_and_resume(tmp_path):
    a = f"oscar train --run-dir {tmp_path}/a/runs/x --torch-threads 2 --seed 1 --resume"
    b = f"oscar train --run-dir {tmp_path}/b/runs/x --torch-threads 1 --seed 1"
    assert normalized_command(a, tmp_path / "a") == normalized_command(b, tmp_path / "b")
    assert normalized_command(a, tmp_path / "a") == (
        "oscar",
        "train",
        "--run-dir",
        "<grid>/runs/x",
        "--seed",
        "1",
    )
    c = f"oscar train --run-dir {tmp_path}/b/runs/x --torch-threads 1 --seed 2"
    assert normalized_command(c, tmp_path / "b") != normalized_command(b, tmp_path / "b")


def test_a_baselines_train_command_recorded_without_its_gravity_reads_as_exact(tmp_path):
    """Recorded before the scheduler passed --baseline-gravity, a torque baseline's command
    ran with exact gravity: it is the pinned spec's command, not a links one's; a controller
    that reads no baseline gravity keeps its command as it is."""
    old = f"oscar train --controller osc --run-dir {tmp_path}/runs/x --seed 1"
    exact = f"oscar train --controller osc --run-dir {tmp_path}/runs/x --seed 1 --baseline-gravity exact"
    links = exact.replace("exact", "links")
    norm = [normalized_command(c, tmp_path) for c in (old, exact, links)]
    assert norm[0] == norm[1] != norm[2] and norm[0][-2:] == ("--baseline-gravity", "exact")
    nominal = f"oscar train --controller osc_nominal --run-dir {tmp_path}/runs/x --seed 1"
    assert normalized_command(nominal, tmp_path) == (
        "oscar",
        "train",
        "--controller",
        "osc_nominal",
        "--run-dir",
        "<grid>/runs/x",
        "--seed",
        "1",
    )


def test_a_train_command_recorded_without_a_recipe_reads_as_its_grids_recipe(tmp_path):
    """A train command without --recipe ran on its grid's spec's recipe: `original` for a grid
    saved before specs had one (the quick preset's PPO of then), none for a grid of today's
    quick preset, so the two are not the same command; a command that names its recipe keeps
    it, and a pretrain command takes none."""
    old = f"oscar train --controller oscar --preset quick --run-dir {tmp_path}/runs/x --seed 1"
    pinned = f"{old} --recipe original"
    cpu = f"{old} --recipe cpu"
    legacy = normalized_command(old, tmp_path, "original")
    assert (
        legacy
        == normalized_command(pinned, tmp_path)
        == normalized_command(pinned, tmp_path, "original")
    )
    assert legacy[-2:] == ("--recipe", "original")
    assert normalized_command(old, tmp_path) != legacy  # today's quick preset: another PPO
    assert normalized_command(cpu, tmp_path, "original")[-2:] == ("--recipe", "cpu")
    pretrain = f"oscar pretrain --preset quick --run-dir {tmp_path}/runs/p --seed 1"
    assert normalized_command(pretrain, tmp_path, "original") == normalized_command(
        pretrain, tmp_path
    )


def test_a_grid_saved_before_specs_had_a_recipe_lends_its_train_cells_to_the_original_recipe(
    source, tmp_path
):
    """Its train cells ran on the original's PPO: a grid of today's quick preset does not take
    them, a grid of the `original` recipe does."""
    import shutil

    legacy = tmp_path / "legacy"
    shutil.copytree(source, legacy)
    for result in legacy.rglob("result.json"):  # its commands ran in its own directory
        result.write_text(result.read_text().replace(str(source), str(legacy)))
    saved = json.loads((legacy / "grid.json").read_text())
    del saved["spec"]["recipe"]
    (legacy / "grid.json").write_text(json.dumps(saved))
    assert (
        reuse_cells(select(expand(OTHER), ONLY), OTHER, prepare(OTHER, tmp_path / "a"), [legacy])
        == {}
    )
    original = dataclasses.replace(OTHER, recipe="original")
    grid = prepare(original, tmp_path / "b")
    assert sorted(reuse_cells(select(expand(original), ONLY), original, grid, [legacy])) == sorted(
        [TRAIN, ACCURACY]
    )


def test_same_cells_of_another_spec_are_copied_with_their_run_and_give_its_results(
    source, tmp_path
):
    out = tmp_path / "other"
    outcome = run_grid(
        OTHER, out, RunOptions(workers=2, only=ONLY, reuse=(str(source),)), on_finish=write_report
    )
    assert outcome["done"] == [] and sorted(outcome["reused"]) == sorted([TRAIN, ACCURACY])
    mine, theirs = GridDir(out), GridDir(source)
    for cid in (TRAIN, ACCURACY):
        r = mine.result(cid)
        assert r.pop("reused_from") == os.path.relpath(source, out)
        assert r == theirs.result(cid)
        assert mine.state(cid)["status"] == "done"
    assert (out / "runs" / TRAIN / "model_2.pt").is_file()  # later cells can read the run
    assert (mine.cell_dir(ACCURACY) / "accuracy.json").is_file()
    assert "cells copied from other grids" in (out / "report.md").read_text()
    # a rerun finds them done: nothing runs, nothing is copied again
    again = run_grid(OTHER, out, RunOptions(workers=2, only=ONLY, reuse=(str(source),)))
    assert again["done"] == [] and sorted(again["skipped"]) == sorted([TRAIN, ACCURACY])


def test_another_command_or_a_dependency_done_elsewhere_is_not_copied(source, tmp_path):
    # the train cell at another size is another command, and its accuracy cell follows it
    longer = dataclasses.replace(OTHER, train={"trace": Size(8, 4)})
    grid = prepare(longer, tmp_path / "longer")
    cells = select(expand(longer), ONLY)
    assert reuse_cells(cells, longer, grid, [source]) == {}
    assert grid.result(TRAIN) is None and not (tmp_path / "longer/runs").exists()
    # the same train command, but this grid's own train result: its accuracy is not taken
    grid = prepare(OTHER, tmp_path / "own")
    own = GridDir(source).result(TRAIN)
    grid.cell_dir(TRAIN).mkdir(parents=True)
    grid.result_path(TRAIN).write_text(json.dumps(own))
    assert reuse_cells(select(expand(OTHER), ONLY), OTHER, grid, [source]) == {}
    assert grid.result(ACCURACY) is None
    # a run cell whose source lost its checkpoints (a clean clone of committed results)
    bare = tmp_path / "bare"
    bare_grid = prepare(SMOKE, bare)
    for cid in (TRAIN, ACCURACY):
        bare_grid.cell_dir(cid).mkdir(parents=True)
        bare_grid.result_path(cid).write_text(json.dumps(GridDir(source).result(cid)))
    grid = prepare(OTHER, tmp_path / "from-bare")
    assert reuse_cells(select(expand(OTHER), ONLY), OTHER, grid, [bare]) == {}


def test_a_reuse_that_is_not_another_grid_stops_before_anything_is_written(source, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(GridError, match="is not a grid directory"):
        run_grid(OTHER, out, RunOptions(only=ONLY, reuse=(str(tmp_path / "missing"),)))
    with pytest.raises(GridError, match="the grid being run"):
        run_grid(SMOKE, source, RunOptions(only=ONLY, reuse=(str(source),)))
    assert not out.exists()
