"""Released models: a run's checkpoint without training state, its config, versions and command;
the released directory evaluates to the run's numbers, also once the run and its pretraining
run are gone, and takes no further training; bad requests are one line."""

import dataclasses
import json
import shutil

import pytest
import torch

import oscar.rl.release
import oscar.rl.runner
from oscar.cli import main
from oscar.rl.config import PPOConfig, TrainConfig
from oscar.rl.evaluate import evaluate
from oscar.rl.phases import finetune_config, get_phase, pretrained_base
from oscar.rl.release import KEPT, release_run
from oscar.rl.runner import build_run, resume_run, train
from oscar.rl.runs import RELEASED_MODEL, RunError, latest_checkpoint, load_checkpoint
from oscar.tasks import task_config

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=2, save_interval=1)
EPISODE = 40
"""Policy steps of a trace episode in these tests (600 in the task), so an evaluation is quick."""


def short_episodes(task, distribution="train"):
    """The task's distribution with `EPISODE`-step episodes."""
    return dataclasses.replace(task_config(task, distribution), episode_length=EPISODE)


@pytest.fixture(autouse=True)
def _short_episodes(monkeypatch):
    monkeypatch.setattr(oscar.rl.runner, "task_config", short_episodes)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 1-iteration pretraining run, and 2-iteration OSC and OSCAR (from that base) trace runs,
    8 envs each."""
    root = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(oscar.rl.runner, "task_config", short_episodes)
        base = dict(num_envs=8, ppo=TINY)
        pre = train(
            TrainConfig(
                task="pretrain",
                controller="oscar",
                phase="pretrain",
                iterations=1,
                run_dir=str(root / "pre"),
                **base,
            )
        )
        osc = train(
            TrainConfig(
                task="trace", controller="osc", iterations=2, run_dir=str(root / "osc"), **base
            )
        )
        osr = train(
            TrainConfig(
                task="trace",
                controller="oscar",
                pretrained=str(pre),
                iterations=2,
                run_dir=str(root / "oscar"),
                **base,
            )
        )
    return {"pre": pre, "osc": osc, "oscar": osr}


def without_checkpoint_path(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "checkpoint"}


def test_the_released_checkpoint_keeps_the_weights_and_drops_the_training_state(runs, tmp_path):
    for name in ("osc", "oscar"):
        out = release_run(runs[name], tmp_path / name, command=f"oscar train --controller {name}")
        _, original = load_checkpoint(runs[name])
        released = torch.load(out / RELEASED_MODEL, weights_only=False)
        assert set(released) == set(KEPT) & set(original)
        assert "optimizer_state_dict" in original and "env" in original
        for key in ("actor_state_dict", "critic_state_dict"):
            assert released[key].keys() == original[key].keys()
            assert all(torch.equal(released[key][k], original[key][k]) for k in original[key])
        # the observation normalizers ride along with the actor and critic
        assert any("normalizer" in k for k in released["actor_state_dict"])
        if name == "oscar":
            learner, before = released["dynamics_learner"], original["dynamics_learner"]
            assert learner["optimizer"] is None and before["optimizer"] is not None
            assert all(torch.equal(learner["model"][k], v) for k, v in before["model"].items())
            assert learner["stats"].keys() == before["stats"].keys()
        config = json.loads((out / "config.json").read_text())
        assert config["pretrained"] is None and config["controller"] == name
        info = json.loads((out / "release.json").read_text())
        assert info["pretrained"] == (str(runs["pre"]) if name == "oscar" else None)
        assert info["iterations_done"] == 2 and info["env_steps"] == 2 * 4 * 8
        assert info["model_bytes"] == (out / RELEASED_MODEL).stat().st_size < 5e6
        versions = json.loads((runs[name] / "versions.json").read_text())
        assert json.loads((out / "versions.json").read_text()) == versions
        assert (out / "COMMAND").read_text() == f"oscar train --controller {name}\n"
        assert f"oscar train --controller {name}" in (out / "README.md").read_text()
        assert latest_checkpoint(out) == out / RELEASED_MODEL


def test_a_released_oscar_run_evaluates_as_its_run_once_the_runs_are_gone(runs, tmp_path):
    """The run and its pretraining run copied, the copy's config pointing at the copied base;
    the copies evaluated, released, deleted; the released directory's evaluation is the same."""
    pre, run = tmp_path / "pre", tmp_path / "run"
    shutil.copytree(runs["pre"], pre)
    shutil.copytree(runs["oscar"], run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "pretrained": str(pre)}))
    before = evaluate(run, "zero_shot", episodes=2, num_envs=2)
    assert (run / "eval.json").is_file()
    out = release_run(run, tmp_path / "released")
    assert json.loads((out / "eval.json").read_text())["zero_shot"]["episodes"] == 2
    shutil.rmtree(run)
    shutil.rmtree(pre)
    after = evaluate(out, "zero_shot", episodes=2, num_envs=2, eval_file=tmp_path / "e.json")
    assert without_checkpoint_path(after) == without_checkpoint_path(before)
    assert after["tracking_error_mm"]["mean"] > 0
    # eval_file: the released directory's own eval.json is left as released
    assert json.loads((out / "eval.json").read_text())["zero_shot"] == before
    assert json.loads((tmp_path / "e.json").read_text())["zero_shot"] == after


