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


def _touching(env, bodies: set[int], static: set[int]) -> torch.Tensor:
    """(N,) bool: env i has a MuJoCo contact between one of `bodies` and a static body now."""
    m, out = env.backend.model, []
    for i in range(env.num_envs):
        d = env.backend.env_data(i)
        pairs = {
            (int(m.geom_bodyid[c.geom[0]]), int(m.geom_bodyid[c.geom[1]]))
            for c in d.contact[: d.ncon]
        }
        out.append(
            any((a in bodies and b in static) or (b in bodies and a in static) for a, b in pairs)
        )
    return torch.tensor(out)


def test_with_flag_payload_contacts_the_weight_on_the_platform_flags_its_samples():
    """Push, the weight pressed down onto what lies under it (the links touching nothing): with
    `flag_payload_contacts` every step whose last substep has a weight-static contact in
    MuJoCo's contact list is flagged (and not clean), without it no step is; the physics is the
    same, bit for bit."""
    from oscar.sim.scene import validity_bodies
    from oscar.tasks.scripted import osc_command

    envs = [
        make_env("push", "train", EnvConfig(num_envs=2, controller="osc_fixed", seed=4, **kw))
        for kw in ({}, {"flag_payload_contacts": True})
    ]
    model = envs[0].backend.model
    found = validity_bodies(model, ("weight",))
    static, links = set(found.static), set(found.arm)
    weight = {b for b in range(model.nbody) if b not in links and b not in static}
    weight = {b for b in weight if model.body(b).name == "weight"}
    assert weight, "the push scene has its weight body"
    down = torch.tensor([[0.0, 0.0, -0.05]], dtype=torch.float64).expand(2, 3)
    T = envs[0].cfg.history_length
    pressed = 0
    for _ in range(60):
        samples = []
        for env in envs:
            obs, *_ = env.step(osc_command(env, down, torch.zeros_like(down)))
            samples.append(DynamicsSample.from_flat(obs["dynamics"], T, 7))
        plain, flagged = samples
        assert torch.equal(envs[0].backend.q, envs[1].backend.q)
        on_surface = _touching(envs[1], weight, static)
        assert not _touching(envs[1], links, static).any()  # only the weight reaches down
        assert flagged.arm_world_contact[on_surface].all()
        assert not flagged.clean[on_surface].any()
        assert not plain.arm_world_contact.any()  # the weight's contacts are the task's own
        pressed += int(on_surface.sum())
    assert pressed > 40  # of 120 env steps: the weight rests on the surface most of the time
