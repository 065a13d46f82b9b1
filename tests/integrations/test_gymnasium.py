"""The Gymnasium vector envs: registry, spaces, Gymnasium's own checks, and the same episodes as
the project's env for the same seed and actions."""

from __future__ import annotations

import warnings
from typing import Any

import pytest
import torch

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import (  # noqa: E402
    check_reset_options,
    check_reset_seed_determinism,
    check_returned_data_not_reused,
    check_space_limit,
)
from gymnasium.utils.passive_env_checker import (  # noqa: E402
    check_action_space,
    check_observation_space,
)
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

from oscar.dynamics import DynamicsModel  # noqa: E402
from oscar.errors import UserError  # noqa: E402
from oscar.integrations.gymnasium import (  # noqa: E402
    ENTRY_POINT,
    OBSERVATION_GROUPS,
    TaskVectorEnv,
    env_id,
    env_ids,
)
from oscar.tasks import EnvConfig, make_env, task_names  # noqa: E402
from oscar.tasks.episodes import METRIC_PREFIX  # noqa: E402

N = 2


def make(task: str, **kwargs: Any) -> VectorEnv:
    return gymnasium.make_vec(env_id(task), num_envs=kwargs.pop("num_envs", N), nthread=1, **kwargs)


class NumpyView(VectorWrapper):
    """The env's outputs as NumPy arrays sharing the tensors' memory (CPU), for the checkers
    written for NumPy envs; sharing keeps their data-reuse check meaningful."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        return _numpy(self.env.reset(seed=seed, options=options))

    def step(self, actions: Any) -> Any:
        return _numpy(self.env.step(actions))


def _numpy(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        return x.numpy()
    if isinstance(x, dict):
        return {k: _numpy(v) for k, v in x.items()}
    if isinstance(x, tuple):
        return tuple(_numpy(v) for v in x)
    return x


def test_every_task_is_registered_as_a_vector_env():
    assert env_ids() == [f"oscar/{t.capitalize()}-v0" for t in task_names()]
    for task in task_names():
        spec = gymnasium.spec(env_id(task))
        assert spec.vector_entry_point == ENTRY_POINT and spec.entry_point is None
        assert spec.kwargs == {"task": task}
    env = make("trace", distribution="zero_shot", controller="osc_fixed", seed=3)
    assert isinstance(env, TaskVectorEnv) and env.spec.id == "oscar/Trace-v0"
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    te = env.task_env
    assert (te.task.distribution, te.cfg.controller, te.cfg.seed) == ("zero_shot", "osc_fixed", 3)
    assert te.num_envs == env.num_envs == N and te.cfg.nthread == 1


@pytest.mark.parametrize("task", task_names())
def test_spaces_pass_gymnasiums_checks_and_hold_the_observations(task):
    env = make(task)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checkers warn on ill-formed spaces
        check_observation_space(env.single_observation_space)
        check_action_space(env.single_action_space)
        check_space_limit(env.single_action_space, "action")
    obs_space, act_space = env.single_observation_space, env.single_action_space
    assert set(obs_space.spaces) == set(OBSERVATION_GROUPS)
    assert act_space.shape == (env.task_env.num_actions,) and act_space.dtype == "float32"
    assert (act_space.low == -1).all() and (act_space.high == 1).all()
    assert env.observation_space == batch_space(obs_space, N)
    assert env.action_space == batch_space(act_space, N)
    obs, info = env.reset(seed=0)
    assert info == {}
    raw = env.task_env.get_observations()
    for group in OBSERVATION_GROUPS:
        assert obs[group].device == env.device and obs[group].dtype == torch.float32
        assert torch.equal(obs[group], raw[group])
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert _numpy(obs) in env.observation_space
    for x, dtype in ((reward, torch.float32), (terminated, torch.bool), (truncated, torch.bool)):
        assert isinstance(x, torch.Tensor) and x.shape == (N,) and x.dtype == dtype
    assert "log" in info and "final_info" not in info


def test_gymnasiums_reset_and_data_checks():
    env = NumpyView(make("pour", num_envs=1))
    check_reset_seed_determinism(env)
    check_reset_options(env)
    check_returned_data_not_reused(env)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"controller": "os"}, r"unknown controller 'os' of oscar/Trace-v0; valid: \[.*'osc'"),
        ({"distribution": "test"}, r"unknown distribution 'test'.*\['train', 'zero_shot'"),
        ({"frame_stak": 2}, r"unknown option 'frame_stak'.*'frame_stack'"),
        ({"task": "pick"}, r"unknown task 'pick'; valid: \[.*'trace'"),
    ],
)
def test_bad_keywords_name_the_valid_choices(kwargs, message):
    with pytest.raises(UserError, match=message):
        gymnasium.make_vec("oscar/Trace-v0", num_envs=1, **kwargs)


def test_bad_reset_options_and_the_missing_single_env_entry():
    env = make("trace")
    with pytest.raises(UserError, match="takes no reset options"):
        env.reset(options={"reset_mask": None})
    with pytest.raises(gymnasium.error.Error, match="entry_point is not specified"):
        gymnasium.make("oscar/Trace-v0")


@pytest.mark.parametrize("task", task_names())
def test_random_policy_matches_the_projects_env(task):
    """A random action sequence, the same seed: the vector env's observations, rewards, flags,
    episode returns and metrics equal the project's env's, through a time-out and the next
    episode; the vector env was built from another seed and reseeded by `reset`."""
    seed = 11
    ours = make_env(task, env=EnvConfig(num_envs=N, seed=seed, nthread=1))
    env = make(task, seed=seed + 1)
    obs, _ = env.reset(seed=seed)  # rebuilds the task env from `seed`
    assert torch.equal(obs["policy"], ours.get_observations()["policy"])
    steps = ours.max_episode_length + 30
    actions = (
        2 * torch.rand(steps, N, ours.num_actions, generator=torch.Generator().manual_seed(0)) - 1
    )
    returns = torch.zeros(N)
    episodes = 0
    for t in range(steps):
        obs, reward, terminated, truncated, info = env.step(actions[t])
        want_obs, want_reward, dones, extras = ours.step(actions[t])
        returns += want_reward
        for group in OBSERVATION_GROUPS:
            assert torch.equal(obs[group], want_obs[group]), (t, group)
        assert torch.equal(reward, want_reward), t
        assert torch.equal(truncated, extras["time_outs"]) and not (terminated & truncated).any()
        assert torch.equal(terminated | truncated, dones), t
        assert ("final_info" in info) == bool(dones.any())
        if dones.any():
            final, ids = info["final_info"], dones.nonzero().squeeze(-1)
            assert torch.equal(info["_final_info"], dones)
            assert torch.equal(final["episode_return"][ids], returns[ids])
            assert (final["episode_length"][ids] == ours.max_episode_length).all()
            metrics = {
                k[len(METRIC_PREFIX) :]: v
                for k, v in extras["log"].items()
                if k.startswith(METRIC_PREFIX)
            }
            assert metrics and set(final) == {
                *metrics,
                "episode_return",
                "episode_length",
                *(f"_{k}" for k in (*metrics, "episode_return", "episode_length")),
            }
            for key, value in metrics.items():
                assert torch.equal(final[key][ids], value) and torch.equal(final[f"_{key}"], dones)
            returns[ids] = 0.0
            episodes += ids.numel()
    assert episodes == N  # every env timed out once, then went on equal in its next episode


def test_oscar_takes_its_learned_model_as_the_dynamics_keyword():
    with pytest.raises(ValueError, match="needs a dynamics model.*dynamics='oracle'"):
        make("trace", controller="oscar")
    torch.manual_seed(0)
    model = DynamicsModel()
    ours = make_env(
        "trace", env=EnvConfig(num_envs=N, controller="oscar", nthread=1), dynamics=model
    )
    env = make("trace", controller="oscar", dynamics=model, seed=5)
    env.reset(seed=0)  # rebuilt: the new task env reads the same model
    assert env.task_env.dynamics.model is model
    actions = 2 * torch.rand(5, N, 18, generator=torch.Generator().manual_seed(1)) - 1
    for a in actions:
        assert torch.equal(env.step(a)[1], ours.step(a)[1])
