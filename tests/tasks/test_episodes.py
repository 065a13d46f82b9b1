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


class DrawingStubEnv(StubEnv):
    """A stub whose episodes each draw a parameter at their reset: env i's k-th episode has
    `level` 10 k + i (a (2,) `pair` beside it), redrawn inside `step` as a TaskEnv does."""

    def episode_parameters(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        level = 10.0 * self.episode[env_ids] + env_ids
        return {"level": level, "pair": torch.stack((level, -level), dim=-1)}


def test_each_episode_keeps_the_parameters_drawn_for_it_not_the_next_ones():
    env = DrawingStubEnv([[2, 3, 1], [4, 1, 1], [1] * 6])
    ran = run_episodes(env, policy, episodes=2)
    # the order of the first test: envs 2, 0, 2, 1, 0, 1 and their episodes 0, 0, 1, 0, 1, 1
    assert ran.envs.tolist() == [2, 0, 2, 1, 0, 1] == ran.metrics["env"].tolist()
    assert ran.parameters["level"].tolist() == [2, 0, 12, 1, 10, 11]
    assert ran.parameters["pair"].shape == (6, 2)
    assert torch.equal(ran.parameters["pair"][:, 1], -ran.parameters["level"])
    assert run_episodes(StubEnv([[1]]), policy).parameters == {}  # an env without the hook


def test_trace_records_what_the_simulator_ran_each_episode_with():
    """Trace episodes of 12 steps on 3 envs, 2 each: every recorded ball mass, joint friction,
    damping, armature and inertia offset is the value in the env's MuJoCo model during that
    episode (read back mid-episode), and the recorded circle is the path the env's goal
    followed: every goal point lies at the recorded radius from the recorded centre, in the
    plane of the recorded normal."""
    import dataclasses

    from oscar.robot.panda import JOINT_NAMES, LINK_NAMES
    from oscar.tasks import EnvConfig, make_env, task_config

    task = dataclasses.replace(task_config("trace", "train"), episode_length=12)
    env = make_env("trace", "train", EnvConfig(num_envs=3, seed=5), task_cfg=task)
    model = env.backend.model
    dofs = [model.joint(j).dofadr[0] for j in JOINT_NAMES]
    links = [model.body(name).id for name in LINK_NAMES[1:]]
    seen: dict[int, dict] = {}  # env -> what its model held mid-episode, and its goal path
    ended: list[dict] = []

    def reading_policy(e):
        for i in range(e.num_envs):
            if int(e.episode_length_buf[i]) == 5:
                m = e.backend.env_model(i)
                seen[i] = {
                    "ball_mass": m.body("ball").mass[0],
                    "friction": m.dof_frictionloss[dofs].copy(),
                    "damping": m.dof_damping[dofs].copy(),
                    "armature": m.dof_armature[dofs].copy(),
                    "inertia_offset": m.body_inertia[links] - model.body_inertia[links],
                    "path": e.path_pos[i].clone(),
                }
        return torch.zeros(e.num_envs, e.num_actions)

    def on_step(step, dones, finished):
        ended.extend(seen[i] for i in dones.nonzero().squeeze(-1).tolist() if finished[i] < 2)

    ran = run_episodes(env, reading_policy, episodes=2, on_step=on_step)
    p = ran.parameters
    assert len(ended) == ran.envs.numel() == 6
    assert len(set(p["ball_mass"].tolist())) == 6  # every episode drew its own
    for k, truth in enumerate(ended):
        assert p["ball_mass"][k].item() == pytest.approx(truth["ball_mass"], rel=1e-12)
        for key in ("friction", "damping", "armature"):
            assert p[key][k].numpy() == pytest.approx(truth[key], rel=1e-12)
        assert truth["inertia_offset"] == pytest.approx(p["inertia_offset"][k].item(), rel=1e-9)
        rel = truth["path"] - p["path_center"][k]  # (L, 3) the goal positions, from the centre
        assert rel.norm(dim=-1).numpy() == pytest.approx(p["path_radius"][k].item(), abs=1e-12)
        assert (rel @ p["path_normal"][k]).abs().max() < 1e-12
