"""The Panda spec against the reference numbers and MuJoCo's own kinematics."""

import mujoco
import numpy as np
import pytest

from oscar.robot.panda import (
    DEFAULT_QPOS,
    FLANGE,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    LINK_NAMES,
    TORQUE_LIMIT,
    PandaConfig,
    arm_mass,
    build_panda,
    set_gravcomp,
)
from oscar.robot.payloads import attach_pitcher, attach_weight


def test_compiles_with_reference_masses_and_limits():
    m = build_panda().compile()
    assert arm_mass(m) == pytest.approx(16.06, abs=0.01)
    assert m.body("link1").mass[0] == pytest.approx(4.970684)
    assert m.nq == m.nv == m.nu == 7
    for i, name in enumerate(JOINT_NAMES):
        np.testing.assert_allclose(m.joint(name).range, [JOINT_LOWER[i], JOINT_UPPER[i]])
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], TORQUE_LIMIT)
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], TORQUE_LIMIT)
    # identified off-diagonal inertia survives compilation: principal moments differ from diagonal
    assert not np.allclose(m.body("link1").inertia, [0.70337, 0.70661, 0.0091170])


def test_flange_is_0107_along_link7_and_yawed():
    m = build_panda().compile()
    d = mujoco.MjData(m)
    d.qpos[:] = DEFAULT_QPOS["trace"]
    mujoco.mj_forward(m, d)
    link7 = d.body("link7")
    rot7 = link7.xmat.reshape(3, 3)
    np.testing.assert_allclose(d.body(FLANGE).xpos, link7.xpos + 0.107 * rot7[:, 2], atol=1e-12)
    rel = rot7.T @ d.body(FLANGE).xmat.reshape(3, 3)
    angle = np.arctan2(rel[1, 0], rel[0, 0])
    assert np.degrees(angle) == pytest.approx(135.0, abs=1e-4)
    # the default pose points the tool down
    assert d.site("ee").xmat.reshape(3, 3)[2, 2] < -0.95


def test_arm_does_not_collide_with_itself_but_with_the_world():
    m = build_panda().compile()
    arm = [g for g in range(m.ngeom) if m.geom_bodyid[g] > 0]
    for a in arm:
        for b in arm:
            assert not (m.geom_contype[a] & m.geom_conaffinity[b])
    floor = m.geom("floor").id
    assert all(m.geom_contype[a] & m.geom_conaffinity[floor] for a in arm)


def test_position_servos_and_gravcomp():
    spec = build_panda(PandaConfig(actuation="position", servo_kp=400.0, gravcomp=True))
    attach_weight(spec, mass=1.0)
    set_gravcomp(spec)
    m = spec.compile()
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], 400.0)
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], -400.0)
    assert (m.actuator_biasprm[:, 2] < 0).all()  # damped
    moving = [m.body(n).id for n in LINK_NAMES[1:]] + [m.body("weight").id]
    np.testing.assert_allclose(m.body_gravcomp[moving], 1.0)
    # with gravcomp and the servo targeting the current pose, the arm stays put
    d = mujoco.MjData(m)
    d.qpos[:] = d.ctrl[:] = DEFAULT_QPOS["trace"]
    for _ in range(400):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos, DEFAULT_QPOS["trace"], atol=1e-6)


def test_weight_payloads():
    for shape, size in (
        ("box", (0.02, 0.03, 0.04)),
        ("sphere", (0.03,)),
        ("cylinder", (0.03, 0.02)),
    ):
        spec = build_panda()
        attach_weight(spec, shape, size, mass=1.5)
        m = spec.compile()
        assert m.body("weight").mass[0] == pytest.approx(1.5)
        assert arm_mass(m) == pytest.approx(16.062132)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        flange, weight = d.body(FLANGE), d.body("weight")
        offset = flange.xmat.reshape(3, 3).T @ (weight.xpos - flange.xpos)
        np.testing.assert_allclose(
            offset, [0, 0, size[0] if shape == "sphere" else size[-1]], atol=1e-12
        )


def test_pitcher_mass_split_and_lid():
    spec = build_panda()
    attach_pitcher(spec, radius=0.05, height=0.18, wall=0.005, mass=0.5, lid=True, slices=32)
    m = spec.compile()
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("pitcher").id]
    assert len(geoms) == 34
    assert m.body("pitcher").mass[0] == pytest.approx(0.5)
    open_spec = build_panda()
    attach_pitcher(open_spec, lid=False)
    m2 = open_spec.compile()
    assert sum(m2.geom_bodyid == m2.body("pitcher").id) == 33


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="actuation"):
        build_panda(PandaConfig(actuation="velocity"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shape"):
        attach_weight(build_panda(), "cone")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="size"):
        attach_weight(build_panda(), "sphere", (0.1, 0.2))
    with pytest.raises(ValueError, match="mass"):
        attach_weight(build_panda(), mass=0.0)
    with pytest.raises(KeyError, match="gripper"):
        attach_pitcher(build_panda(), parent="gripper")
