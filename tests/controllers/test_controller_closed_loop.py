"""Closed loop on the simulated Panda with the original's timing: one controller call per 20 ms
policy step, its output held for 4 MuJoCo substeps of 5 ms. Each controller reaches and holds a
commanded target; OSC meets the step-response targets; oscar with the oracle is osc."""

import math

import numpy as np
import pytest
import torch

from oscar.controllers import (
    JointTorqueConfig,
    OSCConfig,
    RobotState,
    TrueDynamics,
    make_controller,
)
from oscar.controllers.rotations import orientation_error, quat_angle, quat_from_rotvec, quat_mul


def pose_command(ctrl, state, pos, quat, gains=None):
    """Normalized delta command toward (pos, quat); gains appended for variable impedance."""
    delta = torch.cat((pos - state.ee_pos, orientation_error(quat, state.ee_quat)), dim=-1)
    if gains is not None:
        gains = torch.as_tensor(gains, dtype=torch.float64).expand(delta.shape[0], 12)
        delta = torch.cat((delta, gains), dim=-1)
    return ctrl.normalize_command(delta)


def pose_errors(pos, quat):
    """Recorder of (N, 2): position error (m) and orientation error (rad) to a goal pose."""

    def record(b):
        return torch.stack(((b.ee_pos - pos).norm(dim=-1), quat_angle(b.ee_quat, quat)), dim=-1)

    return record


def joints(b):
    return b.q.clone()


# The position-servo arm as `oscar.robot.panda` builds it: MuJoCo computes the servo damping
# (dampratio 1) from the inertia at qpos0, the arm pointing straight up, so at the task poses
# joints 1 and 3 are underdamped (zeta ~0.15) and take ~3 s to settle to 1e-3 rad; the horizons
# below allow for that.


def test_joint_position_reaches_and_holds_a_target(sim):
    be = sim.make_backend(3, "position")
    ctrl = make_controller("joint_position", num_envs=3)
    target = torch.tensor(sim.random_poses(3, seed=10, spread=0.4))
    cmd = ctrl.normalize_command(target)
    qs = sim.rollout(be, ctrl, lambda s, k: cmd, 250, record=joints)
    assert (qs[0] - target).abs().max() > 0.05  # it had to move
    for q in qs[200:]:  # from 4 s on, and held
        assert (q - target).abs().max() < 1e-3
    assert be.qd.abs().max() < 1e-3


def test_joint_velocity_tracks_speed_and_reaches_a_target(sim):
    be = sim.make_backend(2, "position")
    ctrl = make_controller("joint_velocity", num_envs=2)
    v = torch.tensor(
        [[0.5, -0.4, 0.3, 0.5, -0.8, 0.6, 1.0], [-0.3, 0.3, -0.5, -0.2, 0.8, -0.6, -1.0]],
        dtype=torch.float64,
    )
    qs = sim.rollout(be, ctrl, lambda s, k: ctrl.normalize_command(v), 40, record=joints)
    # the targets are integrated, so in steady state every joint moves at the commanded speed
    # (measured from positions: the stiff wrist servos ring within each 20 ms step, so the
    # velocity sampled at the step boundaries aliases)
    speed = (qs[39] - qs[19]) / (20 * sim.POLICY_DT)
    torch.testing.assert_close(speed, v, atol=0.01, rtol=0.02)
    # scripted P loop on the velocity command: reach a target...
    target = torch.tensor(sim.random_poses(2, seed=11, spread=0.3))
    sim.rollout(be, ctrl, lambda s, k: ctrl.normalize_command(3.0 * (target - s.q)), 250)
    assert (be.q - target).abs().max() < 1e-3
    # ...then a zero command freezes the servo target and the arm stays there
    held = ctrl.target.clone()
    qs = sim.rollout(
        be, ctrl, lambda s, k: torch.zeros(2, 7, dtype=torch.float64), 50, record=joints
    )
    assert torch.equal(ctrl.target, held)
    assert (qs[-1] - held).abs().max() < 1e-3


