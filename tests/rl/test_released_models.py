"""The policies committed under models/: intact (their checksum), loadable without the runs they
came from, and trained: each tracks trace's training circles well within what an untrained
policy does, with the deterministic policy of one full episode."""

import dataclasses
import hashlib
import json
import re
import shlex
from pathlib import Path

import pytest

from oscar.experiments.variants import reads_baseline_gravity
from oscar.rl.evaluate import evaluate
from oscar.rl.runs import RELEASED_MODEL, load_config

MODELS = Path(__file__).resolve().parents[2] / "models"
RELEASED = ("trace_osc", "trace_oscar")
TRAINED_MM = 40.0
"""mm: a bound on a trained policy's mean tracking error on one train circle; an untrained
policy's is several hundred mm (the demo's first iterations)."""

pytestmark = pytest.mark.skipif(
    not (MODELS / "trace_osc").is_dir(), reason="no models/ folder (an installed package)"
)


@pytest.mark.parametrize("name", RELEASED)
def test_released_model_is_intact_and_self_contained(name):
    folder = MODELS / name
    release = json.loads((folder / "release.json").read_text())
    model = (folder / RELEASED_MODEL).read_bytes()
    assert hashlib.sha256(model).hexdigest() == release["model_sha256"]
    assert len(model) < 4e6  # a few MB at most
    cfg = load_config(folder)
    assert cfg.pretrained is None and cfg.task == "trace"  # needs no other run
    assert (folder / "versions.json").is_file() and (folder / "COMMAND").is_file()


def _commands(text: str) -> list[list[str]]:
    """The `oscar pretrain|train` commands a COMMAND file names, in order (joined by `&&`, or
    in a "(the same run as: ...)" note), each as its argument list."""
    return [shlex.split(c)[1:] for c in re.findall(r"oscar (?:pretrain|train) [^&()]*", text)]


@pytest.mark.parametrize("name", ("pretrain", "pretrain_arm", *RELEASED))
def test_each_released_command_makes_the_config_it_was_trained_with(name, tmp_path, monkeypatch):
    """The COMMAND of each released folder, parsed by today's `oscar`, makes the run's saved
    config: its PPO (the original's: the released policies name the `original` recipe, the
    quick preset's PPO when they were trained; pretraining still has it), sizes, task,
    distribution and dynamics learner, and the released OSC's gravity compensation (MuJoCo's
    exact gravity, `--baseline-gravity exact`, the default when it was trained)."""
    from oscar.cli import main

    got = []
    monkeypatch.setattr("oscar.rl.runner.train", lambda cfg: got.append(cfg))
    monkeypatch.chdir(tmp_path)  # the commands' run directories are not made
    commands = _commands((MODELS / name / "COMMAND").read_text())
    assert commands
    for argv in commands:
        main(argv)
    cfg, saved = got[-1], load_config(MODELS / name)
    assert dataclasses.asdict(cfg.ppo) == dataclasses.asdict(saved.ppo)
    assert saved.ppo.num_steps_per_env == 32 and saved.ppo.learning_rate == 3e-4
    for field in ("task", "distribution", "controller", "num_envs", "iterations", "seed", "phase"):
        assert getattr(cfg, field) == getattr(saved, field), field
    assert cfg.dynamics == saved.dynamics
    if reads_baseline_gravity(saved.controller):  # trained before "links": MuJoCo's exact gravity
        assert cfg.baseline_gravity == saved.baseline_gravity == "exact"
    if name in RELEASED:
        assert "--recipe original" in (MODELS / name / "COMMAND").read_text()


@pytest.mark.parametrize("name", RELEASED)
def test_released_model_evaluates_as_a_trained_policy(name, tmp_path):
    before = sorted(p.name for p in (MODELS / name).iterdir())
    result = evaluate(
        MODELS / name, "train", episodes=1, num_envs=1, eval_file=tmp_path / "eval.json"
    )
    assert result["tracking_error_mm"]["mean"] < TRAINED_MM
    assert (tmp_path / "eval.json").is_file()
    assert sorted(p.name for p in (MODELS / name).iterdir()) == before  # the folder untouched


@pytest.mark.slow
def test_released_osc_evaluates_to_its_committed_numbers(tmp_path):
    """The committed train evaluation of the released OSC (docs/results/released/osc_eval.json:
    40 episodes on 4 envs, the run's seed) comes out again with the default seed, and its
    per-episode record averages to it. (Its zero-shot episodes, with the heavy ball rolling
    freely, are chaotic: there the code before the per-episode record gave 30.994 mm on the
    machine that gives 7.884 mm here, against the committed 30.998.)"""
    distribution = "train"
    committed = json.loads((MODELS.parent / "docs/results/released/osc_eval.json").read_text())
    result = evaluate(
        MODELS / "trace_osc",
        distribution,
        episodes=40,
        num_envs=4,
        eval_file=tmp_path / "eval.json",
    )
    for key in ("tracking_error_mm", "tracking_rms_mm", "return"):
        assert result[key]["mean"] == pytest.approx(committed[distribution][key]["mean"], rel=1e-6)
        per_episode = result["per_episode"]["metrics"][key]
        assert sum(per_episode) / 40 == pytest.approx(result[key]["mean"], rel=1e-6)


