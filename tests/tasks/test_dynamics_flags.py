"""The env's dynamics samples carry the backend's validity flags of their step, its log the
fractions flagged per reason, and a checkpoint of the earlier sample layout (before the flags)
loads, its samples unflagged."""

from __future__ import annotations

import torch

from oscar.dynamics.sample import DynamicsSample
from oscar.tasks import EnvConfig, make_env
from oscar.tasks.base import masked_fractions

KEYS = (
    "dynamics/masked_diverged",
    "dynamics/masked_joint_limit",
    "dynamics/masked_arm_world_contact",
    "dynamics/masked",
)


def pretrain_env(n: int = 4):
    return make_env("pretrain", "train", EnvConfig(num_envs=n, controller="joint_torque", seed=3))


def test_each_sample_carries_its_steps_flags_and_the_log_their_fractions():
    env = pretrain_env()
    T = env.cfg.history_length
    generator = torch.Generator().manual_seed(0)
    limits = 0
    for _ in range(30):
        actions = 2 * torch.rand(env.num_envs, env.num_actions, generator=generator) - 1
        obs, _, _, extras = env.step(actions)
        sample = DynamicsSample.from_flat(obs["dynamics"], T, 7)
        assert torch.equal(sample.joint_limit, env.backend.arm_limit_hit)
        assert torch.equal(sample.arm_world_contact, env.backend.arm_world_contact)
        for key in KEYS:
            assert key in extras["log"], key
        fractions = masked_fractions(sample)
        assert (
            float(extras["log"]["dynamics/masked_joint_limit"]) == sample.joint_limit.float().mean()
        )
        assert float(fractions["dynamics/masked"]) == (~sample.clean).float().mean()
        limits += int(sample.joint_limit.sum())
    assert limits > 0  # random commands drive the arm into its limits


def test_a_checkpoint_of_the_earlier_sample_layout_loads_unflagged():
    env = pretrain_env()
    generator = torch.Generator().manual_seed(1)
    for _ in range(5):
        env.step(2 * torch.rand(env.num_envs, env.num_actions, generator=generator) - 1)
    state = env.state_dict()
    width = state["env"]["_obs"]["dynamics"].shape[-1]
    assert width == DynamicsSample.width(env.cfg.history_length, 7)
    old = state["env"]["_obs"]
    old["dynamics"] = old["dynamics"][:, : width - 2]  # the layout before the flags
    twin = pretrain_env()
    twin.load_state_dict(state)
    dynamics = twin.get_observations()["dynamics"]
    assert dynamics.shape == (env.num_envs, width)
    assert not dynamics[:, width - 2 :].any()
    torch.testing.assert_close(dynamics[:, : width - 2], old["dynamics"], rtol=0, atol=0)
    twin.step(torch.zeros(env.num_envs, env.num_actions))  # and it steps on
