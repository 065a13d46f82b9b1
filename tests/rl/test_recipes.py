"""PPO recipes and the PPO options of the command line: every recipe is a run that trains, the
options land in the run's saved config, values out of range stop before any work naming the
field and its range, and a resumed run refuses PPO settings other than its own."""

import dataclasses
import json
import re

import pytest

from oscar.cli import PPOOptions, main
from oscar.errors import UserError
from oscar.options import field_docstrings
from oscar.rl.config import PPOConfig, preset, to_rsl_rl_dict
from oscar.rl.recipes import (
    CPU,
    CPU_NUM_ENVS,
    PLAYGROUND,
    PPO_VALID,
    apply_recipe,
    check_ppo,
    check_ppo_value,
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


def test_every_ppo_field_has_a_range_its_default_meets_and_an_option_with_its_docstring():
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    assert set(PPO_VALID) == fields
    assert {f.name for f in dataclasses.fields(PPOOptions)} == fields - {"save_interval"}
    check_ppo(PPOConfig(), num_envs=1)
    assert field_docstrings(PPOConfig)["gamma"] == "Discount (original 0.99)."
    assert all(field_docstrings(PPOConfig)[f] for f in fields)


@pytest.mark.parametrize(
    ("field", "good", "bad", "says"),
    [
        ("gamma", 1.0, 1.0001, "a number >= 0 and <= 1"),
        ("lam", 0.0, -0.1, "a number >= 0 and <= 1"),
        ("learning_rate", 1e-6, 0.0, "a number > 0 and <= 1"),
        ("entropy_coef", 0.0, -1e-3, "a number >= 0"),
        ("init_std", 1e-3, float("nan"), "a number > 0"),
        ("num_learning_epochs", 1, 0, "an integer >= 1"),
        ("num_steps_per_env", 16, 16.0, "an integer >= 1"),
        ("schedule", "fixed", "cosine", "one of ['adaptive', 'fixed']"),
        ("obs_normalization", False, 1, "one of [True, False]"),
        ("actor_hidden_dims", (8,), (), "one or more layer widths"),
        ("activation", "tanh", "sine", "an activation rsl_rl knows"),
    ],
)
def test_a_value_out_of_range_names_the_field_its_option_and_the_range(field, good, bad, says):
    check_ppo_value(field, good)
    option = "--ppo." + field.replace("_", "-")
    with pytest.raises(UserError, match=re.escape(f"ppo.{field} ({option}) must be {says}")):
        check_ppo_value(field, bad)
    with pytest.raises(UserError, match=r"at most the rollout's 8 samples \(num_envs 2 x"):
        check_ppo(PPOConfig(num_steps_per_env=4, num_mini_batches=9), num_envs=2)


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
