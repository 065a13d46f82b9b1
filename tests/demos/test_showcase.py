"""The showcase: two runs side by side on one trace episode (same reset, the heaviest ball, the
goal path drawn, a caption per half), the rendering pieces it is made of, the evaluation of
models and the table beside the paper's Table I."""

import dataclasses
import json
import math

import imageio.v3 as iio
import numpy as np
import pytest

import oscar.rl.runner
from oscar.demos.showcase import (
    evaluate_models,
    heaviest_ball,
    paper_comparison_table,
    side_by_side_video,
)
from oscar.experiments.analysis.paper import TABLE_I
from oscar.rl.config import PPOConfig, TrainConfig
from oscar.rl.release import release_run
from oscar.rl.runner import train
from oscar.rl.runs import RunError
from oscar.sim.randomization import Range
from oscar.sim.render import (
    VideoRecorder,
    add_polyline,
    caption,
    side_by_side,
    simplify_polyline,
)
from oscar.tasks import EnvConfig, make_env, task_config
from oscar.tasks.trace.config import trace_config

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=2, save_interval=1)
BALL_VOLUME = 4.0 / 3.0 * math.pi * 0.04**3
"""m^3 of the trace ball (radius 0.04 m)."""


def short_episodes(task, distribution="train"):
    """The task's distribution with 30-step episodes (600 in the task), for quick evaluations."""
    return dataclasses.replace(task_config(task, distribution), episode_length=30)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 1-iteration pretraining run, 1-iteration OSC and OSCAR trace runs (4 envs), and the
    OSCAR run released."""
    root = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(oscar.rl.runner, "task_config", short_episodes)
        base = dict(num_envs=4, iterations=1, ppo=TINY)
        pre = train(
            TrainConfig(
                task="pretrain",
                controller="oscar",
                phase="pretrain",
                run_dir=str(root / "pre"),
                **base,
            )
        )
        osc = train(TrainConfig(controller="osc", run_dir=str(root / "osc"), **base))
        osr = train(
            TrainConfig(
                controller="oscar", pretrained=str(pre), run_dir=str(root / "oscar"), **base
            )
        )
    released = release_run(osr, root / "models" / "trace_oscar")
    return {"pre": pre, "osc": osc, "oscar": osr, "released": released}


# -- the video ------------------------------------------------------------------------------------
def test_the_video_shows_both_runs_side_by_side_on_the_same_heavy_ball_episode(runs, tmp_path):
    out = tmp_path / "side.mp4"
    result = side_by_side_video(
        runs["osc"], runs["released"], out, max_steps=12, width=160, height=120
    )
    frames = iio.imread(out)
    assert frames.shape == (13, 120, 2 * 160, 3)  # the reset, then one frame per step
    assert (result["steps"], result["frames"]) == (12, 13)
    assert [s["label"] for s in result["sides"]] == ["OSC", "OSCAR"]
    assert result["ball_mass_kg"] == pytest.approx(10000.0 * BALL_VOLUME)  # 2.68 kg
    assert all(s["tracking_error_mm"] > 0 for s in result["sides"])


def test_one_run_on_both_sides_gives_two_equal_halves(runs, tmp_path):
    """Same seed, same policy: the same episode on both halves (up to the mp4's compression),
    the same error."""
    out = tmp_path / "same.mp4"
    result = side_by_side_video(runs["osc"], runs["osc"], out, max_steps=6, width=160, height=120)
    a, b = result["sides"]
    assert a["tracking_error_mm"] == b["tracking_error_mm"]
    frames = iio.imread(out).astype(int)
    assert np.abs(frames[:, :, :160] - frames[:, :, 160:]).mean() < 2.0
    other = side_by_side_video(
        runs["osc"], runs["osc"], tmp_path / "seed.mp4", seed=5, max_steps=6, width=160, height=120
    )
    assert other["sides"][0]["tracking_error_mm"] != a["tracking_error_mm"]


def test_the_video_refuses_what_it_cannot_show(runs, tmp_path):
    with pytest.raises(RunError, match="is a pretrain run; the side-by-side video shows trace"):
        side_by_side_video(runs["pre"], runs["osc"], tmp_path / "v.mp4", max_steps=2)
    with pytest.raises(RunError, match="unknown distribution 'mars' of task trace; valid: "):
        side_by_side_video(runs["osc"], runs["osc"], tmp_path / "v.mp4", "mars")
    with pytest.raises(RunError, match="max_steps must be at least 1"):
        side_by_side_video(runs["osc"], runs["osc"], tmp_path / "v.mp4", max_steps=0)
    assert not (tmp_path / "v.mp4").exists()


def test_heaviest_ball_fixes_the_density_at_the_top_of_the_range():
    train = trace_config("train")
    assert train.ball_density == Range(500.0, 5000.0)
    heavy = heaviest_ball(train)
    assert (heavy.ball_density.low, heavy.ball_density.high) == (5000.0, 5000.0)
    assert heaviest_ball(trace_config("zero_shot")).ball_density.high == 10000.0
    env = make_env("trace", "train", EnvConfig(num_envs=3, seed=2), task_cfg=heavy)
    assert np.allclose(env.ball_mass.numpy(), 5000.0 * BALL_VOLUME)
    # the density draw still happens: the episode's other draws are the distribution's own
    plain = make_env("trace", "train", EnvConfig(num_envs=3, seed=2))
    assert np.array_equal(plain.path_pos.numpy(), env.path_pos.numpy())
    assert not np.allclose(plain.ball_mass.numpy(), env.ball_mass.numpy())


# -- rendering pieces -----------------------------------------------------------------------------
def test_the_path_overlay_draws_the_path_in_blue_and_nothing_else():
    env = make_env("trace", "zero_shot", EnvConfig(num_envs=1))
    recorder = VideoRecorder(env.backend, width=240, height=180)
    vertices = simplify_polyline(env.path_pos[0, :151].numpy(), 0.002)
    plain = recorder.render().astype(int)
    drawn = recorder.render(lambda scene: add_polyline(scene, vertices)).astype(int)
    recorder.close()
    changed = np.abs(drawn - plain).sum(-1) > 30
    assert 100 < changed.sum() < 0.2 * changed.size  # a thin outline, not the whole frame
    r, g, b = (drawn[changed][:, i] for i in range(3))
    assert (b > r).mean() > 0.9 and (b > g).mean() > 0.9
    assert not recorder.frames  # render keeps no frame


def test_simplify_polyline_keeps_every_point_within_the_tolerance():
    # a square sampled with its corners on samples: its corners are the vertices
    side = np.linspace(0.0, 1.0, 11)
    ring = np.concatenate(
        [
            np.stack([side, 0 * side], 1),
            np.stack([1 + 0 * side, side], 1)[1:],
            np.stack([side[::-1], 1 + 0 * side], 1)[1:],
            np.stack([0 * side, side[::-1]], 1)[1:],
        ]
    )
    points = np.concatenate([ring, np.zeros((len(ring), 1))], 1)
    corners = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]], dtype=float)
    assert np.allclose(simplify_polyline(points, 1e-6), corners)
    # a circle: fewer vertices, every point within the tolerance of the polyline
    t = np.linspace(0.0, 2 * np.pi, 200)
    circle = np.stack([0.2 * np.cos(t), 0.2 * np.sin(t), 0 * t], 1)
    for tol in (0.001, 0.005):
        v = simplify_polyline(circle, tol)
        assert 4 < len(v) < len(circle)
        a, d = v[:-1], np.diff(v, axis=0)
        s = np.clip(((circle[:, None] - a) * d).sum(-1) / (d * d).sum(-1), 0, 1)
        dist = np.linalg.norm(circle[:, None] - (a + s[..., None] * d), axis=-1).min(1)
        assert dist.max() <= tol + 1e-12


def test_caption_writes_in_its_corner_only():
    frame = np.zeros((120, 400, 3), dtype=np.uint8)
    top = caption(frame, ["OSCAR", "tracking error 12.0 mm"], size=12)
    assert top.shape == frame.shape and frame.max() == 0  # a copy
    rows, cols = np.nonzero(top.max(-1) > 128)  # the text
    assert rows.size and rows.max() < 60 and cols.max() < 200
    bottom = caption(frame, ["x"], corner="bottom-right")
    rows, cols = np.nonzero(bottom.max(-1) > 0)
    assert rows.min() > 60 and cols.min() > 200
    with pytest.raises(ValueError, match="unknown corner 'middle'; valid: "):
        caption(frame, ["x"], corner="middle")


def test_side_by_side_puts_frames_left_to_right():
    a, b = np.zeros((4, 3, 3), np.uint8), np.full((4, 5, 3), 7, np.uint8)
    both = side_by_side([a, b])
    assert both.shape == (4, 8, 3) and (both[:, :3] == 0).all() and (both[:, 3:] == 7).all()
    with pytest.raises(ValueError, match=r"one height, got \[4, 5\]"):
        side_by_side([a, np.zeros((5, 3, 3), np.uint8)])


# -- the table ------------------------------------------------------------------------------------
def test_models_evaluate_into_the_eval_dir_and_the_table_sits_beside_the_papers(
    runs, tmp_path, monkeypatch
):
    monkeypatch.setattr(oscar.rl.runner, "task_config", short_episodes)
    models = {"osc": runs["osc"], "oscar": runs["released"]}
    before = (runs["released"] / "config.json").read_text()
    results = evaluate_models(models, episodes=1, num_envs=1, eval_dir=tmp_path / "evals")
    assert set(results) == {"osc", "oscar"} and set(results["osc"]) == {"train", "zero_shot"}
    saved = json.loads((tmp_path / "evals" / "oscar_eval.json").read_text())
    assert (
        saved["zero_shot"]["tracking_error_mm"]
        == results["oscar"]["zero_shot"]["tracking_error_mm"]
    )
    assert not (runs["released"] / "eval.json").exists()  # the released directory is untouched
    assert (runs["released"] / "config.json").read_text() == before
    table = paper_comparison_table(results)
    for name, label in (("osc", "OSC"), ("oscar", "OSCAR")):
        paper = TABLE_I["trace"][name]
        ours = results[name]["zero_shot"]["tracking_error_mm"]
        row = next(line for line in table.splitlines() if line.startswith(label + " "))
        assert f"{ours['mean']:.1f} ± {ours['std']:.1f}" in row
        assert row.endswith(f"{paper[0]:.1f} ± {paper[1]:.1f}")
    assert "zero-shot numbers only" in table and "over 1 episodes" in table


def test_the_table_marks_what_the_paper_lacks():
    table = paper_comparison_table({"mine": {"zero_shot": 12.34}})
    row = next(line for line in table.splitlines() if line.startswith("mine"))
    assert row.split() == ["mine", "-", "12.3", "-"]
