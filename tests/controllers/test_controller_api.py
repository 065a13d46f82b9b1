"""The shared controller interface: registry, command scaling at the bounds, reset, state and
the oracle dynamics model against MuJoCo's own functions."""

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import (
    CONTROLLERS,
    IKConfig,
    JointPositionConfig,
    OSCConfig,
    RobotState,
    TrueDynamics,
    controller_names,
    make_controller,
)
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER

EXPECTED = {  # name: (command dim, output, gravcomp, physical low, physical high)
    "joint_position": (7, "position", True, JOINT_LOWER, JOINT_UPPER),
    "joint_velocity": (7, "position", True, [-1.0] * 7, [1.0] * 7),
    "joint_torque": (7, "torque", False, [-50.0] * 4 + [-12.0] * 3, [50.0] * 4 + [12.0] * 3),
    "ik": (6, "position", True, [-0.1] * 3 + [-0.5] * 3, [0.1] * 3 + [0.5] * 3),
    "osc_fixed": (6, "torque", False, [-0.1] * 3 + [-0.5] * 3, [0.1] * 3 + [0.5] * 3),
    "osc": (
        18,
        "torque",
        False,
        [-0.1] * 3 + [-0.5] * 3 + [10.0] * 6 + [0.0] * 6,
        [0.1] * 3 + [0.5] * 3 + [300.0] * 6 + [2.0] * 6,
    ),
    "oscar": (
        18,
        "torque",
        False,
        [-0.1] * 3 + [-0.5] * 3 + [10.0] * 6 + [0.0] * 6,
        [0.1] * 3 + [0.5] * 3 + [300.0] * 6 + [2.0] * 6,
    ),
    "osc_nominal": (
        18,
        "torque",
        False,
        [-0.1] * 3 + [-0.5] * 3 + [10.0] * 6 + [0.0] * 6,
        [0.1] * 3 + [0.5] * 3 + [300.0] * 6 + [2.0] * 6,
    ),
}


def test_registry_names_and_unknown_name_lists_the_valid_ones():
    assert controller_names() == list(EXPECTED)
    with pytest.raises(ValueError) as err:
        make_controller("osc_vices")
    for name in EXPECTED:
        assert name in str(err.value)
    with pytest.raises(TypeError, match="OSCConfig"):
        make_controller("osc", IKConfig())
    assert set(CONTROLLERS) == set(EXPECTED)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_command_scaling_at_the_bounds(name):
    dim, output, gravcomp, low, high = EXPECTED[name]
    ctrl = make_controller(name, num_envs=5)
    assert ctrl.name == name and ctrl.command_dim == dim
    assert ctrl.output == output and ctrl.gravcomp == gravcomp
    low, high = torch.tensor(np.asarray(low, float)), torch.tensor(np.asarray(high, float))
    u = torch.stack(
        [
            -torch.ones(dim),
            torch.ones(dim),
            torch.zeros(dim),
            3 * torch.ones(dim),
            torch.full((dim,), float("nan")),
        ]
    ).double()
    x = ctrl.scale_command(u)
    torch.testing.assert_close(x[0], low)
    torch.testing.assert_close(x[1], high)
    torch.testing.assert_close(x[2], 0.5 * (low + high))
    torch.testing.assert_close(x[3], high)  # clipped
    torch.testing.assert_close(x[4], 0.5 * (low + high))  # NaN reads as the middle
    # affine in between, and normalize_command inverts it
    v = torch.linspace(-1, 1, 5, dtype=torch.float64)[:, None].expand(5, dim)
    torch.testing.assert_close(ctrl.scale_command(v), low + (v + 1) / 2 * (high - low))
    torch.testing.assert_close(ctrl.normalize_command(ctrl.scale_command(v)), v)


def test_bad_shapes_and_configs_raise():
    ctrl = make_controller("osc_fixed", num_envs=2)
    be_state = RobotState(*(torch.zeros(2, 7),) * 9)
    with pytest.raises(ValueError, match=r"\(2, 6\)"):
        ctrl.set_command(torch.zeros(2, 18), be_state)
    with pytest.raises(ValueError, match=r"state.q must have shape \(2, 7\)"):
        ctrl.control(RobotState(*(torch.zeros(3, 7),) * 9))
    with pytest.raises(ValueError, match="compensation"):
        make_controller("osc", OSCConfig(compensation="coriolis"))
    with pytest.raises(ValueError, match="impedance"):
        make_controller("osc", OSCConfig(impedance="vices"))
    with pytest.raises(ValueError, match="upper > lower"):
        make_controller(
            "joint_position", JointPositionConfig(joint_lower=(1.0,) * 7, joint_upper=(0.0,) * 7)
        )
    with pytest.raises(ValueError, match="kp must be a scalar or have 6 entries"):
        make_controller("osc_fixed", OSCConfig(impedance="fixed", kp=(1.0, 2.0)))


def test_oscar_requires_a_dynamics_model(sim):
    be = sim.make_backend(2)
    ctrl = make_controller("oscar", num_envs=2)
    assert ctrl.uses_dynamics_model and not make_controller("osc").uses_dynamics_model
    with pytest.raises(ValueError, match="needs a dynamics model"):
        ctrl.control(RobotState.from_backend(be))


