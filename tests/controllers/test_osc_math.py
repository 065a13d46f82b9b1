"""The OSC pieces in closed form: Lambda against a direct solve, its regularization near a
singularity, the dynamically consistent null-space projector, and the whole law against
MuJoCo's forward dynamics (the commanded task acceleration is what the arm does)."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import (
    OSCConfig,
    RobotState,
    TrueDynamics,
    make_controller,
    nullspace_projector,
    osc_torque,
    task_space_inertia,
)
from oscar.controllers.osc import wrap_angle
from oscar.controllers.rotations import orientation_error
from oscar.robot.panda import TORQUE_LIMIT

# found by sampling the joint box: within the limits, J M^-1 J^T has an eigenvalue ~6e-7 1/kg
SINGULAR_Q = np.array([-0.947, -1.306, 2.065, -0.406, 1.537, 2.555, 0.155])


def state_at(sim, q: np.ndarray, qd: np.ndarray | None = None) -> RobotState:
    be = sim.make_backend(q.shape[0], qpos=q)
    if qd is not None:
        be.reset(torch.arange(q.shape[0]), torch.tensor(q), torch.tensor(qd))
    return RobotState.from_backend(be)


def test_lambda_matches_a_direct_solve(sim):
    s = state_at(sim, sim.random_poses(16, seed=0, spread=0.8))
    j, m = s.jacobian, s.mass_matrix
    direct = torch.linalg.inv(j @ torch.linalg.inv(m) @ j.mT)
    inv_min = torch.linalg.eigvalsh(j @ torch.linalg.solve(m, j.mT))[:, 0]
    regular = inv_min > 0.01  # the regularization only acts below the floor
    assert regular.sum() >= 12
    lam = task_space_inertia(j, m, floor=0.01)
    torch.testing.assert_close(lam[regular], direct[regular], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(task_space_inertia(j, m, floor=0.0), direct, rtol=1e-7, atol=1e-9)
    # Lambda (J M^-1 J^T) = I: the full coupled 6 x 6, not a block-diagonal approximation
    eye = torch.eye(6, dtype=torch.float64).expand(int(regular.sum()), 6, 6)
    torch.testing.assert_close(lam[regular] @ (j @ torch.linalg.solve(m, j.mT))[regular], eye)
    assert lam[regular][:, :3, 3:].abs().max() > 1e-2


def test_lambda_is_bounded_and_continuous_near_a_singularity(sim):
    s = state_at(sim, np.stack([SINGULAR_Q, sim.HOME]))
    j, m = s.jacobian, s.mass_matrix
    inv = j @ torch.linalg.solve(m, j.mT)
    eig, vec = torch.linalg.eigh(inv)
    assert eig[0, 0] < 1e-5  # singular
    floor = 0.01
    lam = task_space_inertia(j, m, floor)
    # floored eigenvalues: Lambda = U diag(1 / max(s, floor)) U^T
    expect = vec[0] @ torch.diag(1 / eig[0].clamp(min=floor)) @ vec[0].T
    torch.testing.assert_close(lam[0], expect)
    assert torch.linalg.eigvalsh(lam[0]).max() <= 1 / floor + 1e-9
    # continuous at the floor: just above and just below the smallest eigenvalue of the home pose
    s_min = float(eig[1, 0])
    above = task_space_inertia(j[1:], m[1:], s_min * (1 - 1e-7))
    below = task_space_inertia(j[1:], m[1:], s_min * (1 + 1e-7))
    torch.testing.assert_close(above, below, rtol=1e-6, atol=1e-6)


def test_near_singular_pose_gives_no_huge_torques(sim):
    s = state_at(sim, np.stack([SINGULAR_Q, sim.HOME]))
    error = torch.tensor([0.05, 0.05, 0.05, 0.2, 0.2, 0.2], dtype=torch.float64).expand(2, 6)
    kp = torch.full((6,), 150.0, dtype=torch.float64)
    kd = 2 * kp.sqrt()
    zero = torch.zeros(2, 6, dtype=torch.float64)

    def tau(floor):
        lam = task_space_inertia(s.jacobian, s.mass_matrix, floor)
        return osc_torque(error, zero, kp, kd, s.jacobian, s.mass_matrix, lam).norm(dim=-1)

    exact, regular = tau(0.0), tau(0.01)
    assert exact[0] > 1000.0  # the unregularized law explodes here
    assert regular[0] < 2.0 * regular[1]  # regularized: the size of a regular pose's torque
    torch.testing.assert_close(regular[1], exact[1])  # and nothing changes at a regular pose


def test_nullspace_projector_leaves_the_task_force_unchanged(sim):
    s = state_at(sim, sim.random_poses(8, seed=1))
    j, m = s.jacobian, s.mass_matrix
    lam = task_space_inertia(j, m)
    nt = nullspace_projector(j, m, lam)
    jbar_t = lam @ j @ torch.linalg.inv(m)  # (N, 6, 7) dynamically consistent J_bar^T
    g = torch.Generator().manual_seed(0)
    u = torch.randn(8, 7, 1, generator=g, dtype=torch.float64) * 10
    force = torch.randn(8, 6, 1, generator=g, dtype=torch.float64) * 10
    # a projected torque adds no task wrench, and J_bar^T recovers F from J^T F + N^T u
    torch.testing.assert_close(jbar_t @ nt @ u, torch.zeros_like(force), atol=1e-9, rtol=0)
    torch.testing.assert_close(jbar_t @ (j.mT @ force + nt @ u), force, atol=1e-9, rtol=1e-9)
    # it is a projector, and it produces no task-space acceleration: J M^-1 N^T = 0
    torch.testing.assert_close(nt @ nt, nt, atol=1e-9, rtol=1e-9)
    torch.testing.assert_close(
        j @ torch.linalg.solve(m, nt @ u), torch.zeros_like(force), atol=1e-9, rtol=0
    )
    # osc_torque's M-free form equals J^T Lambda a + N^T M a_null
    err = torch.randn(8, 6, generator=g, dtype=torch.float64) * 0.05
    v = torch.randn(8, 6, generator=g, dtype=torch.float64) * 0.1
    a_null = torch.randn(8, 7, generator=g, dtype=torch.float64)
    kp = torch.rand(8, 6, generator=g, dtype=torch.float64) * 300
    kd = torch.rand(8, 6, generator=g, dtype=torch.float64) * 30
    explicit = j.mT @ lam @ (kp * err - kd * v)[..., None] + nt @ m @ a_null[..., None]
    torch.testing.assert_close(osc_torque(err, v, kp, kd, j, m, lam, a_null), explicit.squeeze(-1))


@pytest.mark.parametrize("compensation", ["bias", "gravity"])
def test_commanded_task_acceleration_is_what_mujoco_produces(sim, compensation):
    """With exact compensation, MuJoCo's forward dynamics under the OSC torque give the task
    acceleration J qdd = kp e - kd v on every axis, decoupled, with the posture term on and the
    arm moving (the law has no Lambda Jdot qd term, as in the original and robosuite, so
    the velocity-product part Jdot qd of the task acceleration is not cancelled)."""
    n = 3
    q = sim.random_poses(n, seed=4)
    qd = (
        None if compensation == "gravity" else 0.3 * np.random.default_rng(5).uniform(-1, 1, (n, 7))
    )
    be = sim.make_backend(n, qpos=q)
    if qd is not None:
        be.reset(torch.arange(n), torch.tensor(q), torch.tensor(qd))
    s = RobotState.from_backend(be)
    ctrl = make_controller("osc", OSCConfig(compensation=compensation), num_envs=n)
    gains = torch.tensor([60.0, 120.0, 200.0, 90.0, 150.0, 250.0] + [0.8, 1.0, 1.2, 0.5, 1.5, 1.0])
    delta = torch.tensor([0.01, -0.008, 0.012, 0.03, -0.02, 0.025])  # small: no torque clipping
    ctrl.set_command(ctrl.normalize_command(torch.cat((delta, gains)).double().expand(n, 18)), s)
    tau = ctrl.control(s)
    assert (tau.abs() < 0.95 * torch.tensor(TORQUE_LIMIT)).all()  # not clipped
    kp, zeta = gains[:6].double(), gains[6:].double()
    expect = kp * delta.double() - 2 * zeta * kp.sqrt() * s.ee_vel
    for i in range(n):
        d = mujoco.MjData(be.model)
        d.qpos[:7], d.qvel[:7], d.ctrl[:7] = s.q[i].numpy(), s.qd[i].numpy(), tau[i].numpy()
        mujoco.mj_forward(be.model, d)
        accel = s.jacobian[i].numpy() @ d.qacc[:7]
        np.testing.assert_allclose(accel, expect[i].numpy(), atol=1e-8)


def test_posture_term_pulls_toward_the_rest_pose_in_the_null_space(sim):
    """At the goal pose, the OSC torque is exactly the projected posture torque, and it drives
    the joints toward rest_qpos (positive in the kinetic-energy metric: N is an M-orthogonal
    projector, so a_null^T M N a_null >= 0) without task acceleration."""
    q = sim.random_poses(4, seed=6, spread=0.3)
    s = state_at(sim, q)
    ctrl = make_controller(
        "osc_fixed", OSCConfig(impedance="fixed", compensation="none"), num_envs=4
    )
    ctrl.reset(state=s)
    tau = ctrl.control(s)
    lam = task_space_inertia(s.jacobian, s.mass_matrix)
    rest = torch.tensor(ctrl.config.rest_qpos, dtype=torch.float64)
    a_null = 10.0 * wrap_angle(rest - s.q)
    expect = nullspace_projector(s.jacobian, s.mass_matrix, lam) @ (
        s.mass_matrix @ a_null[..., None]
    )
    torch.testing.assert_close(tau, expect.squeeze(-1))
    qdd = torch.linalg.solve(s.mass_matrix, tau[..., None]).squeeze(-1)
    assert ((s.mass_matrix @ a_null[..., None]).squeeze(-1) * qdd).sum(-1).gt(1e-3).all()
    torch.testing.assert_close(
        (s.jacobian @ qdd[..., None]).squeeze(-1),
        torch.zeros(4, 6, dtype=torch.float64),
        atol=1e-9,
        rtol=0,
    )
    # the wrap: a rest pose 2 pi away is the same pose
    wrapped = wrap_angle(torch.tensor([3.5, -3.5, 0.1], dtype=torch.float64))
    expect_wrap = torch.tensor([3.5 - 2 * np.pi, 2 * np.pi - 3.5, 0.1], dtype=torch.float64)
    torch.testing.assert_close(wrapped, expect_wrap)


def test_oscar_with_the_oracle_is_osc_with_bias_compensation(sim):
    s = state_at(
        sim, sim.random_poses(4, seed=7), 0.4 * np.random.default_rng(8).uniform(-1, 1, (4, 7))
    )
    osc = make_controller("osc", OSCConfig(compensation="bias"), num_envs=4)
    oscar = make_controller("oscar", num_envs=4)
    cmd = torch.rand(4, 18, generator=torch.Generator().manual_seed(1), dtype=torch.float64) * 2 - 1
    for c in (osc, oscar):
        c.set_command(cmd, s)
    torch.testing.assert_close(oscar.control(s, TrueDynamics(s)), osc.control(s), atol=0, rtol=0)
    # and with a model evaluated by MuJoCo at the queried q, to numerical precision
    be = sim.make_backend(4)
    torch.testing.assert_close(
        oscar.control(s, sim.MujocoDynamics(be.model)), osc.control(s), atol=1e-9, rtol=0
    )


def test_default_osc_is_regularized_at_a_singular_pose(sim):
    """The controller as configured by default (clipping off to see the raw law)."""
    s = state_at(sim, np.stack([SINGULAR_Q, sim.HOME]))
    ctrl = make_controller(
        "osc_fixed",
        OSCConfig(impedance="fixed", compensation="none", nullspace=False, torque_limit=(1e9,) * 7),
        num_envs=2,
    )
    delta = torch.tensor([0.05, 0.05, 0.05, 0.2, 0.2, 0.2], dtype=torch.float64).expand(2, 6)
    ctrl.set_command(ctrl.normalize_command(delta), s)
    tau = ctrl.control(s).norm(dim=-1)
    assert tau[0] < 2.0 * tau[1]


def test_ik_is_one_damped_least_squares_step(sim):
    """The servo target is q + J^T (J J^T + lambda^2 I)^-1 [dp; dr]; for a small delta at a
    regular pose, the arm placed at that target has the goal pose up to second order."""
    s = state_at(sim, sim.random_poses(3, seed=9))
    ctrl = make_controller("ik", num_envs=3)
    delta = torch.tensor([[0.002, -0.0015, 0.001, 0.005, -0.004, 0.003]], dtype=torch.float64)
    delta = delta * torch.tensor([[1.0], [-1.0], [0.5]], dtype=torch.float64)
    ctrl.set_command(ctrl.normalize_command(delta), s)
    target = ctrl.control(s)
    j = s.jacobian
    lam2 = 0.05**2
    expect = s.q + (
        j.mT @ torch.linalg.solve(j @ j.mT + lam2 * torch.eye(6).double(), delta[..., None])
    ).squeeze(-1)
    torch.testing.assert_close(target, expect)
    # placed at the target (MuJoCo kinematics), the arm moved by J dq to first order: the damped
    # step J J^T (J J^T + lambda^2 I)^-1 e, short of e by ~lambda^2 / sigma^2 in weak directions
    be = sim.make_backend(3, qpos=target.numpy())
    reached = torch.cat((be.ee_pos - s.ee_pos, orientation_error(be.ee_quat, s.ee_quat)), dim=-1)
    first_order = (j @ (target - s.q)[..., None]).squeeze(-1)
    assert ((reached - first_order).norm(dim=-1) / delta.norm(dim=-1) < 0.02).all()
    assert ((reached - delta).norm(dim=-1) / delta.norm(dim=-1) < 0.5).all()
    undamped = s.q + (torch.linalg.pinv(j) @ delta[..., None]).squeeze(-1)
    be2 = sim.make_backend(3, qpos=undamped.numpy())
    reached2 = torch.cat((be2.ee_pos - s.ee_pos, orientation_error(be2.ee_quat, s.ee_quat)), -1)
    assert ((reached2 - delta).norm(dim=-1) / delta.norm(dim=-1) < 0.02).all()  # FD of the pose


class ScaledModel:
    """A deliberately wrong model: true M scaled, gravity scaled, no Coriolis."""

    def __init__(self, ref, scale):
        self.ref, self.scale = ref, scale

    def mass_matrix(self, q):
        return self.scale * self.ref.mass_matrix(q)

    def coriolis(self, q, qd):
        return torch.zeros_like(qd)

    def gravity(self, q):
        return self.scale * self.ref.gravity(q)


def test_oscar_reads_its_dynamics_only_from_the_model(sim):
    s = state_at(
        sim, sim.random_poses(3, seed=10), 0.3 * np.random.default_rng(11).uniform(-1, 1, (3, 7))
    )
    nan = torch.full_like(s.bias, float("nan"))
    blind = dataclasses.replace(
        s, mass_matrix=torch.full_like(s.mass_matrix, float("nan")), gravity=nan, bias=nan
    )
    cmd = torch.rand(3, 18, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 2 - 1
    osc = make_controller("osc", OSCConfig(compensation="bias"), num_envs=3)
    oscar = make_controller("oscar", num_envs=3)
    osc.set_command(cmd, s)
    oscar.set_command(cmd, blind)
    ref = sim.MujocoDynamics(sim.make_backend(1).model)
    torch.testing.assert_close(oscar.control(blind, ref), osc.control(s), atol=1e-9, rtol=0)
    # a wrong model gives the law evaluated on that model, not the truth
    wrong = ScaledModel(ref, 2.0)
    tau = oscar.control(blind, wrong)
    m2 = wrong.mass_matrix(s.q)
    lam = task_space_inertia(s.jacobian, m2)
    err = torch.cat((oscar.goal_pos - s.ee_pos, orientation_error(oscar.goal_quat, s.ee_quat)), -1)
    rest = torch.tensor(oscar.config.rest_qpos, dtype=torch.float64)
    a_null = 10.0 * wrap_angle(rest - s.q) - 2 * math.sqrt(10.0) * s.qd
    expect = osc_torque(
        err, s.ee_vel, oscar.kp, oscar.kd, s.jacobian, m2, lam, a_null
    ) + wrong.gravity(s.q)
    expect = expect.clamp(-torch.tensor(TORQUE_LIMIT), torch.tensor(TORQUE_LIMIT))
    torch.testing.assert_close(tau, expect)
    assert (tau - osc.control(s)).abs().max() > 1.0
