"""Where a run's scalars go (`--logger`): `none` writes no event file but keeps the run's own
records and checkpoints, wandb in offline mode writes its run files, and an unknown name stops
before anything is written, naming the valid ones."""

import importlib.util
import json

import pytest

from oscar.cli import main
from oscar.errors import UserError
from oscar.rl.config import PPOConfig, TrainConfig, to_rsl_rl_dict
from oscar.rl.loggers import LOGGERS
from oscar.rl.runner import train

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=1, save_interval=5)


def tiny(tmp_path, logger: str) -> TrainConfig:
    return TrainConfig(
        task="trace",
        controller="osc",
        num_envs=4,
        iterations=1,
        ppo=TINY,
        run_dir=str(tmp_path / "run"),
        logger=logger,
    )


def test_none_writes_no_event_file_but_the_runs_records(tmp_path, capsys):
    run = train(tiny(tmp_path, "none"))
    assert not list(tmp_path.rglob("events.out.tfevents*"))
    assert [r["iteration"] for r in json.loads((run / "metrics.json").read_text())] == [0]
    assert (run / "model_0.pt").is_file()
    assert "run  it 1/1" in capsys.readouterr().out  # the progress line all the same
    assert to_rsl_rl_dict(tiny(tmp_path, "tensorboard"))["logger"] == "tensorboard"


def test_an_unknown_logger_stops_before_anything_is_written(tmp_path):
    with pytest.raises(UserError, match=r"unknown logger 'mlflow'; valid: \['tensorboard', "):
        train(tiny(tmp_path, "mlflow"))
    assert not (tmp_path / "run").exists()
    with pytest.raises(SystemExit) as stop:  # the command line's choices
        main(["train", "--logger", "mlflow", "--run-dir", str(tmp_path / "cli")])
    assert stop.value.code == 2 and not (tmp_path / "cli").exists()
    assert LOGGERS[0] == "tensorboard" == TrainConfig().logger  # today's behaviour by default


@pytest.mark.skipif(importlib.util.find_spec("wandb") is None, reason="wandb not installed")
def test_wandb_offline_writes_its_run_files(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = train(tiny(tmp_path, "wandb"))
    files = list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 1
    assert b"Loss/surrogate" in files[0].read_bytes()  # the iteration's scalars are in it
    assert list(run.glob("events.out.tfevents.*"))  # rsl_rl's W&B writer keeps TensorBoard's
    assert (run / "model_0.pt").is_file()


def test_the_command_line_sets_the_logger_and_a_resume_may_change_it(tmp_path):
    run = tmp_path / "cli"
    size = ["--num-envs", "2", "--run-dir", str(run), "--torch-threads", "1"]
    main(["train", "--iterations", "1", "--logger", "none", *size])
    assert json.loads((run / "config.json").read_text())["logger"] == "none"
    assert not list(run.glob("events.out.tfevents*"))
    main(["train", "--resume", "--iterations", "2", "--logger", "tensorboard", *size])
    assert json.loads((run / "config.json").read_text())["logger"] == "tensorboard"
    assert list(run.glob("events.out.tfevents*"))  # the resumed iteration's scalars
