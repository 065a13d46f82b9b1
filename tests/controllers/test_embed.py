"""OSC and OSCAR in a scene of the test's own (`oscar.embed`): not a task's scene, but the
project's Panda, its joints renamed, on a workbench of its own, carrying a 1 kg capsule bolted
off-axis under the flange, with the controlled site at the capsule's tip.

Ground truth: MuJoCo itself (gravity as qfrc_bias at rest, the CPU backend's views of the same
state), closed-form responses of the control law (the lag of a critically damped axis behind a
ramp; the static offset a model's gravity error leaves), and the project's own env (its OSCAR
torques for the same state, goal, gains and history).

Control runs at the released model's period (`CONTROL_PERIOD`, 0.02 s: 4 physics steps of
5 ms), with kp = 150 1/s^2 and critical damping on every axis, so the error's time constant
is 1 / sqrt(150) = 82 ms.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import OSCConfig, RobotState
from oscar.controllers.rotations import quat_angle
from oscar.dynamics.conditioned import ConditionedDynamics
from oscar.embed import (
    CONTROL_PERIOD,
    PandaArm,
    PoseController,
    load_released_dynamics,
)
from oscar.robot.panda import (
    DEFAULT_QPOS,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    JOINT_NAMES,
    PandaConfig,
    build_panda,
)
from oscar.sim.mujoco_cpu import MujocoCpuBackend

JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
SITE = "tool_tip"
KP = 150.0
SUBSTEPS = round(CONTROL_PERIOD / PandaConfig().timestep)
PUSH = 20.0
"""N, along world y on link7, for 0.3 s from t = 1 s."""
HOLD_ERROR = 0.5e-3
"""m: with MuJoCo's own model the static equilibrium is the goal itself; what is left 1.5 s
(18 time constants) after the push is the joints' dry friction (2e-3 N m, ~0.1 mm here)."""


def workbench_spec(payload_mass: float = 1.0, rename: bool = True) -> mujoco.MjSpec:
    """The Panda (joints `panda_joint1..7` if `rename`) on a 1.4 x 1.0 m bench top at 0.72 m,
    a capsule of `payload_mass` kg 3 cm off the flange's axis, its tip site `tool_tip`."""
    spec = build_panda(
        PandaConfig(
            base_pos=(0.2, -0.3, 0.72),
            joint_damping=0.02,
            joint_armature=0.001,
            joint_frictionloss=0.002,
        )
    )
    if rename:
        for i, name in enumerate(JOINTS):
            spec.joint(JOINT_NAMES[i]).name = name
            spec.actuator(f"act{i + 1}").target = name
    spec.worldbody.add_geom(
        name="bench",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.7, 0.5, 0.02],
        pos=[0.5, -0.3, 0.70],
        contype=ENV_CONTYPE,
        conaffinity=ENV_CONAFFINITY,
    )
    payload = spec.body("flange").add_body(name="payload", pos=[0.03, 0.0, 0.05])
    payload.add_geom(
        name="payload_geom",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.03, 0.04, 0.0],
        mass=payload_mass,
        contype=0,
        conaffinity=0,
    )
    payload.add_site(name=SITE, pos=[0.0, 0.0, 0.07])
    return spec


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return workbench_spec().compile()


@pytest.fixture(scope="module")
def arm(model) -> PandaArm:
    return PandaArm(model, joints=JOINTS, ee_site=SITE)


@pytest.fixture(scope="module")
def released():
    return load_released_dynamics("models/trace_oscar")


def at_rest(model: mujoco.MjModel, arm: PandaArm) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_ids] = DEFAULT_QPOS["trace"]
    mujoco.mj_forward(model, data)
    return data


def run(model, arm, controller: PoseController, goal_of_time, push: float, steps: int):
    """Control `steps` periods from rest toward goal_of_time(t) (the start orientation), pushing
    link7 with `push` N along y for 1 <= t < 1.3 s. Returns the tip positions, the goals (steps,
    3), the last state and the history window it was computed with."""
    data = at_rest(model, arm)
    start = arm.state(data)
    history = controller.new_history()
    link7 = model.body("link7").id
    positions, goals = [], []
    for k in range(steps):
        t = k * CONTROL_PERIOD
        state, window = arm.state(data), history.window.clone()
        goal = goal_of_time(t, start.ee_pos[0])
        tau = controller.torques(state, goal, start.ee_quat[0], kp=KP, history=history)
        arm.apply_torques(data, tau)
        data.xfrc_applied[link7, 1] = push if 1.0 <= t < 1.3 else 0.0
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        history.push(state.q, state.qd, tau)
        positions.append(state.ee_pos[0])
        goals.append(goal)
    return torch.stack(positions), torch.stack(goals), state, window


def hold(t: float, start: torch.Tensor) -> torch.Tensor:
    return start


