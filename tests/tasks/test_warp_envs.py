"""The task envs on the warp backend (MuJoCo Warp on Warp's CPU device, few envs, few steps):
trace, push and pour build, step and reset there, with the same random draws as on the cpu
backend, and their rewards follow the cpu backend's (trace's to 1e-4).

The env's random numbers come from one CPU generator on every backend (`TaskEnv.generator`), so
an env of either backend with the same seed gets the same reset poses, joint parameters, paths,
payloads and cups, and the same random commands. What differs is the physics' precision: MuJoCo
Warp steps in float32, C MuJoCo in float64. Each scene costs Warp a kernel compile (tens of
seconds on a fresh kernel cache), so each task's env pair is built once per module.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

pytest.importorskip(
    "mujoco_warp", reason="the warp backend needs the gpu extra: pip install 'oscar-mujoco[gpu]'"
)

from oscar.tasks import EnvConfig, TaskEnv, make_env, task_config  # noqa: E402
from oscar.tasks.scripted import random_policy  # noqa: E402

N = 3
EPISODE = 10
"""Episode length of the test envs: step EPISODE times every env out (and resets it)."""
STEPS = EPISODE + 2
REWARD_ATOL = {"trace": 1e-4, "push": 1e-3, "pour": 1e-3}
"""Largest reward difference, warp against cpu, over the STEPS policy steps (4 substeps each)
from the same reset. Trace's float32 rewards stay within ~1e-6 of the float64 ones; push's
puck and pour's balls touch and roll, so theirs can drift faster."""


def pair(task: str) -> dict[str, TaskEnv]:
    """An env of `task` (train distribution, OSC) on each backend, with one seed."""
    cfg = dataclasses.replace(task_config(task, "train"), episode_length=EPISODE)
    return {
        backend: make_env(
            task,
            "train",
            EnvConfig(num_envs=N, controller="osc", seed=5, backend=backend, device="cpu"),
            task_cfg=cfg,
        )
        for backend in ("cpu", "warp")
    }


@pytest.fixture(scope="module", params=["trace", "push", "pour"])
def envs(request) -> tuple[str, dict[str, TaskEnv]]:
    return request.param, pair(request.param)


def test_envs_build_step_and_reset_on_warp_with_the_cpu_backends_draws(envs):
    task, both = envs
    warp, cpu = both["warp"], both["cpu"]
    assert warp.device == torch.device("cpu") and type(warp.backend).__name__ == "MujocoWarpBackend"
    # the same draws: reset poses (float32 in Warp), joint parameters, the task's own
    torch.testing.assert_close(warp.backend.q, cpu.backend.q, rtol=0, atol=1e-6)
    for key, value in cpu.joint_params.items():
        assert torch.equal(warp.joint_params[key], value), key
    obs = {b: env.get_observations() for b, env in both.items()}
    assert {k: v.shape for k, v in obs["warp"].items()} == {
        k: v.shape for k, v in obs["cpu"].items()
    }
    torch.testing.assert_close(obs["warp"]["critic"], obs["cpu"]["critic"], rtol=0, atol=1e-5)
    rewards = {b: [] for b in both}
    for step in range(STEPS):
        for backend, env in both.items():
            obs, reward, dones, extras = env.step(random_policy(env))
            assert all(torch.isfinite(v).all() for v in obs.values()), (backend, step)
            assert obs["policy"].device == env.device and reward.device == env.device
            rewards[backend].append(reward)
            if step == EPISODE - 1:  # the time limit: every env reset, its metrics logged
                assert dones.all() and extras["time_outs"].all(), backend
                assert any(k.startswith("Metric/") for k in extras["log"]), backend
        if step == EPISODE - 1:
            for key, value in cpu.joint_params.items():  # drawn again, the same
                assert torch.equal(warp.joint_params[key], value), key
    assert warp.num_diverged == cpu.num_diverged == 0
    diff = (torch.stack(rewards["warp"]) - torch.stack(rewards["cpu"])).abs().max().item()
    assert diff <= REWARD_ATOL[task], (task, diff)
    assert torch.stack(rewards["cpu"]).abs().max() > 10 * REWARD_ATOL[task]  # not all zero
