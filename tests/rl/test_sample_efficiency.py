"""benchmarks/sample_efficiency.py: its curve arithmetic against closed forms, and a tiny run
whose budgets are the evaluations `oscar.rl.evaluate` gives the same checkpoints."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "sample_efficiency.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("sample_efficiency", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses resolve their annotations there
    spec.loader.exec_module(module)
    return module


def test_steps_to_90_percent_of_an_exponential_is_tau_ln_10(bench):
    steps = np.linspace(0, 1e6, 2001)
    tau = 1e5
    error = 5 + 20 * np.exp(-steps / tau)  # falls from 25 to ~5
    expected = -tau * math.log(1 - 0.9 * (1 - math.exp(-10)))  # 90 % of the fall actually run
    assert bench.steps_to_fraction(steps, error, higher=False) == pytest.approx(expected, rel=1e-3)
    assert bench.steps_to_fraction(steps, 1 - error, higher=True) == pytest.approx(
        expected, rel=1e-3
    )
    assert math.isnan(bench.steps_to_fraction(steps, -error, higher=False))  # got worse


def test_first_crossing_interpolates_within_its_segment(bench):
    steps, values = np.array([0.0, 10.0, 20.0]), np.array([30.0, 20.0, 10.0])
    assert bench.first_crossing(steps, values, 15.0, higher=False) == 15.0
    assert bench.first_crossing(steps, values, 40.0, higher=False) == 0.0  # met at the start
    assert math.isnan(bench.first_crossing(steps, values, 5.0, higher=False))
    assert bench.first_crossing(steps, -values, -25.0, higher=True) == 5.0


def test_the_centred_mean_keeps_a_line_inside_and_averages_noise(bench):
    steps = np.arange(101.0)
    line = 3 * steps + 1
    out = bench.smoothed(steps, line, width=10)
    assert np.allclose(out[5:-5], line[5:-5]) and out[0] == pytest.approx(line[:6].mean())
    noise = np.random.default_rng(0).normal(size=101)
    assert bench.smoothed(steps, noise, 20).std() < 0.5 * noise.std()


def test_a_tiny_run_reports_the_evaluations_of_its_budgets(bench, tmp_path, capsys):
    from oscar.rl.evaluate import evaluate

    bench.main(
        [
            "--recipes",
            "original",
            "playground",
            "--seeds",
            "1",
            "--budgets",
            "128",
            "256",
            "--num-envs",
            "4",
            "--episodes",
            "2",
            "--eval-envs",
            "2",
            "--out",
            str(tmp_path / "out"),
            "--runs",
            str(tmp_path / "runs"),
        ]
    )
    out = capsys.readouterr().out
    assert "trace_osc_train_mm_at_500k = nan" in out and "# trace_osc_train_mm_at_500k: not" in out
    assert "trace_osc_steps_to_90pct = " in out
    saved = json.loads((tmp_path / "out" / "sample_efficiency.json").read_text())
    assert (tmp_path / "out" / "sample_efficiency.png").stat().st_size > 10_000
    original, play = saved["runs"]
    assert [b["env_steps"] for b in original["budgets"]] == [128, 256]  # 4 envs x 32 steps
    assert [b["iterations"] for b in play["budgets"]] == [2, 4]  # 4 envs x 16 steps
    assert play["ppo"]["num_learning_epochs"] == 8 and original["ppo"]["num_learning_epochs"] == 4
    run = tmp_path / "runs" / "playground_seed1"
    again = evaluate(
        run,
        "train",
        episodes=2,
        num_envs=2,
        checkpoint=run / "model_3.pt",
        seed=0,
        eval_file=tmp_path / "again.json",
    )
    assert play["budgets"][-1]["episodes"] == again["per_episode"]["metrics"]["tracking_error_mm"]
    assert play["budgets"][-1]["mean"] == again["tracking_error_mm"]["mean"]
    assert saved["headlines"].keys() == {
        "trace_osc_train_mm_at_500k",
        "trace_osc_minutes_to_10mm_vs_original",
        "trace_osc_steps_to_90pct",
    }


def test_a_killed_run_continues_to_the_uninterrupted_runs_budgets(bench, tmp_path):
    """A run directory left by a killed process (here: its second budget's checkpoint and
    evaluation removed, as if killed while training it) is continued by the same call: the first
    budget read back, the second resumed from the first's checkpoint, and every evaluation the
    uninterrupted run's, episode for episode; one killed before its first checkpoint starts
    again from its beginning; another run's directory is refused, naming what differs."""
    from oscar.errors import UserError

    args = bench.parse(
        ["--recipes", "playground", "--seeds", "1", "--budgets", "128", "256"]
        + ["--num-envs", "4", "--episodes", "2", "--eval-envs", "2"]
    )
    whole = bench.train_budgets(args, "playground", 1, tmp_path / "runs")
    run = tmp_path / "runs" / "playground_seed1"
    (run / "model_3.pt").unlink()
    (run / "eval_4.json").unlink()
    first = (run / "model_1.pt").stat().st_mtime_ns
    again = bench.train_budgets(args, "playground", 1, tmp_path / "runs")
    assert (run / "model_1.pt").stat().st_mtime_ns == first  # not trained again
    log = (tmp_path / "runs" / "playground_seed1.log").read_text()
    assert "resuming" in log and "after 2 of 4 iterations" in log
    for before, after in zip(whole["budgets"], again["budgets"], strict=True):
        assert after["episodes"] == before["episodes"] and after["mean"] == before["mean"]
    assert again["log"]["value"] == whole["log"]["value"]
    for left in [*run.glob("model_*.pt"), *run.glob("eval_*.json")]:  # killed before any save
        left.unlink()
    anew = bench.train_budgets(args, "playground", 1, tmp_path / "runs")
    assert [b["episodes"] for b in anew["budgets"]] == [b["episodes"] for b in whole["budgets"]]
    other = bench.parse(
        ["--recipes", "playground", "--seeds", "1", "--budgets", "128"]
        + ["--num-envs", "8", "--episodes", "2", "--eval-envs", "2"]
    )
    with pytest.raises(UserError, match="num_envs differ"):
        bench.train_budgets(other, "playground", 1, tmp_path / "runs")