def test_joint_torque_with_a_scripted_pd_reaches_and_holds_a_target(sim):
    """A scripted computed-torque PD (tau_cmd = M (kp e - kd qd)) through the torque command;
    the controller adds the gravity compensation, without which the arm would sag."""
    target = torch.tensor(sim.random_poses(3, seed=12, spread=0.3))
    kp, kd = 100.0, 20.0

    def run(ctrl):
        be = sim.make_backend(3, "torque")

        def command(s, k):
            tau = (s.mass_matrix @ (kp * (target - s.q) - kd * s.qd)[..., None]).squeeze(-1)
            return ctrl.normalize_command(tau)

        return sim.rollout(be, ctrl, command, 100, record=joints)

    qs = run(make_controller("joint_torque", num_envs=3))
    assert (qs[0] - target).abs().max() > 0.02
    for q in qs[75:]:
        assert (q - target).abs().max() < 1e-3
    uncompensated = run(make_controller("joint_torque", JointTorqueConfig(compensation="none"), 3))
    assert (uncompensated[-1] - target).abs().max() > 5e-3


def test_ik_reaches_and_holds_a_pose(sim):
    be = sim.make_backend(2, "position")
    ctrl = make_controller("ik", num_envs=2)
    s0 = RobotState.from_backend(be)
    offset = torch.tensor([[0.06, -0.04, 0.05], [-0.05, 0.08, -0.06]], dtype=torch.float64)
    turn = torch.tensor([[0.3, 0.0, -0.2], [0.0, -0.25, 0.3]], dtype=torch.float64)
    goal_pos, goal_quat = s0.ee_pos + offset, quat_mul(quat_from_rotvec(turn), s0.ee_quat)
    errs = sim.rollout(
        be,
        ctrl,
        lambda s, k: pose_command(ctrl, s, goal_pos, goal_quat),
        200,
        record=pose_errors(goal_pos, goal_quat),
    )
    assert errs[0][:, 0].min() > 0.05
    for e in errs[150:]:  # from 3 s on (the servos are underdamped, see above)
        assert e[:, 0].max() < 1e-3 and e[:, 1].max() < math.radians(0.1)


