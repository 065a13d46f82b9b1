"""The cheaper scenes test the same physics as their legacy constructions (`legacy_scene`).

Trace: the ball never leaves the closed pitcher over randomized motions, and the joint torques
that hold one recorded trajectory (MuJoCo's inverse dynamics of the motion, the ball moving
freely inside) match the legacy scene's. Pour: the scripted pour fills the cup as in the legacy
scene, within the noise of its episodes. Both legacy constructions are the earlier scenes bit
for bit.
"""

import math

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.robot.panda import PandaConfig
from oscar.tasks import EnvConfig, make_env, run_episodes
from oscar.tasks.pour import pour_config, pour_expert
from oscar.tasks.pour.config import legacy_scene as pour_legacy
from oscar.tasks.scripted import random_policy
from oscar.tasks.trace.config import legacy_scene as trace_legacy
from oscar.tasks.trace.config import trace_config
from oscar.tasks.trace.scene import build_trace_scene


def trace_env(distribution: str, n: int, legacy: bool = False, seed: int = 0):
    task = trace_config(distribution)
    return make_env(
        "trace",
        distribution,
        EnvConfig(num_envs=n, controller="osc", seed=seed),
        task_cfg=trace_legacy(task) if legacy else task,
    )


def ball_in_pitcher_frame(env) -> torch.Tensor:
    """(N, 3) m the ball's centre in the pitcher frame (base centre at the origin, axis z)."""
    be = env.backend
    rot = quat_to_matrix(be.body_quat("pitcher"))
    return torch.einsum("nij,ni->nj", rot, be.body_pos("ball") - be.body_pos("pitcher"))


@pytest.mark.parametrize("distribution", ["train", "zero_shot"])
def test_the_ball_never_leaves_the_closed_pitcher_over_randomized_motions(distribution):
    env = trace_env(distribution, n=8, seed=3)
    t = env.task
    # inside while its centre is inside the cavity: to leave, the centre would have to cross a
    # wall (soft contacts let it press up to ~2 cm into the walls under the random commands'
    # jolts, in the legacy scene as in this one: 15 mm walls, a 40 mm ball)
    for _ in range(300):
        env.step(random_policy(env))
        p = ball_in_pitcher_frame(env)
        assert (p[:, :2].norm(dim=-1) < t.pitcher_radius).all(), p
        assert ((p[:, 2] > 0) & (p[:, 2] < t.pitcher_height)).all(), p
    assert env.num_diverged == 0


def held_torques(
    model: mujoco.MjModel, qpos0: np.ndarray, trajectory: tuple[np.ndarray, ...]
) -> np.ndarray:
    """(T, 7) N m the torques that hold the arm on a trajectory (T steps of q*, qd*, qdd*), the
    ball free inside the pitcher: the arm is driven onto it by computed torque with stiff
    gains, and at each step MuJoCo's inverse dynamics (`mj_inverse`) of the motion made gives
    the joint torques it took."""
    q_ref, qd_ref, qdd_ref = trajectory
    data, inverse = mujoco.MjData(model), mujoco.MjData(model)
    data.qpos[:] = qpos0
    data.qvel[:7] = qd_ref[0]
    mujoco.mj_forward(model, data)
    kp, kd = 2500.0, 100.0  # 1/s^2, 1/s: critically damped at 50 rad/s
    full = np.zeros((model.nv, model.nv))
    out = np.zeros((len(q_ref), 7))
    for k in range(len(q_ref)):
        mujoco.mj_fullM(model, data, full)
        acc = qdd_ref[k] + kp * (q_ref[k] - data.qpos[:7]) + kd * (qd_ref[k] - data.qvel[:7])
        data.ctrl[:7] = full[:7, :7] @ acc + data.qfrc_bias[:7]
        qpos, qvel = data.qpos.copy(), data.qvel.copy()
        mujoco.mj_step(model, data)
        inverse.qpos[:], inverse.qvel[:], inverse.qacc[:] = qpos, qvel, data.qacc
        mujoco.mj_inverse(model, inverse)
        out[k] = inverse.qfrc_inverse[:7]
    return out


