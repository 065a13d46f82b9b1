"""The episode loop against a scripted stub env whose episodes, rewards and metrics are known."""

import pytest
import torch

from oscar.tasks import run_episodes


class StubEnv:
    """N envs whose k-th episodes last `lengths[i][k]` steps; env i earns i + 1 per step; its
    episode metrics are its id and the episode's index."""

    def __init__(self, lengths: list[list[int]]):
        self.lengths = lengths
        self.num_envs, self.num_actions = len(lengths), 1
        self.device = torch.device("cpu")  # where its tensors live, as a VecEnv says
        self.t = torch.zeros(self.num_envs, dtype=torch.long)
        self.episode = torch.zeros(self.num_envs, dtype=torch.long)
        self.calls = 0

    def step(self, actions: torch.Tensor):
        assert actions.shape == (self.num_envs, 1)
        self.t += 1
        length = torch.tensor([self.lengths[i][int(k)] for i, k in enumerate(self.episode)])
        dones = self.t >= length
        log = {"Reward/constant": torch.tensor(1.0)}
        ids = dones.nonzero().squeeze(-1)
        if ids.numel():
            log["Metric/env"] = ids.float()
            log["Metric/episode"] = self.episode[ids].float()
            self.t[ids] = 0
            self.episode[ids] += 1
        reward = torch.arange(1, self.num_envs + 1, dtype=torch.float32)
        return None, reward, dones, {"log": log, "time_outs": dones}


def policy(env: StubEnv) -> torch.Tensor:
    env.calls += 1
    return torch.zeros(env.num_envs, 1)


def test_each_env_contributes_its_first_episodes_in_the_order_they_end():
    env = StubEnv([[2, 3, 1], [4, 1, 1], [1] * 6])
    seen = []
    ran = run_episodes(
        env, policy, episodes=2, on_step=lambda k, d, f: seen.append((k, d.tolist(), f.tolist()))
    )
    # step 1: env 2 ends; 2: envs 0 and 2; 3-5: env 2 (dropped), 4: env 1; 5: envs 0 and 1
    assert ran.metrics["env"].tolist() == [2, 0, 2, 1, 0, 1]
    assert ran.metrics["episode"].tolist() == [0, 0, 1, 0, 1, 1]
    assert ran.returns.tolist() == [3, 2, 3, 8, 3, 2]  # (i + 1) x the episode's length
    assert ran.returns.dtype == torch.float32 and set(ran.metrics) == {"env", "episode"}
    assert env.calls == 5 and [k for k, _, _ in seen] == [0, 1, 2, 3, 4]
    assert seen[1] == (1, [True, False, True], [0, 0, 1])  # finished counts before the step
    assert seen[4][2] == [1, 1, 4]


def test_one_episode_each_and_bad_counts():
    env = StubEnv([[3], [1, 5]])
    ran = run_episodes(env, policy)
    assert ran.metrics["env"].tolist() == [1, 0] and ran.returns.tolist() == [2, 3]
    with pytest.raises(ValueError, match="at least 1"):
        run_episodes(env, policy, episodes=0)