def run_steps(sim, name, gains, steps, config=None):
    """10 cm steps along +x, -x, +y, +z, -z from the default pose, orientation held.

    Returns (steps, 5, 2): position error (m) and orientation deviation (rad) after each step.
    """
    be = sim.make_backend(5)
    ctrl = make_controller(name, config, num_envs=5)
    s0 = RobotState.from_backend(be)
    offsets = torch.tensor(
        [[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float64
    )
    target, quat0 = s0.ee_pos + 0.1 * offsets, s0.ee_quat.clone()
    errs = sim.rollout(
        be,
        ctrl,
        lambda s, k: pose_command(ctrl, s, target, quat0, gains),
        steps,
        record=pose_errors(target, quat0),
    )
    return torch.stack(errs)


def test_osc_fixed_step_response_meets_the_targets(sim):
    """kp 150, zeta 1: a 10 cm step is under 10 mm by 0.5 s and under 1 mm by 1.5 s (and stays),
    orientation within 2 deg throughout; five directions (+-x, +y, +-z)."""
    errs = run_steps(sim, "osc_fixed", None, 100)
    pos, ori = errs[..., 0], errs[..., 1]
    t = (torch.arange(100) + 1) * sim.POLICY_DT
    assert (pos[t >= 0.5 - 1e-9] < 0.010).all()
    assert (pos[t >= 1.5 - 1e-9] < 0.001).all()
    assert ori.max() < math.radians(2.0)
    # and it is the ideal decoupled second-order response: e'' = -kp e - kd e' discretized with
    # the force held over each 20 ms step, within 1.5 mm at every step and in every direction
    kp, kd, dt = 150.0, 2 * math.sqrt(150.0), sim.POLICY_DT
    a = np.array([[1 - kp * dt**2 / 2, dt - kd * dt**2 / 2], [-kp * dt, 1 - kd * dt]])
    x, ideal = np.array([0.1, 0.0]), []
    for _ in range(100):
        x = a @ x
        ideal.append(abs(x[0]))
    assert (pos - torch.tensor(ideal)[:, None]).abs().max() < 1.5e-3


def test_osc_variable_impedance_uses_the_commanded_gains(sim):
    t = (torch.arange(50) + 1) * sim.POLICY_DT
    stiff = run_steps(sim, "osc", [300.0] * 6 + [1.0] * 6, 50)[..., 0]
    assert (stiff[t >= 1.0 - 1e-9] < 0.001).all()  # kp 300 settles faster than kp 150 does
    soft = run_steps(sim, "osc", [30.0] * 6 + [1.0] * 6, 50)[..., 0]
    assert (soft[(t - 0.3).abs() < 1e-9] > 0.03).all()  # kp 30 is still far at 0.3 s
    # underdamped (zeta 0.2) overshoots and rings; critically damped settles monotonically
    under = run_steps(sim, "osc", [150.0] * 6 + [0.2] * 6, 50)[..., 0]
    assert (under.min(dim=0).values < 0.01).all() and (under[25:].max(dim=0).values > 0.01).all()
    critical = run_steps(sim, "osc", [150.0] * 6 + [1.0] * 6, 50)[..., 0]
    assert (critical[1:] <= critical[:-1] + 1e-4).all()


@pytest.mark.parametrize("name", ["osc_fixed", "osc", "ik"])
def test_zero_delta_command_holds_the_pose(sim, name):
    """From poses away from the rest posture (the OSC posture term moves the arm in its null
    space), a zero delta command keeps the end effector where it was."""
    ctrl = make_controller(name, num_envs=3)
    actuation = "position" if ctrl.output == "position" else "torque"
    be = sim.make_backend(3, actuation, qpos=sim.random_poses(3, 13))
    s0 = RobotState.from_backend(be)
    zero = ctrl.normalize_command(torch.zeros(3, ctrl.command_dim, dtype=torch.float64))
    if ctrl.command_dim == 18:
        zero[:, 6:] = 0.0  # mid-range gains: kp 155, zeta 1
    qs = sim.rollout(be, ctrl, lambda s, k: zero, 100, record=joints)
    assert (be.ee_pos - s0.ee_pos).norm(dim=-1).max() < 1e-3
    assert quat_angle(be.ee_quat, s0.ee_quat).max() < math.radians(0.2)
    if name != "ik":
        assert (qs[-1] - s0.q).abs().max() > 0.02  # the posture term did move the joints


def test_oscar_with_the_oracle_model_equals_osc_with_bias_compensation(sim):
    q0 = sim.random_poses(3, 14)
    be_osc, be_oscar = sim.make_backend(3, qpos=q0), sim.make_backend(3, qpos=q0)
    osc = make_controller("osc", OSCConfig(compensation="bias"), num_envs=3)
    oscar = make_controller("oscar", num_envs=3)
    g = torch.Generator().manual_seed(3)
    cmds = (torch.rand(40, 3, 18, generator=g, dtype=torch.float64) * 2 - 1) * 0.5
    traj_osc = sim.rollout(be_osc, osc, lambda s, k: cmds[k], 40, record=joints)
    traj_oscar = sim.rollout(
        be_oscar, oscar, lambda s, k: cmds[k], 40, dynamics=TrueDynamics, record=joints
    )
    assert (traj_osc[-1] - torch.tensor(q0)).abs().max() > 0.05
    torch.testing.assert_close(torch.stack(traj_oscar), torch.stack(traj_osc), atol=1e-12, rtol=0)