# -- the state --------------------------------------------------------------------------------------
def test_the_state_is_the_cpu_backends_and_gravity_is_mujocos_at_rest():
    """Default joint names here, so that the project's CPU backend reads the same scene."""
    spec = workbench_spec(rename=False)
    model = spec.compile()
    arm = PandaArm(model, ee_site=SITE)
    rng = np.random.default_rng(0)
    q = DEFAULT_QPOS["trace"] + rng.uniform(-0.3, 0.3, (2, 7))
    qd = rng.normal(scale=0.5, size=(2, 7))
    backend = MujocoCpuBackend(spec, 2, ee_site=SITE, nthread=1)
    backend.reset(torch.arange(2), torch.from_numpy(q), torch.from_numpy(qd))
    datas = [mujoco.MjData(model) for _ in range(2)]
    for data, qi, qdi in zip(datas, q, qd, strict=True):
        data.qpos[:7], data.qvel[:7] = qi, qdi
    state, reference = arm.state(datas), RobotState.from_backend(backend)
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
        torch.testing.assert_close(
            getattr(state, name), getattr(reference, name), rtol=1e-9, atol=1e-10, msg=name
        )
    for data in datas:  # MuJoCo's own gravity torques: its bias at rest
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
    at_rest_bias = torch.from_numpy(np.stack([d.qfrc_bias[:7] for d in datas]))
    torch.testing.assert_close(state.gravity, at_rest_bias, rtol=1e-10, atol=1e-10)
    assert state.gravity.abs().max() > 10.0


def test_a_batch_of_scenes_with_their_own_payloads_is_each_scene_on_its_own(arm):
    models = [workbench_spec(mass).compile() for mass in (0.5, 2.0)]
    datas = [at_rest(m, arm) for m in models]
    batch = arm.state(datas)
    singles = [arm.state(d) for d in datas]
    assert batch.num_envs == 2 and not torch.equal(batch.gravity[0], batch.gravity[1])
    controller = PoseController("osc", num_envs=2)
    goal = batch.ee_pos + torch.tensor([[0.02, 0.0, 0.0], [0.0, -0.03, 0.01]], dtype=torch.float64)
    tau = controller.torques(batch, goal, batch.ee_quat, kp=[100.0] * 3 + [50.0] * 3)
    for i, single in enumerate(singles):
        one = PoseController("osc").torques(
            single, goal[i], single.ee_quat[0], kp=[100.0] * 3 + [50.0] * 3
        )
        torch.testing.assert_close(tau[i : i + 1], one, rtol=0, atol=1e-12)


# -- names and errors -------------------------------------------------------------------------------
def test_what_the_scene_lacks_is_named_with_what_was_expected(model, arm):
    with pytest.raises(
        ValueError,
        match=r"no joint named \['joint1'.*Panda's 7 hinges were expected"
        r".*panda_joint1",
    ):
        PandaArm(model, ee_site=SITE)  # the default names, which this scene renamed
    with pytest.raises(ValueError, match=r"no site named 'ee_tip'.*scene's sites: \['ee', 'tool_"):
        PandaArm(model, joints=JOINTS, ee_site="ee_tip")
    with pytest.raises(ValueError, match="exactly one of ee_site, ee_body"):
        PandaArm(model, joints=JOINTS, ee_site=SITE, ee_body="payload")
    with pytest.raises(ValueError, match="must be a chain"):
        PandaArm(model, joints=JOINTS[::-1], ee_site=SITE)
    by_body = PandaArm(model, joints=JOINTS, ee_site=None, ee_body="payload")
    data = at_rest(model, arm)
    np.testing.assert_allclose(by_body.state(data).ee_pos[0], data.xpos[model.body("payload").id])

    spec = workbench_spec()
    spec.body("payload").gravcomp = 1.0
    with pytest.raises(ValueError, match=r"gravcomp.*\['payload'\]"):
        PandaArm(spec.compile(), joints=JOINTS, ee_site=SITE)
    servo = build_panda(PandaConfig(actuation="position")).compile()
    with pytest.raises(ValueError, match="actuator 'act1', which is not a torque motor"):
        PandaArm(servo).apply_torques(mujoco.MjData(servo), torch.zeros(1, 7))

    with pytest.raises(ValueError, match=r"unknown controller 'vices'; valid: \['osc', 'osc_nom"):
        PoseController("vices")
    with pytest.raises(ValueError, match="oscar needs its dynamics"):
        PoseController("oscar")
    with pytest.raises(ValueError, match="osc reads no dynamics model"):
        PoseController("osc", dynamics="true")


