"""Training runs: every controller trains, OSCAR's frozen base stays frozen, resume is exact,
eval writes its metric, configs round-trip, and bad requests fail clearly."""

import dataclasses
import json

import pytest
import torch

from oscar.controllers import controller_names
from oscar.rl.config import (
    PPOConfig,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    preset,
    to_rsl_rl_dict,
)
from oscar.rl.evaluate import evaluate
from oscar.rl.ppo import OscarPPO
from oscar.rl.runner import build_run, train
from oscar.rl.runs import RunError, latest_checkpoint, load_config

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=2, save_interval=1)


def tiny(tmp_path, name: str, **kw) -> TrainConfig:
    base = dict(task="trace", num_envs=4, iterations=2, ppo=TINY, run_dir=str(tmp_path / name))
    return TrainConfig(**{**base, **kw})


@pytest.mark.parametrize("controller", controller_names())
def test_two_iteration_smoke_run_for_every_controller(tmp_path, controller):
    run = train(tiny(tmp_path, controller, controller=controller))
    records = json.loads((run / "metrics.json").read_text())
    assert [r["iteration"] for r in records] == [0, 1]
    assert all(torch.isfinite(torch.tensor(r["loss/surrogate"])) for r in records)
    state = torch.load(latest_checkpoint(run), weights_only=False)
    assert state["iterations_done"] == 2 and "env" in state
    assert ("dynamics_learner" in state) == (controller == "oscar")
    assert (run / "config.json").is_file() and (run / "versions.json").is_file()


def test_pretrain_then_frozen_base_is_bit_for_bit_unchanged_while_the_residual_learns(tmp_path):
    pre = train(tiny(tmp_path, "pre", task="pretrain", controller="oscar", phase="pretrain"))
    base = torch.load(latest_checkpoint(pre), weights_only=False)["dynamics_learner"]["model"]
    run = train(tiny(tmp_path, "oscar", controller="oscar", pretrained=str(pre)))
    after = torch.load(latest_checkpoint(run), weights_only=False)["dynamics_learner"]["model"]
    base_keys = [k for k in after if k.startswith("base.")]
    assert base_keys and all(torch.equal(after[k], base[k]) for k in base_keys)
    setup = build_run(load_config(run))  # the same architecture, fresh (untrained) residual
    fresh = setup.model.state_dict()
    residual = [k for k in after if k.startswith("residual.") and after[k].is_floating_point()]
    assert residual and any(not torch.equal(after[k], fresh[k]) for k in residual)


def test_resume_continues_bit_for_bit(tmp_path):
    full = train(tiny(tmp_path, "full", controller="oscar", iterations=4))
    half = train(tiny(tmp_path, "half", controller="oscar", iterations=2))
    resumed = train(dataclasses.replace(load_config(half), iterations=4), resume=True)
    a = torch.load(latest_checkpoint(full), weights_only=False)
    b = torch.load(latest_checkpoint(resumed), weights_only=False)
    assert a["iterations_done"] == b["iterations_done"] == 4
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, value in a[key].items():
            assert torch.equal(value, b[key][name]), (key, name)
    for name, value in a["dynamics_learner"]["model"].items():
        assert torch.equal(value, b["dynamics_learner"]["model"][name]), name
    assert (
        a["optimizer_state_dict"]["param_groups"][0]["lr"]
        == b["optimizer_state_dict"]["param_groups"][0]["lr"]
    )
    ra = json.loads((full / "metrics.json").read_text())
    rb = json.loads((resumed / "metrics.json").read_text())
    assert [r["iteration"] for r in rb] == [0, 1, 2, 3]
    assert ra[3]["loss/surrogate"] == rb[3]["loss/surrogate"]


def test_same_seed_reproduces_the_first_iterations(tmp_path):
    a = train(tiny(tmp_path, "a", controller="osc"))
    b = train(tiny(tmp_path, "b", controller="osc"))
    sa = torch.load(latest_checkpoint(a), weights_only=False)["actor_state_dict"]
    sb = torch.load(latest_checkpoint(b), weights_only=False)["actor_state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    c = train(tiny(tmp_path, "c", controller="osc", seed=2))
    sc = torch.load(latest_checkpoint(c), weights_only=False)["actor_state_dict"]
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)