V2_RELEASED = (
    "trace_v2_osc",
    "trace_v2_oscar",
    "pour_v2_osc",
    "pour_v2_oscar",
    "push_v2_osc",
    "push_v2_oscar",
)
"""Seed 1's OSC and OSCAR of the trace-cpu-v2, pour-cpu-v2 and push-cpu-v2 grids (the `cpu`
recipe, 1.5 M env steps on trace and pour, 7 M on push); `<task>_v2_pretrain` are the bases
those grids' OSCAR started from (the same command, run in three sessions: other bits). The push
policies are checked for their files and commands only: they reach the puck and do not push it
(docs/results/push-investigation.md, section 6), and their return over a few episodes does not
tell them from an untrained policy (8 train episodes: OSCAR 28, the initial policy 18)."""
V2_BASES = ("trace_v2_pretrain", "pour_v2_pretrain", "push_v2_pretrain")


@pytest.mark.parametrize("name", (*V2_RELEASED, *V2_BASES))
def test_v2_releases_are_intact_and_their_commands_make_their_configs(name, monkeypatch):
    """Each v2 folder's model matches its checksum and its COMMAND, parsed by today's `oscar`,
    makes its saved config: the grid's cell command (the `cpu` recipe's PPO for the policies,
    the original's for the base on the `arm` motion; the paper's link gravity for OSC)."""
    from oscar.cli import main
    from oscar.rl.recipes import apply_recipe, get_recipe

    folder = MODELS / name
    release = json.loads((folder / "release.json").read_text())
    assert (
        hashlib.sha256((folder / RELEASED_MODEL).read_bytes()).hexdigest()
        == (release["model_sha256"])
    )
    got = []
    monkeypatch.setattr("oscar.rl.runner.train", lambda cfg: got.append(cfg))
    monkeypatch.chdir(MODELS.parent)  # --pretrained models/<task>_v2_pretrain
    (argv,) = _commands((folder / "COMMAND").read_text())
    main(argv)
    cfg, saved = got[-1], load_config(folder)
    assert dataclasses.asdict(cfg.ppo) == dataclasses.asdict(saved.ppo)
    for field in ("task", "distribution", "controller", "num_envs", "iterations", "seed", "phase"):
        assert getattr(cfg, field) == getattr(saved, field), field
    assert cfg.dynamics == saved.dynamics
    if name in V2_RELEASED:
        assert saved.ppo == apply_recipe(saved, get_recipe("cpu")).ppo
        assert saved.num_envs * saved.ppo.num_steps_per_env * saved.iterations >= 1_500_000
    else:
        assert saved.distribution == "arm" and saved.iterations == 300
    if reads_baseline_gravity(saved.controller):
        assert cfg.baseline_gravity == saved.baseline_gravity == "links"


@pytest.mark.parametrize("name", ("trace_v2_osc", "trace_v2_oscar"))
def test_v2_release_evaluates_as_a_trained_policy(name, tmp_path):
    result = evaluate(
        MODELS / name, "train", episodes=1, num_envs=1, eval_file=tmp_path / "eval.json"
    )
    assert result["tracking_error_mm"]["mean"] < TRAINED_MM


POURS = 0.15
"""A bound on the fill fraction of a policy that pours, over 8 episodes: an untrained policy
spills every ball (0); pour-cpu-v2's seed-1 OSC and OSCAR fill 0.26-0.36 of the train balls."""


def test_pour_v2_releases_pour_and_only_oscar_pours_the_heavier_zero_shot_balls(tmp_path):
    """pour-cpu-v2's seed-1 OSC pours on its train distribution; on the zero-shot one (twice the
    balls at the heaviest train density, a heavier pitcher, joints out of the train ranges) its
    links-only gravity compensation leaves the payload to the policy and it spills, while OSCAR,
    whose model is learned on the arm with its payload, still pours (the grid's cells: 1.25 %
    against 27.5 % over 32 episodes). One batch of 8 episodes each."""

    def fill(name: str, distribution: str) -> float:
        result = evaluate(
            MODELS / name,
            distribution,
            episodes=8,
            num_envs=8,
            eval_file=tmp_path / f"{name}_{distribution}.json",
        )
        return result["fill_fraction"]["mean"]

    assert fill("pour_v2_osc", "train") > POURS
    assert fill("pour_v2_osc", "zero_shot") < POURS / 2
    assert fill("pour_v2_oscar", "zero_shot") > POURS
