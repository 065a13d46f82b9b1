"""The phases: what each builds and freezes, new runs' configs, and config.json files written
before the phases became a module still load."""

import json

import pytest

from oscar.rl.config import TrainConfig, config_from_dict, config_to_dict, quick_pretrain_dynamics
from oscar.rl.phases import (
    PHASES,
    PRETRAIN_TASK,
    build_dynamics,
    finetune_config,
    get_phase,
    run_config,
)
from oscar.rl.runs import CONFIG_FILE, RunError

# a finetune run's config.json as the code before this module wrote it (values of a real run)
OLD_CONFIG_JSON = """{"task": "trace", "distribution": "finetune", "controller": "oscar",
 "num_envs": 4, "iterations": 1, "seed": 0,
 "ppo": {"num_steps_per_env": 1024, "num_learning_epochs": 4, "num_mini_batches": 8,
  "learning_rate": 0.0003, "schedule": "adaptive", "desired_kl": 0.016, "gamma": 0.99,
  "lam": 0.95, "clip_param": 0.2, "value_loss_coef": 1.0, "entropy_coef": 0.0,
  "max_grad_norm": 1.0, "use_clipped_value_loss": false, "actor_hidden_dims": [256, 128, 64],
  "critic_hidden_dims": [256, 128, 64], "activation": "elu", "init_std": 1.0,
  "obs_normalization": true, "save_interval": 50},
 "dynamics": {"residual": "multiplicative", "extrinsics": true, "freeze_base": true,
  "lr": 0.0001, "normalize_joints": true, "max_samples": 512, "velocity_mask_scale": 10.0},
 "pretrained": null, "phase": "finetune", "init_from": "runs/oscar_pre",
 "run_dir": "runs/oscar_pre/finetune_finetune", "torch_threads": 1, "video_every": 0}"""


def test_an_old_config_json_loads_with_its_phase():
    cfg = config_from_dict(json.loads(OLD_CONFIG_JSON))
    assert get_phase(cfg.phase) is PHASES["finetune"]
    assert cfg.ppo.actor_hidden_dims == (256, 128, 64) and cfg.dynamics.max_samples == 512
    assert config_from_dict(config_to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match=r"unknown phase 'tune'; valid: \['pretrain', 'train'"):
        get_phase("tune")


def test_what_each_phase_builds_and_freezes():
    base = dict(task="trace", controller="oscar")
    model, learner = build_dynamics(
        TrainConfig(task=PRETRAIN_TASK, controller="oscar", phase="pretrain")
    )
    assert model.residual is None and model.encoder is None and learner is not None
    assert all(p.requires_grad for p in model.base.parameters())
    # no pretrained base: the "no pretraining" ablation trains the base with the residual
    model, learner = build_dynamics(TrainConfig(**base))
    assert model.residual is not None and model.encoder is not None
    assert all(p.requires_grad for p in model.base.parameters())
    # a finetune run keeps the base frozen (its model comes from the trained run)
    model, _ = build_dynamics(TrainConfig(**base, phase="finetune", init_from="x"))
    assert not any(p.requires_grad for p in model.base.parameters())
    # residual "none" with a frozen base: nothing to train, no learner
    cfg = TrainConfig(**base, phase="finetune", init_from="x")
    cfg.dynamics.residual = "none"
    model, learner = build_dynamics(cfg)
    assert model.residual is None and learner is None
    assert build_dynamics(TrainConfig(task="trace", controller="osc")) == (None, None)


def test_new_run_configs(tmp_path):
    pre = run_config("quick", PRETRAIN_TASK, seed=3)
    assert (pre.phase, pre.task, pre.controller, pre.seed) == ("pretrain", "pretrain", "oscar", 3)
    assert pre.dynamics == quick_pretrain_dynamics()  # the quick preset's pretraining learner
    assert pre.distribution == "workspace"
    train = run_config("quick", "trace", controller="osc")
    assert (train.phase, train.controller) == ("train", "osc")
    (tmp_path / CONFIG_FILE).write_text(json.dumps(config_to_dict(train)))
    tune = finetune_config(tmp_path, "zero_shot", num_envs=4, iterations=3)
    assert (tune.phase, tune.distribution, tune.init_from) == (
        "finetune",
        "zero_shot",
        str(tmp_path),
    )
    assert (tune.ppo.num_steps_per_env, tune.ppo.num_mini_batches) == (1024, 8)
    assert tune.run_dir == str(tmp_path / "finetune_zero_shot") and tune.pretrained is None


def test_each_phase_refuses_what_is_not_its_own():
    with pytest.raises(RunError, match="finetune run starts from a trained run"):
        get_phase("finetune").check(TrainConfig(phase="finetune"))
    with pytest.raises(RunError, match="init_from is where a finetune run starts"):
        get_phase("train").check(TrainConfig(init_from="runs/x"))
    with pytest.raises(RunError, match="from scratch"):
        get_phase("pretrain").check(TrainConfig(phase="pretrain", pretrained="runs/p"))