def test_state_snapshot_is_a_copy_of_the_backend_views(sim):
    be = sim.make_backend(2)
    state = RobotState.from_backend(be)
    live = RobotState.from_backend(be, clone=False)
    for name in (
        "q",
        "qd",
        "ee_pos",
        "ee_quat",
        "ee_vel",
        "jacobian",
        "mass_matrix",
        "gravity",
        "bias",
    ):
        torch.testing.assert_close(getattr(state, name), getattr(be, name))
    be.step(torch.ones(2, 7), 4)
    assert not torch.equal(state.q, be.q) and torch.equal(live.q, be.q)
    assert state.select(torch.tensor([1])).q.shape == (1, 7)


def test_true_dynamics_serves_mujoco_values_and_refuses_other_states(sim):
    be = sim.make_backend(3, qpos=sim.random_poses(3, seed=1))
    be.reset(
        torch.arange(3),
        be.q.clone(),
        torch.randn(3, 7, generator=torch.Generator().manual_seed(0)).double(),
    )
    state = RobotState.from_backend(be)
    oracle = TrueDynamics(state)
    ref = sim.MujocoDynamics(be.model)
    torch.testing.assert_close(
        oracle.mass_matrix(state.q), ref.mass_matrix(state.q), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(oracle.gravity(state.q), ref.gravity(state.q), atol=1e-10, rtol=0)
    torch.testing.assert_close(
        oracle.coriolis(state.q, state.qd), ref.coriolis(state.q, state.qd), atol=1e-10, rtol=0
    )
    assert oracle.coriolis(state.q, state.qd).abs().max() > 1e-3  # a real velocity term
    with pytest.raises(ValueError, match="current q"):
        oracle.mass_matrix(state.q + 0.1)
    with pytest.raises(ValueError, match="current qd"):
        oracle.coriolis(state.q, state.qd * 2)


def test_mujoco_dynamics_helper_is_ground_truth(sim):
    """The test model itself, against an independent MuJoCo evaluation: M qacc + c + g equals
    the applied torque under mj_forward (no contacts, no damping)."""
    be = sim.make_backend(1)
    ref = sim.MujocoDynamics(be.model)
    q = torch.tensor(sim.random_poses(1, seed=2))
    qd = torch.tensor([[0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6]], dtype=torch.float64)
    tau = np.array([5.0, -3.0, 2.0, 4.0, -1.0, 0.5, 0.2])
    d = mujoco.MjData(be.model)
    d.qpos[:7], d.qvel[:7], d.ctrl[:7] = q[0].numpy(), qd[0].numpy(), tau
    mujoco.mj_forward(be.model, d)
    lhs = (
        ref.mass_matrix(q)[0].numpy() @ d.qacc[:7]
        + ref.coriolis(q, qd)[0].numpy()
        + ref.gravity(q)[0].numpy()
    )
    np.testing.assert_allclose(lhs, tau, atol=1e-8)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_reset_holds_the_current_state(sim, name):
    """After a reset (before any command) a controller holds where the env is."""
    ctrl = make_controller(name, num_envs=2)
    actuation = "position" if ctrl.output == "position" else "torque"
    be = sim.make_backend(2, actuation, qpos=sim.random_poses(2, seed=3))
    state = RobotState.from_backend(be)
    ctrl.reset(state=state)
    out = ctrl.control(state, TrueDynamics(state))
    if ctrl.output == "position":
        torch.testing.assert_close(out, state.q)
    elif name == "joint_torque":
        torch.testing.assert_close(out, state.gravity)
    else:  # OSC at its own pose and at rest: posture term plus compensation only
        lam_free = make_controller(
            name,
            OSCConfig(
                impedance=ctrl.config.impedance,
                model=ctrl.config.model,
                compensation=ctrl.config.compensation,
                nullspace=False,
            ),
            num_envs=2,
        )
        lam_free.reset(state=state)
        comp = state.bias if ctrl.config.compensation == "bias" else state.gravity
        torch.testing.assert_close(lam_free.control(state, TrueDynamics(state)), comp)


def test_reset_of_some_envs_keeps_the_others_goals(sim):
    be = sim.make_backend(3, qpos=sim.random_poses(3, seed=4))
    state = RobotState.from_backend(be)
    ctrl = make_controller("osc", num_envs=3)
    cmd = torch.full((3, 18), 0.5, dtype=torch.float64)
    ctrl.set_command(cmd, state)
    goal = ctrl.goal_pos.clone()
    torch.testing.assert_close(goal - state.ee_pos, torch.full((3, 3), 0.05, dtype=torch.float64))
    ctrl.reset(torch.tensor([False, True, False]))  # lazily, from the next state seen
    moved = sim.random_poses(3, seed=5)
    be.reset(torch.tensor([1]), torch.tensor(moved[1:2]))
    new = RobotState.from_backend(be)
    ctrl.control(new)
    torch.testing.assert_close(ctrl.goal_pos[[0, 2]], goal[[0, 2]])
    torch.testing.assert_close(ctrl.goal_pos[1], new.ee_pos[1])
    torch.testing.assert_close(ctrl.kp[1], torch.full((6,), 150.0, dtype=torch.float64))
    torch.testing.assert_close(ctrl.kp[0], torch.full((6,), 227.5, dtype=torch.float64))
    with pytest.raises(IndexError):
        ctrl.reset([3])
