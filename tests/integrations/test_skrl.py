"""skrl through the Gymnasium env: its wrapper takes the env as it is, and the example trains
trace with OSC (at a tiny size) through our env."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("gymnasium")
pytest.importorskip("skrl")

import gymnasium  # noqa: E402
from skrl.envs.wrappers.torch import wrap_env  # noqa: E402

import oscar.integrations.gymnasium  # noqa: E402, F401

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "train_skrl_trace.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("train_skrl_trace", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while being built
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_skrl_wrapper_passes_the_envs_groups_and_tensors_through():
    env = gymnasium.make_vec("oscar/Trace-v0", num_envs=3, seed=4, nthread=1)
    wrapped = wrap_env(env, wrapper="isaaclab-single-agent", verbose=False)
    assert wrapped.num_envs == 3 and wrapped.device == env.device
    assert wrapped.observation_space == env.single_observation_space["policy"]
    assert wrapped.state_space == env.single_observation_space["critic"]
    assert wrapped.action_space == env.single_action_space
    wrapped.reset()
    actions = torch.rand(3, 18) * 2 - 1
    obs, reward, terminated, truncated, _ = wrapped.step(actions)
    raw = env.task_env.get_observations()
    assert torch.equal(obs, raw["policy"]) and torch.equal(wrapped.state(), raw["critic"])
    assert reward.shape == terminated.shape == truncated.shape == (3, 1)
    assert (env.task_env.episode_length_buf == 1).all()


def test_example_trains_trace_with_osc_through_our_env(example, tmp_path):
    opts = example.Options(num_envs=4, iterations=2, rollouts=8, nthread=1, out=str(tmp_path))
    env, agent, trainer = example.build(opts)
    assert env.task_env.cfg.controller == "osc" and env.task_env.task.name == "trace"
    before = {k: v.clone() for k, v in agent.models["policy"].state_dict().items()}
    value_before = {k: v.clone() for k, v in agent.models["value"].state_dict().items()}
    trainer.train()
    # every env stepped iterations x rollouts times, within its first (600-step) episode
    assert (env.task_env.episode_length_buf == opts.iterations * opts.rollouts).all()
    for name, start in (("policy", before), ("value", value_before)):
        after = agent.models[name].state_dict()
        assert any(not torch.equal(start[k], after[k]) for k in start), name  # PPO updated it
        assert all(torch.isfinite(v).all() for v in after.values()), name
    run = tmp_path / "trace_osc_seed0"
    assert list(run.glob("events.out.tfevents.*")) and (run / "checkpoints").is_dir()

    results = example.evaluate(env, agent, seed=1)
    assert (results["episode_length"] == env.episode_length).all()  # one whole episode per env
    error, ret = results["tracking_error_mm"], results["episode_return"]
    assert error.shape == ret.shape == (4,)
    assert torch.isfinite(ret).all() and (error > 0).all() and math.isfinite(error.sum().item())
