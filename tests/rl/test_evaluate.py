"""An evaluation's per-episode record: each episode's metrics and drawn parameters beside the
summary, whose mean, median and percentiles are those of the recorded episodes; `--seed` draws
other episodes and the default is the run's seed (the released policy's committed episodes)."""

import json
from pathlib import Path

import numpy as np
import pytest

from oscar.cli import main
from oscar.rl.evaluate import PER_EPISODE, evaluate
from oscar.rl.runs import load_config

RELEASED = Path(__file__).resolve().parents[2] / "models" / "trace_osc"

pytestmark = pytest.mark.skipif(not RELEASED.is_dir(), reason="no models/ folder")

JOINTS = {"friction": 7, "damping": 7, "armature": 7, "inertia_offset": None}


def test_the_summary_is_that_of_the_recorded_episodes(tmp_path):
    summary = evaluate(RELEASED, "zero_shot", episodes=3, num_envs=2, eval_file=tmp_path / "e.json")
    assert json.loads((tmp_path / "e.json").read_text())["zero_shot"] == summary  # as written
    record = summary[PER_EPISODE]
    assert summary["episodes"] == 3 and summary["seed"] == load_config(RELEASED).seed
    assert record["env"] == [0, 1, 0]  # the first three of the four run, in the order they ended
    assert set(record["metrics"]) == {"return", "tracking_error_mm", "tracking_rms_mm"}
    for key, values in record["metrics"].items():
        stats = summary[key]
        assert len(values) == 3
        assert stats["mean"] == pytest.approx(np.mean(values), rel=1e-6)
        assert stats["std"] == pytest.approx(np.std(values, ddof=1), rel=1e-5)
        assert stats["median"] == pytest.approx(np.median(values), rel=1e-6)
        assert [stats["p10"], stats["p90"]] == pytest.approx(np.percentile(values, [10, 90]))
    params = record["parameters"]
    for key, width in JOINTS.items():
        assert np.shape(params[key]) == ((3, width) if width else (3,))
    assert np.shape(params["path_center"]) == (3, 3) and len(params["path_half_size"]) == 3
    # zero-shot: the heavy ball (10000 kg/m^3, r 0.04 m) and the joints at the top of the ranges
    assert params["ball_mass"] == pytest.approx([10000 * 4 / 3 * np.pi * 0.04**3] * 3)
    assert np.asarray(params["damping"]) == pytest.approx(np.full((3, 7), 0.1))


def test_seed_draws_other_episodes_and_the_default_is_the_runs(tmp_path, capsys):
    default = evaluate(RELEASED, "train", episodes=2, num_envs=2, eval_file=tmp_path / "a.json")
    same = evaluate(
        RELEASED,
        "train",
        episodes=2,
        num_envs=2,
        eval_file=tmp_path / "b.json",
        seed=load_config(RELEASED).seed,
    )
    assert {k: v for k, v in same.items() if k != "checkpoint"} == {
        k: v for k, v in default.items() if k != "checkpoint"
    }
    capsys.readouterr()
    main(
        [
            "eval",
            str(RELEASED),
            "--episodes",
            "2",
            "--num-envs",
            "2",
            "--seed",
            "7",
            "--eval-file",
            str(tmp_path / "c.json"),
        ]
    )
    out = capsys.readouterr().out
    other = json.loads((tmp_path / "c.json").read_text())["train"]
    assert other["seed"] == 7
    drawn = default[PER_EPISODE]["parameters"], other[PER_EPISODE]["parameters"]
    assert all(a != b for a, b in zip(drawn[0]["ball_mass"], drawn[1]["ball_mass"], strict=True))
    assert drawn[0]["path_radius"] != drawn[1]["path_radius"]
    # the terminal gets the summary as JSON, without the per-episode lists or rsl_rl's dumps
    assert json.loads(out) == {k: v for k, v in other.items() if k != PER_EPISODE}


def test_a_bad_seed_stops_before_the_evaluation(tmp_path):
    with pytest.raises(SystemExit) as stop:
        main(["eval", str(RELEASED), "--seed", "-1", "--eval-file", str(tmp_path / "e.json")])
    assert stop.value.code == 2 and not (tmp_path / "e.json").exists()
