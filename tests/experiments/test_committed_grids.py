"""The grids committed under docs/results still load, run and report as they did: their
registered specs (pinned to the exact gravity and the original's PPO their cells ran with) are
the specs they saved, make every committed cell's command again (so that a rerun resumes, and
`--reuse` copies, exactly those cells), size every run at the env steps it ran, and the report
built now is the committed report.md with new sections and lines added, nothing of it changed
or dropped."""

import shlex
from pathlib import Path

import pytest

from oscar.experiments.analysis.report import build_report
from oscar.experiments.analysis.results import Results
from oscar.experiments.scheduler.griddir import prepare
from oscar.experiments.scheduler.kinds import command, env_steps
from oscar.experiments.scheduler.reuse import normalized_command
from oscar.experiments.specs import get_spec, spec_to_dict
from oscar.rl.config import PPOConfig

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"
GRIDS = sorted(p.parent.name for p in RESULTS.glob("*/grid.json"))
NEW_SECTIONS = ("## Per episode", "## Convergence")
NEW_LINES = (
    "- the torque baselines' gravity compensation: ",
    "- train runs on the `original` recipe",
    "cells_not_converged = ",
)


def test_the_committed_grids_are_found():
    assert {"trace-cpu", "pour-cpu", "push-cpu", "ablation-trace-cpu"} <= set(GRIDS)


def _recorded_root(shell: str, run: str) -> str:
    """The grid directory a recorded command ran in: its word that ends with the cell's run."""
    word = next(w for w in shlex.split(shell) if w.endswith("/" + run))
    return word[: -len(run) - 1]


@pytest.mark.parametrize("name", GRIDS)
def test_the_registered_spec_makes_the_committed_cells_again(name):
    res = Results(RESULTS / name)
    spec = get_spec(res.spec.name)
    if "baseline_gravity" not in res.data["spec"]:  # saved before the field: ran with exact
        assert spec.baseline_gravity == res.spec.baseline_gravity == "exact"
    ours, saved = spec_to_dict(spec), spec_to_dict(res.spec)
    assert {k: v for k, v in ours.items() if k != "description"} == {
        k: v for k, v in saved.items() if k != "description"
    }
    prepare(spec, RESULTS / name)  # a rerun of the spec into its grid is accepted
    checked = 0
    for cell in res.cells:
        r = res.results.get(cell.id)
        if r is None:
            continue
        mine = command(cell, spec, res.grid, threads=1, resume=False).shell()
        recorded = r["command"]
        root = Path(_recorded_root(recorded, cell.run))
        assert normalized_command(recorded, root, res.spec.recipe) == (
            normalized_command(mine, res.grid.root, spec.recipe)
        ), cell.id
        checked += 1
    assert checked == len(res.results) > 0
    gravity = [c for c in res.cells if c.kind == "train" and spec.gravity(c.variant)]
    if name == "trace-cpu":  # its torque baselines: now with the flag their runs had by default
        assert len(gravity) == 9
        c = gravity[0]
        argv = command(c, spec, res.grid, threads=1, resume=False).argv
        assert argv[argv.index("--baseline-gravity") + 1] == "exact"


@pytest.mark.parametrize("name", GRIDS)
def test_the_committed_grids_train_runs_take_the_ppo_they_ran_with(name, monkeypatch):
    """A grid saved before specs had a recipe, when `--preset quick` trained on the original's
    PPO, reads the `original` recipe, the registered spec has it, and each train command passes
    it; a grid saved with a recipe passes that one. `oscar train` parses the command into that
    recipe's PPO and the sizes the run logged."""
    from oscar.cli import main
    from oscar.rl.recipes import apply_recipe, get_recipe

    res = Results(RESULTS / name)
    saved = res.data["spec"]
    spec = get_spec(res.spec.name)
    if "recipe" not in saved:  # saved before the field: the quick preset's PPO of then
        assert saved["preset"] == "quick"
        assert res.spec.recipe == spec.recipe == "original"
    assert res.spec.recipe == spec.recipe is not None
    got = []
    monkeypatch.setattr("oscar.rl.runner.train", lambda cfg: got.append(cfg))
    train = next(c for c in res.cells if c.kind == "train" and c.id in res.results)
    argv = command(train, spec, res.grid, threads=1, resume=False).argv
    assert argv[argv.index("--recipe") + 1] == spec.recipe
    main(list(argv))
    (cfg,) = got
    assert cfg.ppo == apply_recipe(cfg, get_recipe(spec.recipe)).ppo
    if spec.recipe == "original":
        assert cfg.ppo == PPOConfig()  # 32 steps per env, lr 3e-4, discount 0.99, no entropy
    ran = res.results[train.id]
    assert cfg.iterations == ran["iterations"]
    assert (
        cfg.num_envs * cfg.ppo.num_steps_per_env * cfg.iterations == (ran["curve"][-1]["env_steps"])
    )


@pytest.mark.parametrize("name", GRIDS)
def test_the_scheduler_sizes_each_committed_run_at_the_env_steps_it_ran(name):
    """Each run cell's env steps (`env_steps`: envs x iterations x its phase's rollout) are
    those its training log counted at its last iteration."""
    res = Results(RESULTS / name)
    spec = get_spec(res.spec.name)
    kinds = set()
    for cell in res.cells:
        r = res.results.get(cell.id)
        if r is None or not r.get("curve"):
            continue
        assert env_steps(spec, cell) == r["curve"][-1]["env_steps"], cell.id
        kinds.add(cell.kind)
    pretrains = {"pretrain"} & {c.kind for c in res.cells}  # none where no variant is pretrained
    assert pretrains | {"train"} <= kinds


def _sections(text: str) -> list[str]:
    """The report's lines without the new sections and lines, and without the learning curves
    (a report built without figures has none)."""
    out, skip = [], False
    for line in text.splitlines():
        if line.startswith("## "):
            skip = line.startswith((*NEW_SECTIONS, "## Learning curves"))
        if skip or line.startswith(NEW_LINES) or ", zero-shot, best first: ours " in line:
            continue
        if line or (out and out[-1]):  # the blank line before a dropped section once
            out.append(line)
    return out


@pytest.mark.parametrize("name", GRIDS)
def test_the_committed_report_is_rebuilt_with_only_new_sections(name):
    committed = (RESULTS / name / "report.md").read_text()
    text, heads = build_report(RESULTS / name, figures=False)
    assert _sections(text) == _sections(committed)
    assert all(s in text for s in NEW_SECTIONS) and "cells_not_converged" in heads
    spec = Results(RESULTS / name).spec
    if any(spec.gravity(v) for v in spec.controllers):  # the torque baselines' gravity is said
        assert "- the torque baselines' gravity compensation: " in text
    recipe = f"- train runs on the `{spec.recipe}` recipe (`oscar.rl.recipes`)"
    assert recipe in text  # and the PPO
