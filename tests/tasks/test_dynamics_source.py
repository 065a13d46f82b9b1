"""The dynamics-source factory: each name builds the model it names (checked against MuJoCo's own
functions), a learned model is conditioned on the history, and bad requests are named with the
valid choices before the env builds anything."""

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import controller_names
from oscar.controllers.registry import default_dynamics_source
from oscar.dynamics import DynamicsModel
from oscar.dynamics.model import model_variant
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER, PandaConfig, build_panda
from oscar.tasks import EnvConfig, make_env, task_config
from oscar.tasks.dynamics_source import (
    dynamics_source_names,
    make_dynamics_source,
    resolve_dynamics_source,
)
from oscar.tasks.trace import TraceEnv

N = 3


@pytest.fixture(scope="module")
def env():
    """A trace env (payload, randomized joints) at random joint positions and velocities."""
    env = make_env("trace", "train", EnvConfig(num_envs=N, controller="osc", nthread=1, seed=2))
    g = torch.Generator().manual_seed(0)
    low, high = torch.from_numpy(JOINT_LOWER), torch.from_numpy(JOINT_UPPER)
    q = low + (high - low) * torch.rand(N, 7, generator=g, dtype=torch.float64)
    env.backend.reset(
        torch.arange(N), q, 2 * torch.rand(N, 7, generator=g, dtype=torch.float64) - 1
    )
    return env


def _mujoco_terms(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """The arm's (7, 7) inertia and (7,) bias torques of one MuJoCo model and data."""
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    return mass[:7, :7], data.qfrc_bias[:7].copy()


def test_the_named_sources_are_mujocos_model_of_the_scene_and_of_the_bare_arm(env):
    assert dynamics_source_names() == ["oracle", "nominal"]
    be, T = env.backend, env.cfg.history_length
    q, qd = be.q.clone(), be.qd.clone()
    oracle = make_dynamics_source("oracle", be, T)
    nominal = make_dynamics_source("nominal", be, T, nthread=1)
    bare = build_panda(PandaConfig(floor=False)).compile()
    for source in (oracle, nominal):
        source.condition(env.history.window)  # the named sources read no history
    for i in range(N):
        true_mass, true_bias = _mujoco_terms(be.env_model(i), be.env_data(i))
        data = mujoco.MjData(bare)
        data.qpos[:7], data.qvel[:7] = q[i].numpy(), qd[i].numpy()
        bare_mass, bare_bias = _mujoco_terms(bare, data)
        for source, mass, bias in ((oracle, true_mass, true_bias), (nominal, bare_mass, bare_bias)):
            np.testing.assert_allclose(source.mass_matrix(q)[i].numpy(), mass, rtol=0, atol=1e-10)
            total = source.coriolis(q, qd) + source.gravity(q)
            np.testing.assert_allclose(total[i].numpy(), bias, rtol=0, atol=1e-9)
    # the payload and the randomized armature: the two models differ
    assert (oracle.mass_matrix(q) - nominal.mass_matrix(q)).abs().max() > 1e-3


def test_a_learned_model_is_conditioned_on_the_window_it_is_given(env):
    torch.manual_seed(0)
    model = DynamicsModel(model_variant("oscar")).double()
    be, T = env.backend, env.cfg.history_length
    source = make_dynamics_source(model, be, T)
    q = be.q.clone()
    g = torch.Generator().manual_seed(1)
    windows = [torch.randn(N, T, 28, generator=g, dtype=torch.float64) for _ in range(2)]
    gravities = []
    for window in windows:
        source.condition(window)
        with torch.no_grad():
            expected = model.dynamics(q, torch.zeros_like(q), model.encode(window))
        torch.testing.assert_close(source.mass_matrix(q), expected.H, rtol=0, atol=0)
        torch.testing.assert_close(source.gravity(q), expected.g, rtol=0, atol=0)
        gravities.append(source.gravity(q))
    assert not torch.equal(*gravities)  # the extrinsics latent moves the model
    with pytest.raises(ValueError, match=f"reads {T}"):
        make_dynamics_source(model, be, T + 1)


def test_bad_requests_name_the_bad_source_and_the_valid_choices(env):
    valid = r"valid: \['oracle', 'nominal'\] or a learned model"
    with pytest.raises(ValueError, match=f"unknown dynamics source 'orcale'; {valid}"):
        make_dynamics_source("orcale", env.backend, env.cfg.history_length)
    with pytest.raises(ValueError, match=f"unknown dynamics source 'orcale'; {valid}"):
        resolve_dynamics_source("oscar", True, "orcale", env.device)
    with pytest.raises(TypeError, match=f"unknown dynamics source of type float; {valid}"):
        resolve_dynamics_source("oscar", True, 3.0, env.device)
    with pytest.raises(ValueError, match="'oscar' needs a dynamics model"):
        resolve_dynamics_source("oscar", True, None, env.device)
    # a controller that reads no model ignores the request; the others get their default
    assert resolve_dynamics_source("ik", False, "orcale", env.device) is None
    assert resolve_dynamics_source("osc_nominal", True, None, env.device) == "nominal"
    for name in controller_names():
        assert default_dynamics_source(name) in (None, *dynamics_source_names())


def test_an_env_checks_its_dynamics_source_before_it_builds_its_scene(monkeypatch):
    def no_scene(self, panda):
        raise AssertionError("the scene was built before the source was checked")

    monkeypatch.setattr(TraceEnv, "_build_scene", no_scene)
    cfg = dataclasses.replace(task_config("trace", "train"), payload=False)
    with pytest.raises(ValueError, match="unknown dynamics source 'orcale'"):
        make_env(
            "trace", env=EnvConfig(num_envs=1, controller="oscar"), dynamics="orcale", task_cfg=cfg
        )