def test_torques_through_qfrc_applied_move_the_arm_as_through_its_motors(model, arm):
    """A scene without actuators on the arm gets the torques as qfrc_applied."""
    spec = workbench_spec()
    for i in range(7):
        spec.delete(spec.actuator(f"act{i + 1}"))
    bare = spec.compile()
    bare_arm = PandaArm(bare, joints=JOINTS, ee_site=SITE)
    assert bare_arm.motors is None and arm.motors is not None
    tau = torch.tensor([[5.0, -20.0, 3.0, 10.0, 1.0, 2.0, -1.0]], dtype=torch.float64)
    datas = [at_rest(model, arm), at_rest(bare, bare_arm)]
    for a, d, m in ((arm, datas[0], model), (bare_arm, datas[1], bare)):
        a.apply_torques(d, tau)
        for _ in range(10):
            mujoco.mj_step(m, d)
    assert np.abs(datas[0].qpos - DEFAULT_QPOS["trace"]).max() > 1e-3
    np.testing.assert_allclose(datas[0].qpos, datas[1].qpos, rtol=0, atol=1e-12)


# -- OSC --------------------------------------------------------------------------------------------
def test_osc_holds_the_pose_under_a_push_and_returns_to_it(model, arm):
    positions, goals, state, _ = run(model, arm, PoseController("osc"), hold, PUSH, steps=150)
    error = (positions - goals).norm(dim=1)
    assert error[:50].max() < 1e-5  # still, before the push
    assert error.max() > 0.01  # the push moved the tip by more than a centimetre
    assert error[-25:].max() < HOLD_ERROR, error[-25:].max()  # 1.5-2 s after it
    start = arm.state(at_rest(model, arm)).ee_quat[0]
    # back to its orientation, up to the dead band the joints' dry friction (2e-3 N m) leaves
    # against the wrist's rotational stiffness kp Lambda_rot (~1 N m/rad): a few mrad
    assert quat_angle(state.ee_quat[0:1], start[None])[0] < 5e-3


def test_osc_on_the_links_gravity_is_off_by_the_payloads_closed_form_offset(model, arm):
    """The paper's OSC baseline compensates the bare links' gravity, not the payload's: at rest
    it settles off the goal by e = kp^-1 J M^-1 (g - g_links) (the OSCAR test has the
    derivation), with MuJoCo's M and g and the bare arm's g_links."""
    from oscar.dynamics.nominal import NominalDynamics

    controller = PoseController("osc", config=OSCConfig(gravity="links"))
    positions, goals, state, _ = run(model, arm, controller, hold, push=0.0, steps=60)
    links = NominalDynamics(1, nthread=1).gravity(state.q)
    solve = torch.linalg.solve(state.mass_matrix, (state.gravity - links).unsqueeze(-1))
    predicted = (state.jacobian @ solve).squeeze(-1)[0, :3] / KP
    error = goals[-1] - positions[-1]
    assert error.norm() > 0.01  # the capsule's weight, uncompensated
    assert (error - predicted).norm() < 0.5e-3, (error, predicted)


@pytest.mark.parametrize("dynamics", [None, "true"], ids=["osc", "oscar_true_dynamics"])
def test_osc_tracks_a_straight_line_with_the_laws_closed_form_lag(model, arm, dynamics):
    """The goal moves 0.2 m along a straight line at 0.1 m/s, from t = 0.2 s for 2 s. The law
    has no goal velocity: an axis with exact compensation obeys e'' = -kp e - kd e', whose
    steady error behind a ramp of speed v is kd v / kp = 2 v / sqrt(kp) (16.8 mm at kp = 150).
    After 0.5 s (six time constants) the lag is that within 0.5 mm, the tip stays within 0.5 mm
    of the line, and 0.5 s after the goal stops it is within `HOLD_ERROR` of the goal."""
    line = torch.tensor([0.10, 0.15, -0.10], dtype=torch.float64)
    line *= 0.2 / line.norm()
    speed, direction = 0.1, line / line.norm()

    def goal(t: float, start: torch.Tensor) -> torch.Tensor:
        return start + line * min(max(t - 0.2, 0.0), 2.0) / 2.0

    controller = PoseController("osc" if dynamics is None else "oscar", dynamics=dynamics)
    positions, goals, _, _ = run(model, arm, controller, goal, push=0.0, steps=135)
    rel = positions - positions[0]
    along = rel @ direction
    cross = (rel - along[:, None] * direction).norm(dim=1)
    lag = (goals - positions[0]) @ direction - along
    moving = slice(35, 110)  # 0.7 <= t < 2.2 s
    expected = 2 * speed / math.sqrt(KP)
    assert (lag[moving] - expected).abs().max() < 0.5e-3, (lag[moving].min(), lag[moving].max())
    assert cross.max() < 0.5e-3, cross.max()
    assert (positions[-1] - goals[-1]).norm() < HOLD_ERROR


