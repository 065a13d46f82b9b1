"""The `arm` pretraining distribution's start poses, and the base scorer of
benchmarks/pretrain_quality.py against MuJoCo's own M and g."""

import importlib.util
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers.rotations import quat_angle, quat_from_rotvec, quat_mul
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER
from oscar.tasks import EnvConfig, default_sample_state, make_env
from oscar.tasks.pretrain import PretrainEnv, pretrain_config, uniform_poses

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "pretrain_quality.py"


def benchmark():
    spec = importlib.util.spec_from_file_location("pretrain_quality", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("margin", [0.0, 0.05, 0.15])
def test_uniform_poses_fill_the_joint_ranges_less_the_margin(margin):
    """Over many draws each joint's poses reach both ends of its range less the margin, never
    past them, with a uniform law's mean and standard deviation (closed form)."""
    q = uniform_poses(20000, margin, torch.Generator().manual_seed(0)).numpy()
    span = JOINT_UPPER - JOINT_LOWER
    lo, hi = JOINT_LOWER + margin * span, JOINT_UPPER - margin * span
    assert (q >= lo).all() and (q <= hi).all()
    assert (q.min(0) - lo < 0.005 * span).all() and (hi - q.max(0) < 0.005 * span).all()
    np.testing.assert_allclose(q.mean(0), (lo + hi) / 2, atol=0.01 * span.max())
    np.testing.assert_allclose(q.std(0), (hi - lo) / math.sqrt(12), rtol=0.02)


def starts_anywhere(env) -> np.ndarray:
    """(N,) whether each env's episode started off the default reset (0.25 rad about the
    default pose: a uniform draw is inside it with probability below 1e-6)."""
    q, home = env.backend.q.cpu().numpy(), env.default_qpos.cpu().numpy()
    return (np.abs(q - home) > 0.25 + 1e-9).any(1)


def test_arm_episodes_start_anywhere_in_the_joint_ranges_touching_nothing():
    """The `arm` distribution's resets: about half start near the default pose, the others at
    poses inside the ranges less the margin, spread like a uniform draw, the arm in contact with
    nothing, and the first step holds them there (no jump from a stale state)."""
    task = pretrain_config("arm")
    assert (task.anywhere_fraction, task.reset_margin) == (0.5, 0.05)
    env = make_env("pretrain", "arm", EnvConfig(num_envs=64, controller="osc", seed=1, nthread=1))
    assert isinstance(env, PretrainEnv)
    anywhere = starts_anywhere(env)
    assert 16 < anywhere.sum() < 48  # binomial(64, 0.5): outside with probability < 1e-4
    q = env.backend.q.cpu().numpy()
    span = JOINT_UPPER - JOINT_LOWER
    assert (q >= JOINT_LOWER + 0.05 * span - 1e-9).all()
    assert (q <= JOINT_UPPER - 0.05 * span + 1e-9).all()
    # the draws' spread against the uniform law's 0.9 span / sqrt(12) (about 0.26 span)
    assert (q[anywhere].std(0) > 0.6 * 0.9 * span / math.sqrt(12)).all()
    for i in np.flatnonzero(anywhere)[:8]:
        data = env.backend.env_data(int(i))
        mujoco.mj_forward(env.backend.env_model(0), data)
        assert data.ncon == 0, f"env {i} starts in contact at {q[i]}"
    default = make_env(
        "pretrain", "workspace", EnvConfig(num_envs=64, controller="osc", seed=1, nthread=1)
    )
    assert not starts_anywhere(default).any()
    env.step(torch.zeros(env.num_envs, env.num_actions))
    assert np.abs(env.backend.q.cpu().numpy() - q).max() < 0.05  # one 20 ms step from rest


def test_arm_paths_start_at_the_tool_and_keep_their_shape():
    """The paths of the episodes that start anywhere begin at the tool's pose; `anchor_paths`
    moves a path rigidly there: its first goal is the tool's pose, the displacements from it
    and the angles between its orientations are unchanged."""
    env = make_env("pretrain", "arm", EnvConfig(num_envs=16, controller="osc", seed=2, nthread=1))
    ee_pos, ee_quat = env.backend.ee_pos.double(), env.backend.ee_quat.double()
    anywhere = torch.from_numpy(starts_anywhere(env))
    assert anywhere.any() and not anywhere.all()
    first = (env.path_pos[:, 0] - ee_pos).norm(dim=-1)
    assert (first[anywhere] < 1e-9).all() and (first[~anywhere] > 1e-3).all()
    assert (quat_angle(env.path_quat[anywhere, 0], ee_quat[anywhere]) < 1e-6).all()
    pos, quat = env.path_pos.clone() + 0.3, env.path_quat.clone()
    turn = quat_from_rotvec(torch.tensor([0.4, -0.2, 0.9], dtype=quat.dtype))
    quat = quat_mul(turn.expand_as(quat), quat)
    env.path_pos[:], env.path_quat[:] = pos, quat
    env.anchor_paths(torch.arange(16))
    torch.testing.assert_close(env.path_pos[:, 0], ee_pos)
    assert (quat_angle(env.path_quat[:, 0], ee_quat) < 1e-6).all()
    torch.testing.assert_close(env.path_pos - env.path_pos[:, :1], pos - pos[:, :1])
    torch.testing.assert_close(
        quat_angle(env.path_quat[:, 1:], env.path_quat[:, :-1]),
        quat_angle(quat[:, 1:], quat[:, :-1]),
        atol=1e-6,
        rtol=0,
    )
    torch.testing.assert_close(
        quat_angle(env.path_quat, env.path_quat[:, :1].expand_as(quat)),
        quat_angle(quat, quat[:, :1].expand_as(quat)),
        atol=1e-6,
        rtol=0,
    )


def test_scorer_gives_mujocos_own_model_zero_and_known_errors():
    """Fed MuJoCo's own M and g the scorer reports no error; a mass matrix 10 % too large and a
    gravity 0.5 N m off on every joint give exactly those errors."""
    bench = benchmark()
    arm = bench.pretraining_arm()
    q = bench.uniform_states(50, 0.15)
    mass, grav = bench.true_dynamics(arm, q)
    assert np.allclose(mass, mass.transpose(0, 2, 1)) and (np.linalg.eigvalsh(mass) > 0).all()
    exact = bench.score(mass, grav, mass, grav)
    assert exact["H_rel_err"] == 0.0 and exact["gravity_rms_nm"] == 0.0
    assert (exact["H_entry_rel_err"] == 0.0).all() and (exact["gravity_rms_nm_joint"] == 0).all()
    off = bench.score(1.1 * mass, grav + 0.5, mass, grav)
    assert off["H_rel_err"] == pytest.approx(0.1, rel=1e-9)
    np.testing.assert_allclose(off["H_row_rel_err"], 0.1, rtol=1e-9)
    assert off["gravity_rms_nm"] == pytest.approx(0.5, rel=1e-9)
    assert off["gravity_mae_nm"] == pytest.approx(0.5, rel=1e-9)
    # the true gravity torque is the one that holds the arm still: MuJoCo's inverse dynamics
    data = mujoco.MjData(arm)
    data.qpos[:7], data.qvel[:], data.qacc[:] = q[0], 0.0, 0.0
    mujoco.mj_inverse(arm, data)
    np.testing.assert_allclose(grav[0], data.qfrc_inverse[:7], atol=1e-9)


def rigid_body_residual(model: mujoco.MjModel, q, qd, qdd, tau) -> np.ndarray:
    """(B, 7) N m: tau - (M(q) qdd + qfrc_bias(q, qd)), MuJoCo's own M and bias."""
    data, full = mujoco.MjData(model), np.zeros((7, 7))
    out = np.zeros_like(tau)
    for i in range(len(q)):
        data.qpos[:7], data.qvel[:7] = q[i], qd[i]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        out[i] = tau[i] - full @ qdd[i] - data.qfrc_bias[:7]
    return out


def test_arm_samples_hold_the_steps_midpoint_state_where_the_rigid_body_model_holds():
    """The `arm` distribution's dynamics samples hold the means of each step's start and end q
    and qd (in the sample and in the observation PPO stores); `workspace`'s the end state. At
    the midpoint the rigid-body equation with MuJoCo's own M and bias is met by the step's
    finite-difference acceleration and held torque several times better than at the end state,
    on every joint (random actions, samples in a constraint left out)."""
    assert default_sample_state("pretrain", "arm") == "midpoint"
    assert default_sample_state("pretrain", "workspace") == "end"
    configs = {
        name: EnvConfig(
            num_envs=8,
            controller="osc",
            seed=3,
            nthread=1,
            sample_state=default_sample_state("pretrain", name),
        )
        for name in ("arm", "workspace")
    }
    envs = {name: make_env("pretrain", name, cfg) for name, cfg in configs.items()}
    generator = torch.Generator().manual_seed(0)
    mid, end = [], []
    for step in range(30):
        actions = 2 * torch.rand(8, envs["arm"].num_actions, generator=generator) - 1
        for name, env in envs.items():
            q0, qd0 = env.backend.q.clone(), env.backend.qd.clone()
            obs, _, dones, _ = env.step(actions)
            s, be = env.dynamics_sample, env.backend
            assert not dones.any()  # 200-step episodes: the end state is the backend's
            if name == "workspace":
                torch.testing.assert_close(s.q, be.q.float())
                continue
            torch.testing.assert_close(s.q, ((q0 + be.q) / 2).float())
            torch.testing.assert_close(s.qd, ((qd0 + be.qd) / 2).float())
            torch.testing.assert_close(obs["dynamics"][:, :7], s.q)
            keep = (s.valid & ~s.joint_limit & ~s.arm_world_contact).numpy()
            if step < 1 or not keep.any():
                continue
            qdd, tau = s.qdd.double().numpy()[keep], s.tau.double().numpy()[keep]
            model = be.env_model(0)
            mid.append(
                rigid_body_residual(
                    model, s.q.double().numpy()[keep], s.qd.double().numpy()[keep], qdd, tau
                )
            )
            end.append(
                rigid_body_residual(model, be.q.numpy()[keep], be.qd.numpy()[keep], qdd, tau)
            )
    mid_rms, end_rms = (np.sqrt((np.concatenate(r) ** 2).mean(0)) for r in (mid, end))
    assert (mid_rms < 0.4 * end_rms).all(), (mid_rms, end_rms)
