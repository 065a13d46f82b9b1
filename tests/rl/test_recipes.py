"""PPO recipes and the PPO options of the command line: every recipe is a run that trains, the
options land in the run's saved config, and a resumed run refuses PPO settings other than its
own (the ranges: tests/rl/test_ranges.py)."""

import dataclasses
import json

import pytest

from oscar.cli import main
from oscar.errors import UserError
from oscar.rl.config import PPOConfig, preset, to_rsl_rl_dict
from oscar.rl.phases import PRETRAIN_TASK, run_config
from oscar.rl.recipes import (
    CPU,
    CPU_NUM_ENVS,
    PLAYGROUND,
    apply_recipe,
    get_recipe,
    recipe_label,
    recipe_names,
)
from oscar.rl.runner import check_config
from oscar.rl.runs import load_config

ORIGINAL_PPO = {
    "num_steps_per_env": 32,
    "num_learning_epochs": 4,
    "num_mini_batches": 4,
    "learning_rate": 3e-4,
    "schedule": "adaptive",
    "desired_kl": 0.016,
    "gamma": 0.99,
    "lam": 0.95,
    "clip_param": 0.2,
    "value_loss_coef": 1.0,
    "entropy_coef": 0.0,
    "max_grad_norm": 1.0,
    "use_clipped_value_loss": False,
    "actor_hidden_dims": (256, 128, 64),
    "critic_hidden_dims": (256, 128, 64),
    "activation": "elu",
    "init_std": 1.0,
    "obs_normalization": True,
    "save_interval": 50,
}
"""The original's PPO (docs/oscar-original.md section 5), written out."""

CPU_PPO = {
    **ORIGINAL_PPO,
    "num_steps_per_env": 16,
    "learning_rate": 5e-4,
    "entropy_coef": 5e-3,
    "gamma": 0.97,
}
"""The `cpu` recipe's PPO (docs/results/recipe-sweep/), written out."""

QUICK_PRETRAIN = {
    "task": "pretrain",
    "distribution": "workspace",
    "controller": "oscar",
    "num_envs": 256,
    "backend": "cpu",
    "device": None,
    "iterations": 100,
    "seed": 1,
    "ppo": ORIGINAL_PPO,
    "dynamics": {
        "residual": "multiplicative",
        "extrinsics": True,
        "freeze_base": True,
        "lr": 3e-3,
        "normalize_joints": True,
        "max_samples": 512,
        "steps_per_minibatch": 4,
        "lr_decay": True,
        "final_lr_fraction": 0.01,
        "shards": 1,
        "velocity_mask_scale": 10.0,
        "sample_state": None,
    },
    "pretrained": None,
    "phase": "pretrain",
    "init_from": None,
    "run_dir": None,
    "torch_threads": 1,
    "update_threads": None,
    "dynamics_thread": True,
    "video_every": 0,
    "logger": "tensorboard",
    "baseline_gravity": "links",
    "mask_payload_contacts": False,
}
"""`oscar pretrain --preset quick`'s config as it was before the preset's task phase took the
`cpu` recipe, field by field: what models/pretrain and models/pretrain_arm were trained with."""


def test_the_quick_presets_pretraining_is_what_it_was_field_by_field():
    assert dataclasses.asdict(run_config("quick", PRETRAIN_TASK)) == QUICK_PRETRAIN
    assert dataclasses.asdict(preset("quick", phase="pretrain").ppo) == ORIGINAL_PPO


def test_the_quick_presets_task_phase_is_the_cpu_recipe_at_the_same_env_steps():
    """The task phase trains on the `cpu` recipe, 120 iterations of 256 x 16 steps: the env
    steps of the 60 iterations of 256 x 32 it had on the original's PPO; everything else is
    what it was (the task phase's dynamics learner among it)."""
    cfg = run_config("quick", "trace", controller="oscar")
    assert dataclasses.asdict(cfg.ppo) == CPU_PPO
    assert (cfg.num_envs, cfg.iterations) == (256, 120)
    assert cfg.num_envs * cfg.ppo.num_steps_per_env * cfg.iterations == 256 * 32 * 60
    cpu = get_recipe("cpu")
    assert (cfg.num_envs, cfg.ppo) == (cpu.num_envs, cpu.ppo)
    rest = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("ppo", "iterations")}
    expected_dynamics = {
        **QUICK_PRETRAIN["dynamics"],
        "lr": 1e-4,
        "steps_per_minibatch": 1,
        "lr_decay": False,
    }
    assert rest == {
        **{k: v for k, v in QUICK_PRETRAIN.items() if k not in ("ppo", "iterations")},
        "task": "trace",
        "distribution": "train",
        "phase": "train",
        "dynamics": expected_dynamics,
    }


def test_the_paper_preset_keeps_the_originals_ppo_in_every_phase():
    for phase in ("pretrain", "train", "finetune"):
        for task in ("trace", "pour"):
            cfg = preset("paper", task=task, phase=phase)
            assert dataclasses.asdict(cfg.ppo) == ORIGINAL_PPO, (phase, task)
            assert cfg.num_envs == 2048


def test_original_is_the_originals_ppo_and_quick_a_name_of_committed_results_alone():
    original = get_recipe("original")
    assert (original.num_envs, dataclasses.asdict(original.ppo)) == (256, ORIGINAL_PPO)
    pre = preset("quick", phase="pretrain")
    assert (original.num_envs, original.ppo) == (pre.num_envs, pre.ppo)
    assert "quick" not in recipe_names()
    with pytest.raises(UserError, match=r"recipe 'quick' is now 'original' \(the original's PPO"):
        get_recipe("quick")
    assert (recipe_label("quick"), recipe_label("cpu"), recipe_label("x")) == (
        "original",
        "cpu",
        "x",
    )


def test_playground_differs_from_the_original_in_its_six():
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
    with pytest.raises(
        UserError, match=r"unknown recipe 'fast'; valid: \['original', 'playground', 'cpu'\]"
    ):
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
        (["--recipe", "original"], "--recipe original (the run's ppo.num_steps_per_env is 4)"),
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