def recorded_trajectory(q0: np.ndarray, steps: int, dt: float, seed: int) -> tuple[np.ndarray, ...]:
    """q*, qd*, qdd* (steps, 7): q0 plus a sinusoid per joint (0.05-0.15 rad, 0.2-0.6 Hz)."""
    rng = np.random.default_rng(seed)
    amp, freq, phase = rng.uniform(0.05, 0.15, 7), rng.uniform(0.2, 0.6, 7), rng.uniform(0, 6.3, 7)
    w = 2 * np.pi * freq
    t = np.arange(steps)[:, None] * dt
    q = q0 + amp * (np.sin(w * t + phase) - np.sin(phase))
    return q, amp * w * np.cos(w * t + phase), -amp * w**2 * np.sin(w * t + phase)


@pytest.mark.parametrize("distribution", ["train", "zero_shot"])
def test_torques_holding_a_recorded_trajectory_match_the_legacy_scene(distribution):
    """Over 3 s of each of 4 envs' trajectories (their own ball masses and joint parameters),
    the RMS of the torque difference is under 5 % of the legacy torques' RMS. (Along the
    scripted expert's zero-shot squares the heavy ball's impacts are chaotic: there, moving
    its start by 0.1 mm in the legacy scene alone changes the torques by about 4 % RMS.)"""
    n = 4
    new, old = trace_env(distribution, n), trace_env(distribution, n, legacy=True)
    torch.testing.assert_close(new.backend.qpos, old.backend.qpos)  # the same resets
    squared, total = 0.0, 0.0
    for e in range(n):
        models = [env.backend._batch.get_model(e) for env in (new, old)]
        qpos0 = old.backend.qpos[e].numpy()
        trajectory = recorded_trajectory(qpos0[:7], 600, models[0].opt.timestep, seed=e)
        tau_new, tau_old = (held_torques(m, qpos0, trajectory) for m in models)
        assert np.abs(tau_old).max() > 1.0  # the arm moved and held its payload
        squared += ((tau_new - tau_old) ** 2).sum()
        total += (tau_old**2).sum()
    assert math.sqrt(squared / total) < 0.05, math.sqrt(squared / total)


def test_legacy_constructions_are_the_earlier_scenes():
    t = trace_legacy(trace_config("train"))
    assert (t.pitcher_slices, t.ball_contacts) == (32, "all")
    model = build_trace_scene(t, PandaConfig()).spec.compile()
    pitcher = model.body("pitcher").id
    assert sum(model.geom_bodyid == pitcher) == 34
    ball = model.geom("ball_geom").id
    assert (model.geom_contype[ball], model.geom_conaffinity[ball]) == (1, 3)
    new = build_trace_scene(trace_config("train"), PandaConfig()).spec.compile()
    assert sum(new.geom_bodyid == new.body("pitcher").id) == 18
    for field in ("body_mass", "body_ipos", "body_inertia"):  # the same mass distribution
        np.testing.assert_allclose(
            getattr(new, field)[new.body("pitcher").id],
            getattr(model, field)[pitcher],
            rtol=1e-12,
            atol=1e-15,
        )
    assert pour_legacy(pour_config("train")).pitcher_slices == 32


def test_scripted_pour_fills_the_cup_as_in_the_legacy_scene():
    n = 8
    fills = []
    for task in (pour_config("train"), pour_legacy(pour_config("train"))):
        env = make_env(
            "pour", "train", EnvConfig(num_envs=n, controller="osc", seed=1), task_cfg=task
        )
        fills.append(run_episodes(env, pour_expert).metrics["fill_fraction"])
    new, old = fills
    noise = math.sqrt((new.var() + old.var()).item() / n)  # standard error of the difference
    assert old.mean() > 0.6 and new.mean() > 0.6, fills
    assert abs(new.mean() - old.mean()) < 2 * noise + 0.05, fills
