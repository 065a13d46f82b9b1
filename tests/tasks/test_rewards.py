"""Reward terms: the mechanism, the shared kernels, and each task's terms against the formula in
its docstring."""

import math

import pytest
import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.tasks import EnvConfig, make_env
from oscar.tasks.rewards import RewardTerm, axis_alignment, reward_terms, tanh_kernel


def test_terms_pass_their_params_keep_their_order_and_have_unique_names():
    calls = []

    def scaled(env, scale):
        calls.append((env, scale))
        return torch.full((2,), scale)

    terms = (RewardTerm("b", scaled, {"scale": 3.0}), RewardTerm("a", lambda env: torch.ones(2)))
    values = reward_terms("env", terms)
    assert list(values) == ["b", "a"] and calls == [("env", 3.0)]
    torch.testing.assert_close(values["b"], torch.full((2,), 3.0))
    with pytest.raises(TypeError):
        terms[0].params["scale"] = 1.0  # read-only
    with pytest.raises(ValueError, match="two reward terms are named 'b'"):
        reward_terms("env", (*terms, terms[0]))


def test_kernels():
    x = torch.tensor([0.0, 0.1, 1.0], dtype=torch.float64)
    torch.testing.assert_close(tanh_kernel(x, 10.0), 1 - torch.tanh(10 * x))
    assert tanh_kernel(x, 10.0)[0] == 1.0
    ez, ex = torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0])
    a, b = torch.stack((ez, ez, ez)), torch.stack((ez, ex, -ez))
    torch.testing.assert_close(axis_alignment(a, b), torch.tensor([1.0, 0.5, 0.0]))


def test_trace_reward_is_the_docstring_formula_against_the_previous_goal():
    env = make_env("trace", "finetune", EnvConfig(num_envs=3, controller="osc", seed=4))
    for _ in range(3):
        _, reward, _, extras = env.step(2 * torch.rand(3, env.num_actions) - 1)
    rows, step = torch.arange(3), env.episode_length_buf - 1  # the goal the action was chosen for
    goal_pos, goal_quat = env.path_pos[rows, step], env.path_quat[rows, step]
    be = env.backend
    d = (goal_pos - be.ee_pos).norm(dim=-1)
    g, e = quat_to_matrix(goal_quat), quat_to_matrix(be.ee_quat)
    cos_z, cos_y = (g[..., 2] * e[..., 2]).sum(-1), (g[..., 1] * e[..., 1]).sum(-1)
    r_ori = 0.5 * (0.5 * (1 + cos_z) + 0.5 * (1 + cos_y))
    expected = r_ori * (1 - torch.tanh(10 * d)) * 0.1  # the cursive lead-in's scale
    torch.testing.assert_close(reward, expected.float())
    assert [term.name for term in env.reward_terms] == ["dist", "ori"]
    assert set(extras["log"]) >= {"Reward/dist", "Reward/ori", "Reward/error_mm"}


def test_push_reward_is_the_docstring_formula():
    env = make_env("push", "zero_shot", EnvConfig(num_envs=3, controller="osc", seed=2))
    for _ in range(3):
        _, reward, _, extras = env.step(2 * torch.rand(3, env.num_actions) - 1)
    t, be = env.task, env.backend
    p = be.body_pos("puck") - be.ee_pos
    reach = 0.5 * (1 - torch.tanh(10 * p.norm(dim=-1))) + 0.5 * (1 - torch.tanh(10 * p[:, 2].abs()))
    contact = (
        (be.contact_force("weight").norm(dim=-1) > 0.25)
        & (env.arm_contact_force() == 0)
        & (p.norm(dim=-1) < 5 * env.puck_size)
    ).double()
    press = (env.press_force() > 10.0).double()
    target = 1 - torch.tanh(10 * (env.current_target() - be.body_pos("puck")).norm(dim=-1))
    goal = env.goal_reached().double()
    shaping = 0.5 * target * 5.0 / t.num_tiles + 0.1 * reach + 0.05 * contact
    expected = 5.0 * env.completed() - 0.1 * press + torch.maximum(shaping, 5.0 * goal)
    torch.testing.assert_close(reward, expected.float())
    assert t.r_goal == 5.0 and not math.isclose(reach.min().item(), 1.0)
    torch.testing.assert_close(extras["log"]["Reward/reach"], reach.mean())
