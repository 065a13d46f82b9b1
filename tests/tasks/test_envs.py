"""Task envs: the registry sweep, the VecEnv contract, randomization, scripted experts."""

import dataclasses

import pytest
import torch
from tensordict import TensorDict

from oscar.controllers import controller_names
from oscar.tasks import (
    EnvConfig,
    distributions,
    make_env,
    run_episodes,
    task_config,
    task_names,
)
from oscar.tasks.scripted import random_policy
from oscar.tasks.trace import trace_expert

SWEEP = [(t, d, c) for t in task_names() for d in distributions(t) for c in controller_names()]


@pytest.mark.parametrize(("task", "distribution", "controller"), SWEEP)
def test_every_task_distribution_controller_builds_steps_and_resets(task, distribution, controller):
    episode = 20
    cfg = dataclasses.replace(task_config(task, distribution), episode_length=episode)
    env = make_env(task, distribution, EnvConfig(num_envs=2, controller=controller), "oracle", cfg)
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and set(obs.keys()) == {"policy", "critic", "dynamics"}
    shapes = {k: v.shape for k, v in obs.items()}
    metric_events = 0
    for step in range(50):
        obs, reward, dones, extras = env.step(2 * torch.rand(2, env.num_actions) - 1)
        assert {k: v.shape for k, v in obs.items()} == shapes
        assert all(torch.isfinite(v).all() for v in obs.values())
        assert reward.shape == (2,) and torch.isfinite(reward).all()
        assert dones.shape == (2,) and extras["time_outs"].shape == (2,)
        metrics = {k: v for k, v in extras["log"].items() if k.startswith("Metric/")}
        metric = next(iter(metrics.values()), None)
        if (step + 1) % episode == 0:
            assert dones.all() and extras["time_outs"].all()  # time-out resets every env
            assert metric is not None and all(v.shape == (2,) for v in metrics.values())
            metric_events += 1
        else:
            assert not extras["time_outs"].any()
            assert metric is None or metric.numel() == int(dones.sum())  # only divergences
    assert metric_events == 2
    assert (env.episode_length_buf == 50 % episode).all()


def test_vecenv_contract_attributes():
    env = make_env("trace", "train", EnvConfig(num_envs=3, controller="osc"))
    assert env.num_envs == 3 and env.num_actions == 18 and env.max_episode_length == 600
    assert env.episode_length_buf.shape == (3,) and env.device == torch.device("cpu")
    obs = env.get_observations()
    assert obs["policy"].shape == (3, 54)  # 18 per frame x 3 frames, as the original
    assert obs["critic"].shape[1] > 54 and obs["dynamics"].shape == (3, 31 + 25 * 28)
    env2 = make_env("trace", "train", EnvConfig(num_envs=3, controller="osc_fixed"))
    assert env2.num_actions == 6


def test_frame_stack_holds_previous_frames_and_clears_on_reset():
    cfg = dataclasses.replace(task_config("trace", "train"), episode_length=5)
    env = make_env("trace", "train", EnvConfig(num_envs=2, controller="osc"), task_cfg=cfg)
    first = env.get_observations()["policy"].clone()
    assert (first[:, :36] == 0).all() and (first[:, 36:] != 0).any()  # zeros before the first frame
    obs, *_ = env.step(torch.zeros(2, env.num_actions))
    torch.testing.assert_close(obs["policy"][:, 18:36], first[:, 36:])  # the frame moved back
    for _ in range(4):
        obs, _, dones, _ = env.step(torch.zeros(2, env.num_actions))
    assert dones.all() and (obs["policy"][:, :36] == 0).all()


def test_randomization_per_env_in_range_and_resampled_at_reset():
    cfg = dataclasses.replace(task_config("trace", "train"), episode_length=3)
    env = make_env("trace", "train", EnvConfig(num_envs=8, controller="osc_fixed"), task_cfg=cfg)
    t = env.task
    before = {k: v.clone() for k, v in env.joint_params.items()}
    masses = env.ball_mass.clone()
    assert t.joints.damping.contains(before["damping"]) and t.joints.friction.contains(
        before["friction"]
    )
    assert t.joints.armature.contains(before["armature"]) and t.joints.inertia_offset.contains(
        before["inertia_offset"]
    )
    assert before["damping"].unique().numel() == 8 * 7
    lo, hi = (t.ball_density.low, t.ball_density.high)
    volume = 4 / 3 * torch.pi * t.ball_radius**3
    assert (
        (masses >= lo * volume - 1e-9) & (masses <= hi * volume + 1e-9)
    ).all() and masses.unique().numel() == 8
    torch.testing.assert_close(env.backend.body_mass("ball"), masses)
    for _ in range(3):
        env.step(torch.zeros(8, env.num_actions))
    assert not torch.equal(env.joint_params["damping"], before["damping"])  # resampled
    assert not torch.equal(env.ball_mass, masses)
    torch.testing.assert_close(env.backend.body_mass("ball"), env.ball_mass)
    ood = make_env("trace", "zero_shot", EnvConfig(num_envs=2, controller="osc_fixed"))
    assert (ood.joint_params["damping"] == 0.1).all() and (ood.ball_mass > masses.max()).all()


def test_ball_starts_inside_the_closed_pitcher_and_stays_there():
    env = make_env("trace", "train", EnvConfig(num_envs=2, controller="osc"))
    be = env.backend
    for _ in range(100):
        offset = (be.body_pos("ball") - be.site_pos("pitcher_site")).norm(dim=-1)
        assert (offset < 0.06).all()  # inner radius 0.06, half height 0.06: inside
        env.step(random_policy(env))


def test_scripted_osc_tracks_train_circles_random_does_not_and_zero_shot_is_harder():
    n = 12
    expert = run_episodes(
        make_env("trace", "train", EnvConfig(num_envs=n, controller="osc", seed=1)), trace_expert
    ).metrics["tracking_error_mm"]
    assert expert.mean() < 20.0, expert
    rand = run_episodes(
        make_env("trace", "train", EnvConfig(num_envs=n, controller="osc", seed=1)), random_policy
    ).metrics["tracking_error_mm"]
    assert rand.mean() > 5 * expert.mean()
    ood = run_episodes(
        make_env("trace", "zero_shot", EnvConfig(num_envs=n, controller="osc", seed=1)),
        trace_expert,
    ).metrics["tracking_error_mm"]
    assert ood.mean() > expert.mean()


def test_bad_names_list_the_valid_choices():
    with pytest.raises(ValueError, match=r"unknown task 'pour2'; valid: \['pretrain', 'trace'"):
        make_env("pour2")
    with pytest.raises(ValueError, match=r"valid: \['train', 'zero_shot', 'finetune'\]"):
        make_env("trace", "ood")
    with pytest.raises(ValueError, match="unknown controller"):
        make_env("trace", "train", EnvConfig(controller="pid"))
    with pytest.raises(ValueError, match="needs a dynamics model"):
        make_env("trace", "train", EnvConfig(num_envs=1, controller="oscar"))
    env = make_env("trace", "train", EnvConfig(num_envs=2, controller="osc_fixed"))
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 6\)"):
        env.step(torch.zeros(2, 18))