def test_eval_writes_the_metric_of_the_requested_distribution(tmp_path):
    run = train(tiny(tmp_path, "ev", controller="osc_fixed"))
    summary = evaluate(run, "zero_shot", episodes=2, num_envs=2)
    table = json.loads((run / "eval.json").read_text())
    assert set(table) == {"zero_shot"} and table["zero_shot"]["episodes"] == 2
    assert summary["tracking_error_mm"]["mean"] > 0 and "return" in summary


def test_config_round_trip_through_the_run_directory(tmp_path):
    cfg = tiny(tmp_path, "cfg", controller="oscar")
    cfg = dataclasses.replace(cfg, dynamics=dataclasses.replace(cfg.dynamics, residual="additive"))
    run = train(cfg)
    assert load_config(run) == dataclasses.replace(cfg, run_dir=str(run))
    assert config_from_dict(config_to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match=r"unknown field TrainConfig.num_env; valid: \['task'"):
        config_from_dict({**config_to_dict(cfg), "num_env": 3})


def test_clear_errors(tmp_path):
    run = train(tiny(tmp_path, "e", controller="osc_fixed"))
    with pytest.raises(RunError, match="exists: pass --resume"):
        train(tiny(tmp_path, "e", controller="osc_fixed"))
    with pytest.raises(RunError, match="not an `oscar pretrain` run"):
        train(tiny(tmp_path, "p", controller="oscar", pretrained=str(run)))
    with pytest.raises(RunError, match="no config.json"):
        load_config(tmp_path)
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        preset("fast")
    with pytest.raises(RunError, match="valid"):
        evaluate(run, "ood", episodes=1)
    with pytest.raises(ValueError, match="unknown controller"):
        train(tiny(tmp_path, "x", controller="pid"))


def test_cli_reports_user_errors_in_one_line(tmp_path, capsys):
    from oscar.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--task", "stack", "--run-dir", str(tmp_path / "z")])
    assert exit_info.value.code == 2
    assert "unknown task 'stack'; valid:" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "train",
                "--controller",
                "oscar",
                "--dynamics-samples",
                "-1",
                "--run-dir",
                str(tmp_path / "y"),
            ]
        )
    assert exit_info.value.code == 2
    assert "(--dynamics-samples, 0 for all) must be an integer >= 1" in capsys.readouterr().err


def test_cli_keeps_the_presets_dynamics_settings_and_overrides_them_on_request(
    tmp_path, tiny_train
):
    """The quick preset subsamples the task phase's dynamics steps; --dynamics-samples 0 takes
    the whole minibatch; the residual switches edit the preset's config, not a fresh one."""

    quick = preset("quick", phase="train").dynamics
    assert (quick.max_samples, quick.normalize_joints) == (512, True)
    pre = preset("quick", phase="pretrain")
    assert (pre.distribution, pre.iterations) == ("workspace", 100)
    d = pre.dynamics
    assert (d.max_samples, d.steps_per_minibatch, d.lr, d.lr_decay) == (512, 4, 3e-3, True)
    paper = preset("paper").dynamics
    assert (paper.max_samples, paper.normalize_joints) == (None, False)
    # the paper preset keeps the original's online learner and pretraining motion
    paper_pre = preset("paper", phase="pretrain")
    assert paper_pre.distribution == "train"
    assert (paper_pre.dynamics.lr, paper_pre.dynamics.steps_per_minibatch) == (1e-4, 1)
    assert not paper_pre.dynamics.lr_decay
    for flags, expected in (
        ([], (512, True, "multiplicative")),
        (
            ["--dynamics-samples", "0", "--residual", "additive", "--normalize-dynamics", "False"],
            (None, False, "additive"),
        ),
    ):
        run = tmp_path / f"r{len(flags)}"
        tiny_train(run, "oscar", *flags)
        d = load_config(run).dynamics
        assert (d.max_samples, d.normalize_joints, d.residual) == expected


def test_rsl_rl_dict_is_fresh_and_uses_the_subclass():
    from rsl_rl.utils import resolve_callable

    cfg = TrainConfig()
    d1, d2 = to_rsl_rl_dict(cfg), to_rsl_rl_dict(cfg)
    d1["algorithm"]["learning_rate"] = 1.0
    assert d2["algorithm"]["learning_rate"] == 3e-4
    assert resolve_callable(d2["algorithm"]["class_name"]) is OscarPPO
