"""PPO recipes and the PPO options of the command line: every recipe is a run that trains, the
options land in the run's saved config, and a resumed run refuses PPO settings other than its
own (the ranges: tests/rl/test_ranges.py)."""

import dataclasses
import json

import pytest

from oscar.cli import main
from oscar.errors import UserError
from oscar.rl.config import PPOConfig, preset, to_rsl_rl_dict
from oscar.rl.recipes import (
    CPU,
    CPU_NUM_ENVS,
    PLAYGROUND,
    apply_recipe,
    get_recipe,
    recipe_names,
)
from oscar.rl.runner import check_config
from oscar.rl.runs import load_config


def test_quick_is_the_quick_preset_and_playground_differs_from_the_original_in_its_six():
    quick, cfg = get_recipe("quick"), preset("quick", task="trace")
    assert (quick.num_envs, quick.ppo) == (cfg.num_envs, cfg.ppo) == (256, PPOConfig())
    play = get_recipe("playground").ppo
    changed = {
        f.name
        for f in dataclasses.fields(PPOConfig)
        if getattr(play, f.name) != getattr(PPOConfig(), f.name)
    }
    assert changed == set(PLAYGROUND) and (play.num_steps_per_env, play.gamma) == (16, 0.97)
    assert (
        play.num_learning_epochs,
        play.num_mini_batches,
        play.learning_rate,
        play.entropy_coef,
    ) == (8, 8, 5e-4, 5e-3)
    with pytest.raises(UserError, match=r"unknown recipe 'fast'; valid: \['quick', 'playground'"):
        get_recipe("fast")


def test_cpu_differs_from_the_original_in_its_fields_alone():
    cpu = get_recipe("cpu")
    changed = {
        f.name
        for f in dataclasses.fields(PPOConfig)
        if getattr(cpu.ppo, f.name) != getattr(PPOConfig(), f.name)
    }
    assert changed == {k for k, v in CPU.items() if v != getattr(PPOConfig(), k)}
    assert all(getattr(cpu.ppo, k) == v for k, v in CPU.items())
    assert cpu.num_envs == CPU_NUM_ENVS


@pytest.mark.parametrize("name", recipe_names())
def test_every_recipe_is_a_valid_config_of_every_preset(name):
    for preset_name in ("quick", "paper"):
        base = dataclasses.replace(preset(preset_name, task="pour"), ppo=PPOConfig(save_interval=7))
        cfg = apply_recipe(base, get_recipe(name))
        check_config(cfg)
        assert cfg.ppo.save_interval == 7 and cfg.iterations == base.iterations
        assert cfg.dynamics == base.dynamics and cfg.backend == base.backend
        algorithm = to_rsl_rl_dict(cfg)["algorithm"]
        assert algorithm["learning_rate"] == get_recipe(name).ppo.learning_rate


def _train(run, *options):
    main(
        [
            "train",
            "--iterations",
            "1",
            "--num-envs",
            "4",
            "--logger",
            "none",
            "--run-dir",
            str(run),
            *options,
        ]
    )
    return json.loads((run / "config.json").read_text())


def test_the_command_lines_recipe_and_ppo_options_are_the_runs_saved_config(tmp_path):
    saved = _train(
        tmp_path / "run",
        "--recipe",
        "playground",
        "--ppo.learning-rate",
        "1e-3",
        "--ppo.num-steps-per-env",
        "8",
        "--ppo.actor-hidden-dims",
        "64",
        "32",
        "--ppo.schedule",
        "fixed",
        "--ppo.obs-normalization",
        "False",
    )
    expected = dataclasses.replace(
        get_recipe("playground").ppo,
        learning_rate=1e-3,
        num_steps_per_env=8,
        actor_hidden_dims=(64, 32),
        schedule="fixed",
        obs_normalization=False,
    )
    assert saved["num_envs"] == 4  # --num-envs in place of the recipe's 256
    assert load_config(tmp_path / "run").ppo == expected
    records = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert records[0]["env_steps"] == 4 * 8 and records[0]["learning_rate"] == 1e-3


def test_a_resume_refuses_another_ppo_setting_and_takes_the_runs_own(tmp_path, capsys):
    run = tmp_path / "run"
    _train(run, "--ppo.gamma", "0.9", "--ppo.num-steps-per-env", "4")
    config = (run / "config.json").read_text()
    resume = ["train", "--resume", "--run-dir", str(run), "--iterations", "2"]
    for given, says in (
        (["--ppo.gamma", "0.95"], "not --ppo.gamma 0.95 (the run's ppo.gamma is 0.9)"),
        (["--recipe", "quick"], "--recipe quick (the run's ppo.num_steps_per_env is 4)"),
        (
            ["--ppo.learning-rate", "0"],
            "ppo.learning_rate (--ppo.learning-rate) must be a number > 0 and <= 1, got 0.0",
        ),
    ):
        with pytest.raises(SystemExit) as stop:
            main([*resume, *given])
        assert stop.value.code == 2 and says in capsys.readouterr().err
        assert (run / "config.json").read_text() == config and not (run / "model_1.pt").exists()
    main([*resume, "--ppo.gamma", "0.9"])  # its own value: accepted, and the run continues
    assert (run / "model_1.pt").is_file() and load_config(run).ppo.gamma == 0.9
