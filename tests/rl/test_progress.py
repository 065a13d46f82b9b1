"""The progress line: its fields from an iteration's record, the ETA, and a training run that
prints one line per iteration and its summary, rsl_rl's output (model dumps, observation sets,
git-diff banner, its block per iteration) only under --verbose, while metrics.json and
TensorBoard keep everything."""

from __future__ import annotations

import json

import pytest

from oscar.rl import progress
from oscar.rl.config import PPOConfig, TrainConfig
from oscar.rl.progress import eta_seconds, format_duration, progress_line
from oscar.rl.runner import train

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=1, save_interval=5)


@pytest.fixture(autouse=True)
def quiet():
    """Every test starts (and leaves) without --verbose, a line per iteration."""
    progress.set_verbose(False)
    progress.set_progress_every(1)
    yield
    progress.set_verbose(False)
    progress.set_progress_every(1)


def record(it: int, **extra) -> dict:
    return {
        "iteration": it,
        "env_steps": (it + 1) * 6144,
        "collect_s": 2.0,
        "learn_s": 1.0,
        "steps_per_s": 2048.4,
        **extra,
    }


def test_the_line_of_an_oscar_trace_iteration():
    rec = record(
        11, mean_return=-12.345, **{"Metric/tracking_error_mm": 45.23, "model/H_rel_err": 0.7123}
    )
    line = progress_line(rec, total=60, eta_s=252.0, name="trace_oscar_1")
    assert line == (
        "trace_oscar_1  it 12/60  73,728 steps  2,048 steps/s  return -12.35  "
        "tracking 45.2 mm  H err 0.712  ETA 4m12s"
    )
    assert "\n" not in line


def test_fields_a_record_lacks_are_left_out_and_each_task_has_its_metric():
    assert progress_line(record(0), total=5) == "it 1/5  6,144 steps  2,048 steps/s"
    assert "completed 0.25" in progress_line(record(0, **{"Metric/completed": 0.25}), total=5)
    assert "fill 0.50" in progress_line(record(0, **{"Metric/fill_fraction": 0.5}), total=5)
    assert progress_line(record(3), total=100).startswith("it   4/100")


def test_eta_is_this_sessions_mean_iteration_time_times_what_is_left():
    records = [record(0), {**record(1), "collect_s": 10.0}, record(2), record(3)]
    assert eta_seconds(records, start=2, total=10) == pytest.approx(3.0 * 6)  # 2 and 3 only
    assert eta_seconds(records, start=0, total=10) == pytest.approx((3 + 11 + 3 + 3) / 4 * 6)
    assert eta_seconds(records, start=4, total=10) is None
    assert eta_seconds(records, start=0, total=4) == 0.0
    assert [format_duration(s) for s in (37, 252, 3720, -1)] == ["37s", "4m12s", "1h02m", "0s"]


def test_rsl_rls_block_is_swallowed_unless_verbose(capsys):
    with progress.rsl_rl_block():
        print("block")
    progress.print_progress(record(0), [record(0)], 0, 2)
    out = capsys.readouterr().out
    assert "block" not in out and out.startswith("it 1/2")
    progress.set_verbose(True)
    with progress.rsl_rl_block():
        print("block")
    progress.print_progress(record(0), [record(0)], 0, 2)
    assert capsys.readouterr().out == "block\n"


@pytest.mark.parametrize("verbose", [False, True])
def test_a_run_prints_one_line_per_iteration_or_rsl_rls_block(tmp_path, capsys, verbose):
    progress.set_verbose(verbose)
    cfg = TrainConfig(
        task="trace",
        controller="oscar",
        num_envs=4,
        iterations=2,
        ppo=TINY,
        run_dir=str(tmp_path / "run"),
    )
    run = train(cfg)
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("run  it ")]
    blocks = out.count("Learning iteration")
    records = json.loads((run / "metrics.json").read_text())
    assert "dynamics/masked_joint_limit" in records[-1] and "model/H_rel_err" in records[-1]
    assert list(run.glob("events.out.tfevents.*"))  # TensorBoard either way
    dumps = [s for s in ("Resolved observation sets", "Actor Model", "Critic Model") if s in out]
    banner = "Storing git diff" in out
    if verbose:
        assert blocks == 2 and not lines and len(dumps) == 3
        assert banner == any(run.glob("git/*.diff"))  # where the run is in a git checkout
    else:
        assert blocks == 0 and len(lines) == 2 and not dumps and not banner
        assert lines[0].startswith("run  it 1/2  16 steps") and "H err" in lines[0]
        assert lines[1].startswith("run  it 2/2  32 steps") and lines[1].endswith("ETA 0s")
        assert len(out.splitlines()) <= 2 + 8  # the lines and the run's summary


def test_progress_every_prints_the_first_last_and_every_kth_line(capsys):
    records = [record(it) for it in range(7)]
    progress.set_progress_every(3)
    for r in records[2:]:  # a session resumed after iteration 2, to a total of 7
        progress.print_progress(r, records, start=2, total=7)
    shown = [line.split()[1] for line in capsys.readouterr().out.splitlines()]
    assert shown == ["3/7", "6/7", "7/7"]  # the session's first, every third, the last
    with progress.console(verbose=True, progress_every=2):
        assert progress.is_verbose()
    assert not progress.is_verbose()
    with pytest.raises(ValueError, match="integer >= 1"):
        progress.set_progress_every(0)


def test_the_training_commands_take_verbose(tmp_path):
    """`--verbose` sets the process's choice before the command runs (here it stops at once
    on a bad size, exit code 2); without it, the line."""
    from oscar.cli import main

    for argv, verbose in ((["--verbose"], True), ([], False)):
        with pytest.raises(SystemExit) as stop:
            main(["pretrain", *argv, "--num-envs", "0", "--run-dir", str(tmp_path / "new")])
        assert stop.value.code == 2 and progress.is_verbose() is verbose
