"""The rsl_rl compatibility layer on the installed release: the version check names the range
pyproject.toml requires; the records' returns are those of the episodes the env ended (counted
here from its own rewards and dones); the logger's state has one layout, round-trips into a new
runner, and a resumed runner's next iteration is the one after those done."""

import math
import re
import tomllib
from pathlib import Path

import pytest
import torch

from oscar.errors import UserError
from oscar.rl import rsl_rl_compat
from oscar.rl.config import PPOConfig, TrainConfig
from oscar.rl.rsl_rl_compat import mean_entropy
from oscar.rl.runner import build_run

ROOT = Path(__file__).resolve().parents[2]
STEPS = 8


def test_the_version_check_names_the_range_pyproject_requires():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (pin,) = [d for d in deps if re.match(r"rsl-rl-lib\b", d)]
    assert pin == f"rsl-rl-lib{rsl_rl_compat.SUPPORTED}"
    rsl_rl_compat.check_version()  # the installed release is in the range
    for inside in ("5.5.1", "5.5.2", "6.1.0", "6.1.9"):
        rsl_rl_compat.check_version(inside)
    for outside in ("5.5.0", "5.4.2", "6.2.0", "7.0.0", "4.0.1"):
        with pytest.raises(UserError, match=re.escape(f"rsl-rl-lib{rsl_rl_compat.SUPPORTED}")):
            rsl_rl_compat.check_version(outside)


def runner_with_a_writer(tmp_path):
    cfg = TrainConfig(
        task="trace",
        controller="osc",
        num_envs=4,
        seed=0,
        logger="none",
        ppo=PPOConfig(num_steps_per_env=STEPS, num_mini_batches=2, num_learning_epochs=1),
    )
    torch.manual_seed(cfg.seed)
    return build_run(cfg).runner(cfg, log_dir=str(tmp_path))


def test_records_hold_the_returns_of_the_episodes_the_env_ended(tmp_path):
    runner = runner_with_a_writer(tmp_path / "a")
    env = runner.env
    # episodes end within the first iterations, at different steps for each env
    env.episode_length_buf[:] = env.max_episode_length - torch.tensor([2, 5, 9, 12])
    running = torch.zeros(env.num_envs)
    ended: list[float] = []
    lengths = torch.zeros(env.num_envs)
    ended_lengths: list[float] = []
    step = env.step

    def counting_step(actions):
        obs, rewards, dones, extras = step(actions)
        running.add_(rewards)
        lengths.add_(1)
        for i in dones.nonzero().flatten().tolist():
            ended.append(running[i].item())
            ended_lengths.append(lengths[i].item())
            running[i] = 0
            lengths[i] = 0
        return obs, rewards, dones, extras

    env.step = counting_step
    runner.learn(2)
    assert 1 <= len(ended) < 100
    assert [r["iteration"] for r in runner.records] == [0, 1]
    assert runner.records[-1]["mean_return"] == pytest.approx(sum(ended) / len(ended), rel=1e-6)
    state = runner.logger.state_dict()
    assert state["rewbuffer"] == pytest.approx(ended, rel=1e-6)
    assert state["lenbuffer"] == ended_lengths
    assert torch.allclose(state["cur_reward_sum"], running)
    assert torch.equal(state["cur_episode_length"], lengths)
    assert state["tot_timesteps"] == 2 * STEPS * env.num_envs

    # the state of a new runner is the state it is given; its next iteration is the third
    twin = runner_with_a_writer(tmp_path / "b")
    twin.logger.load_state_dict(state)
    again = twin.logger.state_dict()
    assert again.keys() == state.keys()
    for key, value in state.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(again[key], value), key
        else:
            assert again[key] == value, key
    rsl_rl_compat.set_iterations_done(twin, 2)
    twin.learn(1)
    assert [r["iteration"] for r in twin.records] == [2]


def test_mean_entropy_reads_each_releases_sign_of_the_logged_entropy():
    """A unit Gaussian in 18 dims has H = 18 (1/2) ln(2 pi e) = 25.54 nats: 5.5 logs H, 6.x
    the entropy loss -H; both give H back."""
    h = torch.distributions.Normal(torch.zeros(18), torch.ones(18)).entropy().sum().item()
    assert h == pytest.approx(18 * 0.5 * math.log(2 * math.pi * math.e))
    assert mean_entropy(h, "5.5.1") == pytest.approx(h)
    assert mean_entropy(-h, "6.1.0") == pytest.approx(h)
    assert mean_entropy(-h, "6.0.0rc1") == pytest.approx(h)


def test_a_records_logged_entropy_is_the_installed_releases_policy_entropy(tmp_path):
    """The installed rsl_rl's `loss/entropy`, read by `mean_entropy`, is the entropy of the
    policy's Gaussian: sum ln(sigma) + (dims/2) ln(2 pi e) at the std it had (set to 0.5)."""
    runner = runner_with_a_writer(tmp_path)
    model = getattr(runner.alg, "actor", None) or runner.alg.policy
    std = next(p for n, p in model.named_parameters() if "std" in n)
    with torch.no_grad():
        std.fill_(0.5)
    dims = std.numel()
    runner.learn(1)
    h = mean_entropy(runner.records[0]["loss/entropy"], rsl_rl_compat.installed_version())
    expected = dims * (math.log(0.5) + 0.5 * math.log(2 * math.pi * math.e))
    assert h == pytest.approx(expected, abs=0.05 * dims)
