"""The run's simulator backend and device: recorded in its config (old configs load with the
defaults), chosen by the presets, checked before any work with one-line errors; and a
2-iteration training run on the warp backend (Warp's CPU device) through the `oscar` command,
evaluated on the cpu backend."""

from __future__ import annotations

import json

import pytest
import torch

from oscar.rl.config import TrainConfig, config_from_dict, config_to_dict, preset
from oscar.rl.runs import latest_checkpoint, load_config
from oscar.sim import registry

WARP_EXTRA = "the warp backend needs the gpu extra: pip install 'oscar-mujoco[gpu]'"


def test_old_configs_without_backend_and_device_load_with_the_defaults():
    saved = config_to_dict(TrainConfig(task="push", num_envs=8))
    del saved["backend"], saved["device"]  # a config.json written before the fields existed
    cfg = config_from_dict(saved)
    assert (cfg.backend, cfg.device) == ("cpu", None) and cfg.task == "push"
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_the_paper_preset_runs_on_warp_where_cuda_is_available(monkeypatch):
    assert preset("quick").backend == "cpu"
    monkeypatch.setattr(registry, "cuda_available", lambda: True)
    assert preset("paper").backend == "warp"
    assert preset("paper", backend="cpu").backend == "cpu"  # an explicit choice wins
    monkeypatch.setattr(registry, "cuda_available", lambda: False)
    assert preset("paper").backend == "cpu"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--backend", "gpu"], "unknown backend 'gpu'; valid: ['cpu', 'warp']"),
        (["--device", "tpu"], "unknown device 'tpu'; valid: ['cpu', 'cuda', 'cuda:<index>']"),
        (["--device", "cuda"], "the cpu backend runs on device 'cpu' only, not 'cuda'"),
    ],
)
def test_bad_backends_and_devices_are_one_line_errors_before_any_work(
    tmp_path, capsys, flags, message
):
    from oscar.cli import main

    run = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--iterations", "1", "--num-envs", "2", "--run-dir", str(run), *flags])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not run.exists()


def test_a_gpu_that_is_not_there_is_named(monkeypatch):
    pytest.importorskip("mujoco_warp", reason=WARP_EXTRA)
    monkeypatch.setattr(registry, "cuda_available", lambda: False)
    assert registry.backend_device("warp") == torch.device("cpu")  # Warp's CPU device
    with pytest.raises(ValueError, match=r"'cuda:1' is not available.*valid here: \['cpu'\]"):
        registry.backend_device("warp", "cuda:1")
    with pytest.raises(ValueError, match="runs on device 'cpu' only"):
        registry.make_backend("cpu", None, 1, device="cuda")


def test_two_iterations_on_warp_through_the_command_then_eval_on_cpu(tmp_path):
    pytest.importorskip("mujoco_warp", reason=WARP_EXTRA)
    from oscar.cli import main
    from oscar.rl.evaluate import evaluate

    run = tmp_path / "warp_osc"
    main(
        [
            "train",
            "--task",
            "trace",
            "--controller",
            "osc",
            "--backend",
            "warp",
            "--device",
            "cpu",
            "--num-envs",
            "4",
            "--iterations",
            "2",
            "--seed",
            "0",
            "--run-dir",
            str(run),
        ]
    )
    cfg = load_config(run)
    assert (cfg.backend, cfg.device, cfg.num_envs) == ("warp", "cpu", 4)
    records = json.loads((run / "metrics.json").read_text())
    assert [r["iteration"] for r in records] == [0, 1]
    assert all(torch.isfinite(torch.tensor(r["loss/surrogate"])) for r in records)
    state = torch.load(latest_checkpoint(run), weights_only=False)
    assert state["iterations_done"] == 2 and state["env"]["backend"]["state"].shape[0] == 4
    summary = evaluate(run, "train", episodes=1, num_envs=1, backend="cpu")
    assert summary["episodes"] == 1 and summary["tracking_error_mm"]["mean"] > 0


def test_oscar_quick_places_its_pretraining_and_training_runs(monkeypatch, tmp_path):
    """`oscar quick --backend warp --device cpu`: every run the pipeline trains is built with
    that placement (recorded before any training)."""
    import oscar.demos.pipeline as quick

    class Stop(Exception):
        pass

    seen = []

    def train(cfg):
        seen.append((cfg.phase, cfg.backend, cfg.device))
        if len(seen) == 2:
            raise Stop
        return tmp_path / cfg.phase

    monkeypatch.setattr(quick, "train_run", train)
    cfg = quick.QuickConfig(out=tmp_path / "q", backend="warp", device="cpu")
    with pytest.raises(Stop):
        quick.run_quick(cfg)
    assert seen == [("pretrain", "warp", "cpu"), ("train", "warp", "cpu")]
    assert quick.placement(quick.QuickConfig()) == {}