def test_a_released_osc_run_evaluates_as_its_run(runs, tmp_path):
    out = release_run(runs["osc"], tmp_path / "osc")
    a = evaluate(runs["osc"], "train", episodes=2, num_envs=2, eval_file=tmp_path / "a.json")
    b = evaluate(out, "train", episodes=2, num_envs=2)
    assert without_checkpoint_path(a) == without_checkpoint_path(b)
    assert json.loads((out / "eval.json").read_text())["train"] == b


def test_a_released_pretraining_run_is_a_base_to_train_from(runs, tmp_path):
    out = release_run(runs["pre"], tmp_path / "base")
    released, original = pretrained_base(out), pretrained_base(runs["pre"])
    assert released.keys() == original.keys()
    assert all(torch.equal(released[k], original[k]) for k in original)


def test_a_released_directory_takes_no_training(runs, tmp_path):
    out = release_run(runs["osc"], tmp_path / "osc")
    with pytest.raises(RunError, match="is a released model directory"):
        resume_run(out, 4)
    assert sorted(p.name for p in out.iterdir()) == [
        "COMMAND",
        "README.md",
        "config.json",
        "model.pt",
        "release.json",
        "versions.json",
    ]


def test_release_refuses_what_it_cannot_release(runs, tmp_path):
    bare = tmp_path / "bare"  # a run directory without checkpoints
    bare.mkdir()
    for name in ("config.json", "versions.json"):
        shutil.copy(runs["osc"] / name, bare / name)
    with pytest.raises(RunError, match=f"no checkpoint .* in {bare}"):
        release_run(bare, tmp_path / "out")
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("")
    with pytest.raises(RunError, match=f"{full} exists and is not empty"):
        release_run(runs["osc"], full)
    with pytest.raises(RunError, match="exists and is not empty"):
        release_run(runs["osc"], runs["osc"])
    with pytest.raises(RunError, match="is not a run directory: it has no config.json"):
        release_run(tmp_path / "missing", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_release_that_fails_midway_leaves_nothing(runs, tmp_path, monkeypatch):
    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(oscar.rl.release, "release_readme", fail)  # the last file written
    with pytest.raises(OSError, match="disk full"):
        release_run(runs["osc"], tmp_path / "models" / "osc")
    assert list((tmp_path / "models").iterdir()) == []


def test_the_cli_releases_and_evaluates_a_released_directory(runs, tmp_path, capsys):
    out = tmp_path / "models" / "trace_osc"
    main(["release", str(runs["osc"]), "--out", str(out), "--command", "oscar train"])
    line = capsys.readouterr().out
    assert f"released {runs['osc']} to {out}: " in line and "model.pt (0." in line
    main(
        [
            "eval",
            str(out),
            "--episodes",
            "1",
            "--num-envs",
            "1",
            "--eval-file",
            str(tmp_path / "e.json"),
        ]
    )
    printed = capsys.readouterr().out
    summary = json.loads(printed[printed.index("{\n") :])
    assert summary["checkpoint"] == str(out / RELEASED_MODEL) and summary["episodes"] == 1
    assert not (out / "eval.json").exists()
    for argv, says in (
        (["eval", str(tmp_path / "nowhere")], f"{tmp_path / 'nowhere'} is not a run directory"),
        (
            ["release", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")],
            "is not a run directory: it has no config.json",
        ),
        (["release", str(runs["osc"]), "--out", str(out)], f"{out} exists and is not empty"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and err.startswith("oscar: error: ") and says in err
        assert err.count("\n") == 1


def test_a_released_directory_is_a_finetune_source(runs, tmp_path):
    out = release_run(runs["oscar"], tmp_path / "oscar")
    cfg = finetune_config(out, "zero_shot", num_envs=2, iterations=1, run_dir=str(tmp_path / "ft"))
    runner = build_run(cfg).runner(cfg, log_dir=None)
    get_phase("finetune").start(runner, cfg)  # what a finetune run loads before its first step
    released = torch.load(out / RELEASED_MODEL, weights_only=False)
    actor = runner.alg.get_policy().state_dict()
    assert all(torch.equal(actor[k], v) for k, v in released["actor_state_dict"].items())
    model = runner.alg.dynamics_learner.model.state_dict()
    assert all(torch.equal(model[k], v) for k, v in released["dynamics_learner"]["model"].items())


def test_a_frozen_base_alone_is_released_with_its_pretrained_base(runs, tmp_path):
    """The base-only frozen ablation trains no model, so its checkpoints hold none: the release
    takes it from the pretraining run, and evaluates as the run does without it."""
    pre = tmp_path / "pre"
    shutil.copytree(runs["pre"], pre)
    cfg = TrainConfig(
        task="trace",
        controller="oscar",
        pretrained=str(pre),
        num_envs=8,
        iterations=1,
        ppo=TINY,
        run_dir=str(tmp_path / "frozen"),
    )
    cfg.dynamics = dataclasses.replace(cfg.dynamics, residual="none", extrinsics=False)
    run = train(cfg)
    assert "dynamics_learner" not in load_checkpoint(run)[1]
    before = evaluate(run, "zero_shot", episodes=1, num_envs=1)
    out = release_run(run, tmp_path / "released")
    base = torch.load(out / RELEASED_MODEL, weights_only=False)["dynamics_learner"]["model"]
    assert all(torch.equal(base[k], v) for k, v in pretrained_base(pre).items())
    shutil.rmtree(pre)
    after = evaluate(out, "zero_shot", episodes=1, num_envs=1)
    assert without_checkpoint_path(after) == without_checkpoint_path(before)
    with pytest.raises(RunError, match="its pretraining run .* is gone: it cannot be released"):
        release_run(run, tmp_path / "again")