# -- OSCAR ------------------------------------------------------------------------------------------
def test_oscar_holds_the_pose_under_a_push_with_the_true_and_the_released_model(
    model, arm, released
):
    """The reference (OSCAR's law on MuJoCo's model) returns to the goal as OSC does. The
    released model returns to where it held before the push (within 1 mm), which is off the goal
    by the static offset its model error leaves: at rest the torque balances the true gravity g,
    and projecting the law with its model's J_bar^T = Lambda J M^-1 gives

        e = kp^-1 J M^-1 (g - g_model - c_model(q, 0)),

    whatever the null-space term does. That closed form, from the model at the last state,
    predicts the measured offset within 1 mm. The offset itself is 27 mm here: the released
    model's latent barely tracks the payload (its g at this pose moves by < 0.1 N m for payloads
    of 0 to 1.8 kg), so it is left with most of the 1 kg capsule's torque; the bound below is
    that offset with 30 % to spare, a regression check of the model as released."""
    reference = run(model, arm, PoseController("oscar", dynamics="true"), hold, PUSH, steps=150)
    error = (reference[0] - reference[1]).norm(dim=1)
    assert error.max() > 0.01 and error[-25:].max() < HOLD_ERROR

    controller = PoseController("oscar", dynamics=released.model)
    assert controller.history_length == released.history_length == 25
    positions, goals, state, window = run(model, arm, controller, hold, PUSH, steps=150)
    before = positions[45]  # 0.9 s: the history is full and the arm settled
    moved = (positions - before).norm(dim=1)
    assert moved.max() > 0.01  # the push moved the tip
    assert moved[-25:].max() < 1e-3, moved[-25:].max()
    model_now = ConditionedDynamics(released.model)
    model_now.condition(window)
    residual = state.gravity - model_now.gravity(state.q)
    residual -= model_now.coriolis(state.q, torch.zeros_like(state.qd))
    solve = torch.linalg.solve(model_now.mass_matrix(state.q), residual.unsqueeze(-1))
    predicted = (state.jacobian @ solve).squeeze(-1)[0, :3] / KP
    error = goals[-1] - positions[-1]  # e = p_d - p, the law's
    assert (error - predicted).norm() < 1e-3, (error, predicted)
    assert error.norm() < 0.035, error.norm()


def test_oscar_reads_the_latent_from_the_callers_history(model, arm, released):
    controller = PoseController("oscar", dynamics=released.model)
    state = arm.state(at_rest(model, arm))
    history = controller.new_history()
    with pytest.raises(ValueError, match="pass history="):
        controller.torques(state, state.ee_pos, state.ee_quat)
    empty = controller.torques(state, state.ee_pos, state.ee_quat, history=history)
    for _ in range(25):
        history.push(state.q, state.qd, state.gravity)
    full = controller.torques(state, state.ee_pos, state.ee_quat, history=history)
    assert (full - empty).abs().max() > 0.1
    with pytest.raises(ValueError, match="records history windows of 10 steps"):
        controller.torques(state, state.ee_pos, state.ee_quat, history=history.window[:, :10])


def test_oscar_gives_the_torques_of_the_projects_own_env(released):
    """The trace env with OSCAR on the released model, a few random steps: the embedded
    controller, given the env's state, goal, gains and history at a step's start, computes the
    torque the env applied in that step."""
    from oscar.tasks import EnvConfig, make_env
    from oscar.tasks.scripted import random_policy

    env = make_env(
        "trace",
        "train",
        EnvConfig(num_envs=2, controller="oscar", seed=3, nthread=1),
        dynamics=released.model,
    )
    controller = PoseController("oscar", num_envs=2, dynamics=released.model)
    for _ in range(30):
        state = RobotState.from_backend(env.backend)
        window = env.history.window.clone()
        env.step(random_policy(env))
        osc = env.controller
        zeta = osc.kd / (2 * osc.kp.sqrt())
        tau = controller.torques(state, osc.goal_pos, osc.goal_quat, osc.kp, zeta, window)
        torch.testing.assert_close(tau, env.backend.applied_torque, rtol=0, atol=1e-9)
    assert window.abs().sum() > 0


def test_the_example_holds_and_traces_its_demo_scene():
    path = Path(__file__).resolve().parents[2] / "examples" / "osc_in_your_scene.py"
    spec = importlib.util.spec_from_file_location("osc_in_your_scene", path)
    example = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = example  # dataclasses look their module up while being built
    try:
        spec.loader.exec_module(example)
        figures = example.run(example.Options())
    finally:
        del sys.modules[spec.name]
    assert figures["push_peak"] > 0.01 and figures["held_after_push"] < 1e-3
    assert abs(figures["line_lag"] - figures["line_lag_closed_form"]) < 0.5e-3
    assert figures["line_distance"] < 0.5e-3 and figures["held_at_the_end"] < HOLD_ERROR
