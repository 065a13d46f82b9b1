"""The `oscar` command's errors: every user error is one line naming the bad value, with exit code
2, found before any work starts and with nothing written; a library defect shows its
traceback."""

import json

import pytest

from oscar.cli import main
from oscar.rl.config import TrainConfig, config_to_dict


@pytest.fixture
def where(tmp_path):
    """Paths the cases name: a run directory with a config (a trace/osc run), one whose
    config.json does not parse, one whose eval.json does not parse, a plain file, a spec file
    that does not parse."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(config_to_dict(TrainConfig(run_dir=str(run)))))
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text('{"task": "trace",')
    evals = tmp_path / "evals"
    evals.mkdir()
    (evals / "config.json").write_text((run / "config.json").read_text())
    (evals / "eval.json").write_text("{")
    (tmp_path / "file").write_text("not a directory")
    (tmp_path / "spec.json").write_text("{")
    return {
        "tmp": tmp_path,
        "run": run,
        "bad": bad,
        "evals": evals,
        "file": tmp_path / "file",
        "spec": tmp_path / "spec.json",
        "new": tmp_path / "new",
    }


CASES = {  # name: (argv, what the line says)
    "train envs": (["train", "--num-envs", "-3", "--run-dir", "{new}"],
                   "num_envs (--num-envs) must be an integer >= 1, got -3"),
    "pretrain envs": (["pretrain", "--num-envs", "0", "--run-dir", "{new}"],
                      "num_envs (--num-envs) must be an integer >= 1, got 0"),
    "finetune envs": (["finetune", "{run}", "--num-envs", "-2"],
                      "num_envs (--num-envs) must be an integer >= 1, got -2"),
    "threads": (["train", "--torch-threads", "-2", "--run-dir", "{new}"],
                "torch_threads (--torch-threads) must be an integer >= 0 (0: all cores), got -2"),
    "iterations": (["train", "--iterations", "0", "--run-dir", "{new}"],
                   "iterations (--iterations) must be an integer >= 1, got 0"),
    "interval": (["train", "--save-interval", "0", "--run-dir", "{new}"],
                 "ppo.save_interval (--save-interval) must be an integer >= 1, got 0"),
    "seed": (["pretrain", "--seed", "-1", "--run-dir", "{new}"], "seed (--seed) must be an integer >= 0, got -1"),
    "pretrain distribution": (["pretrain", "--distribution", "wide", "--run-dir", "{new}"],
                              "valid: ['train', 'workspace', 'arm']"),
    "run dir a file": (["train", "--run-dir", "{file}"], "--run-dir {file} is a file, not a directory"),
    "run dir under a file": (["train", "--run-dir", "{file}/run"],
                             "--run-dir {file}/run cannot be created: {file} is a file"),
    "out a file": (["demo", "--out", "{file}"], "--out {file} is a file, not a directory"),
    "quick out": (["quick", "--out", "{file}/q"], "--out {file}/q cannot be created: {file} is a"),
    "grid out": (["experiment", "run", "smoke", "--out", "{file}"], "--out {file} is a file"),
    "video a directory": (["eval", "{run}", "--video", "{tmp}"],
                          "--video {tmp} is a directory, not a file"),
    "video under a file": (["eval", "{run}", "--video", "{file}/v.mp4"],
                           "--video {file}/v.mp4 cannot be written: {file} is a file"),
    "episodes": (["eval", "{run}", "--episodes", "0"], "episodes (--episodes) must be an integer >= 1, got 0"),
    "config json": (["eval", "{bad}"], "{bad}/config.json is not valid JSON ("),
    "eval json": (["eval", "{evals}"], "{evals}/eval.json is not valid JSON ("),
    "finetune source json": (["finetune", "{bad}"], "{bad}/config.json is not valid JSON ("),
    "spec json": (["experiment", "run", "{spec}"], "{spec} is not valid JSON"),
    "distribution": (["finetune", "{run}", "--distribution", "mars"],
                     "unknown distribution 'mars' of task 'trace'; valid: "),
    "resume without dir": (["pretrain", "--resume"], "--resume continues the run in --run-dir"),
    "resume nothing": (["train", "--resume", "--run-dir", "{new}"],
                       "{new} is not a run directory: it has no config.json"),
    "resume other task": (["train", "--resume", "--run-dir", "{run}", "--task", "push"],
                          "continues with its own settings, not --task push (the run's task "
                          "is 'trace')"),
    "resume other sizes": (["train", "--resume", "--run-dir", "{run}", "--seed", "5",
                            "--num-envs", "3"],
                           "not --seed 5 (the run's seed is 1); --num-envs 3 (the run's "
                           "num_envs is 256)"),
    "resume other model": (["train", "--resume", "--run-dir", "{run}", "--residual", "additive"],
                           "not --residual additive (the run's dynamics.residual is "
                           "'multiplicative')"),
    "pretrain resumes a train run": (["pretrain", "--resume", "--run-dir", "{run}"],
                                     "{run} is a train run (trace/osc): continue it with `oscar "
                                     "train --resume --run-dir {run}`"),
    "summary of no grid": (["experiment", "summary"], "summary needs at least one grid directory"),
    "summary of a non-grid": (["experiment", "summary", "--grids", "{tmp}"],
                              "is not a grid directory: it has no grid.json"),
    "quick bad backend": (["quick", "--out", "{tmp}/q", "--backend", "nope"],
                          "unknown backend 'nope'; valid: ['cpu', 'warp']"),
    "quick bad device": (["quick", "--out", "{tmp}/q", "--device", "tpu"],
                         "unknown device 'tpu'; valid:"),
    "finetune resumes a train run": (["finetune", "{tmp}", "--resume", "--run-dir", "{run}"],
                                     "{run} is a train run (trace/osc): continue it with"),
    "recipe": (["train", "--recipe", "fast", "--run-dir", "{new}"],
               "unknown recipe 'fast'; valid: ['original', 'playground', 'cpu']"),
    "ppo range": (["pretrain", "--ppo.learning-rate", "0", "--run-dir", "{new}"],
                  "ppo.learning_rate (--ppo.learning-rate) must be a number > 0 and <= 1, got 0.0"),
    "ppo minibatches": (["train", "--num-envs", "2", "--ppo.num-steps-per-env", "4",
                         "--ppo.num-mini-batches", "9", "--run-dir", "{new}"],
                        "ppo.num_mini_batches (--ppo.num-mini-batches) must be at most the "
                        "rollout's 8 samples"),
    "resume other ppo": (["train", "--resume", "--run-dir", "{run}", "--ppo.gamma", "0.9"],
                         "not --ppo.gamma 0.9 (the run's ppo.gamma is 0.99)"),
}  # fmt: skip


def snapshot(root):
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.mark.parametrize("case", CASES)
def test_a_user_error_is_one_line_found_before_any_work_and_writes_nothing(
    case, where, capsys, monkeypatch
):
    def work(*args, **kwargs):
        raise AssertionError("work started before the error was found")

    for target in (
        "oscar.rl.runner.build_run",
        "oscar.rl.evaluate.build_run",
        "oscar.cli.run_hold_pose",
        "oscar.demos.pipeline.run_quick",
        "oscar.experiments.scheduler.run.run_grid",
    ):
        monkeypatch.setattr(target, work)
    argv, expected = CASES[case]
    before = snapshot(where["tmp"])
    with pytest.raises(SystemExit) as exit_:
        main([a.format(**where) for a in argv])
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.startswith("oscar: error: ") and err.count("\n") == 1, err
    assert expected.format(**where) in err, err
    assert snapshot(where["tmp"]) == before  # config.json of a refused resume included


def test_a_library_defect_shows_its_traceback(monkeypatch, tmp_path):
    """A ValueError from inside the library is not a user error: not one line, not exit 2."""

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together with shapes (4,7) (4,6)")

    monkeypatch.setattr("oscar.rl.runner.train", broken)
    with pytest.raises(ValueError, match="could not be broadcast"):
        main(["train", "--run-dir", str(tmp_path / "r")])
