"""The nominal model (osc_nominal's dynamics source) against MuJoCo's true values: equal on the
bare arm without randomization, and off by exactly the payload's rigid-body terms with one."""

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import RobotState
from oscar.controllers.registry import default_dynamics_source
from oscar.dynamics.nominal import NominalDynamics
from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER
from oscar.sim.randomization import JointRandomization, fixed
from oscar.tasks import EnvConfig, make_env, task_config

N = 5
NO_RANDOMIZATION = JointRandomization(fixed(0.0), fixed(0.0), fixed(0.0), fixed(0.0))


def _env(payload: bool, controller: str = "osc_nominal"):
    cfg = dataclasses.replace(
        task_config("trace", "train"), payload=payload, joints=NO_RANDOMIZATION
    )
    return make_env(
        "trace", "train", EnvConfig(num_envs=N, controller=controller, seed=3), task_cfg=cfg
    )


def _random_state(env, seed: int = 0) -> None:
    """Put the envs at random joint positions and velocities (views current)."""
    g = torch.Generator().manual_seed(seed)
    low, high = torch.from_numpy(JOINT_LOWER), torch.from_numpy(JOINT_UPPER)
    q = low + (high - low) * torch.rand(N, 7, generator=g, dtype=torch.float64)
    qd = 2 * torch.rand(N, 7, generator=g, dtype=torch.float64) - 1
    env.backend.reset(torch.arange(N), q, qd)


def test_osc_nominal_gets_the_nominal_model_by_default():
    assert default_dynamics_source("osc_nominal") == "nominal"
    assert default_dynamics_source("oscar") is None
    env = _env(payload=True)
    assert isinstance(env.dynamics, NominalDynamics)
    assert env.controller.name == "osc_nominal" and env.num_actions == 18


def test_equals_mujoco_on_the_bare_arm_without_randomization():
    env = _env(payload=False)
    be = env.backend
    for seed in range(3):
        _random_state(env, seed)
        nominal = env.dynamics
        torch.testing.assert_close(
            nominal.mass_matrix(be.q.clone()), be.mass_matrix, rtol=0, atol=1e-12
        )
        torch.testing.assert_close(nominal.gravity(be.q.clone()), be.gravity, rtol=0, atol=1e-12)
        torch.testing.assert_close(
            nominal.coriolis(be.q.clone(), be.qd.clone()), be.bias - be.gravity, rtol=0, atol=1e-12
        )


def test_differs_from_mujoco_by_the_payloads_rigid_body_terms():
    """True minus nominal is the welded pitcher's m Jp^T Jp + Jr^T I_world Jr and -m Jp^T g_world
    (mj_jacBodyCom at the pitcher's centre of mass), and nothing else."""
    env = _env(payload=True)
    be = env.backend
    _random_state(env, 1)
    q = be.q.clone()
    d_mass = be.mass_matrix - env.dynamics.mass_matrix(q)
    d_grav = be.gravity - env.dynamics.gravity(q)
    for i in range(N):
        model, data = be.env_model(i), be.env_data(i)
        mujoco.mj_forward(model, data)
        b = model.body("pitcher").id
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacBodyCom(model, data, jp, jr, b)
        jp, jr = jp[:, :7], jr[:, :7]
        rot = data.ximat[b].reshape(3, 3)
        inertia = rot @ np.diag(model.body_inertia[b]) @ rot.T
        m = model.body_mass[b]
        expected_mass = m * jp.T @ jp + jr.T @ inertia @ jr
        expected_grav = -m * jp.T @ model.opt.gravity
        np.testing.assert_allclose(d_mass[i].numpy(), expected_mass, atol=1e-10)
        np.testing.assert_allclose(d_grav[i].numpy(), expected_grav, atol=1e-10)
        assert np.abs(expected_grav).max() > 0.1  # the payload matters at this pose


def test_osc_nominal_torques_equal_oscs_on_the_bare_arm():
    """On the bare, unrandomized arm the nominal model is the true one, so osc_nominal's torques
    are osc's for the same command and state."""
    envs = {c: _env(payload=False, controller=c) for c in ("osc", "osc_nominal")}
    command = 2 * torch.rand(N, 18, generator=torch.Generator().manual_seed(0)) - 1
    torques = {}
    for name, env in envs.items():
        env.backend.reset(torch.arange(N), torch.from_numpy(DEFAULT_QPOS["trace"]).expand(N, 7))
        state = RobotState.from_backend(env.backend)
        env.controller.set_command(command.double(), state)
        torques[name] = env.controller.control(state, env.dynamics)
    torch.testing.assert_close(torques["osc_nominal"], torques["osc"], rtol=0, atol=1e-9)
    assert torques["osc"].abs().max() > 1.0


def test_shape_is_checked():
    with pytest.raises(ValueError, match=r"q must have shape \(2, 7\)"):
        NominalDynamics(2, nthread=1).gravity(torch.zeros(3, 7, dtype=torch.float64))
