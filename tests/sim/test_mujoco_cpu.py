"""The CPU backend against MuJoCo's own functions and against physics."""

import mujoco
import numpy as np
import pytest
import torch

from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER, build_panda
from oscar.robot.payloads import attach_weight
from oscar.sim.mujoco_cpu import MujocoCpuBackend

HOME = DEFAULT_QPOS["trace"]
# the backend's two batch layouts: one MjData per env, or one per thread
BOTH_LAYOUTS = pytest.mark.parametrize(
    "persistent", [True, False], ids=["per_env_data", "per_thread_data"]
)


def random_poses(n: int, seed: int = 0, spread: float = 0.4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(HOME + spread * rng.uniform(-1, 1, (n, 7)), JOINT_LOWER, JOINT_UPPER)


def weighted_backend(n: int, **kwargs) -> MujocoCpuBackend:
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    return MujocoCpuBackend(spec, n, ee_site="weight_site", home_qpos=HOME, **kwargs)


def single(be: MujocoCpuBackend, q: np.ndarray, qd: np.ndarray | None = None):
    m = be.model
    d = mujoco.MjData(m)
    d.qpos[:7] = q
    if qd is not None:
        d.qvel[:7] = qd
    mujoco.mj_forward(m, d)
    return m, d


@BOTH_LAYOUTS
def test_jacobian_matches_finite_differences_of_the_ee_pose(persistent: bool):
    be = weighted_backend(4, persistent=persistent)
    q = random_poses(4)
    be.reset(torch.arange(4), torch.from_numpy(q))
    m, d = be.model, mujoco.MjData(be.model)
    site = m.site("weight_site").id
    eps = 1e-6
    for env in range(4):
        fd = np.zeros((6, 7))
        for j in range(7):
            poses = []
            for sign in (1, -1):
                d.qpos[:7] = q[env]
                d.qpos[j] += sign * eps
                mujoco.mj_kinematics(m, d)
                poses.append((d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()))
            (p1, r1), (p0, r0) = poses
            fd[:3, j] = (p1 - p0) / (2 * eps)
            omega = np.zeros(3)  # angular velocity of R from the skew part of dR R^T
            skew = (r1 - r0) / (2 * eps) @ r1.T
            omega[:] = skew[2, 1], skew[0, 2], skew[1, 0]
            fd[3:, j] = omega
        np.testing.assert_allclose(be.jacobian[env].numpy(), fd, atol=1e-6)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        _, dref = single(be, q[env])
        mujoco.mj_jacSite(m, dref, jacp, jacr, site)
        np.testing.assert_allclose(be.jacobian[env].numpy(), np.vstack([jacp, jacr]), atol=1e-12)


def test_ee_twist_is_mujocos_site_velocity():
    be = weighted_backend(3)
    q, qd = random_poses(3), np.random.default_rng(1).normal(size=(3, 7))
    be.reset(torch.arange(3), torch.from_numpy(q), torch.from_numpy(qd))
    for env in range(3):
        m, d = single(be, q[env], qd[env])
        vel = np.zeros(6)  # [rot; lin] in the world frame
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, m.site("weight_site").id, vel, 0)
        np.testing.assert_allclose(
            be.ee_vel[env].numpy(), np.concatenate([vel[3:], vel[:3]]), atol=1e-10
        )


@BOTH_LAYOUTS
def test_mass_matrix_is_the_arm_block_of_fullM_and_spd(persistent: bool):
    be = weighted_backend(5, persistent=persistent)
    q = random_poses(5, seed=2, spread=1.0)
    be.reset(torch.arange(5), torch.from_numpy(q))
    for env in range(5):
        m, d = single(be, q[env])
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        np.testing.assert_allclose(
            be.mass_matrix[env].numpy(), full[:7, :7], rtol=1e-12, atol=1e-14
        )
    mass = be.mass_matrix
    torch.testing.assert_close(mass, mass.transpose(1, 2), rtol=0, atol=0)
    assert (torch.linalg.eigvalsh(mass) > 0).all()


@BOTH_LAYOUTS
def test_gravity_and_bias_match_mujoco(persistent: bool):
    be = weighted_backend(4, persistent=persistent)
    q, qd = random_poses(4, seed=3, spread=1.0), np.random.default_rng(4).normal(size=(4, 7))
    be.reset(torch.arange(4), torch.from_numpy(q), torch.from_numpy(qd))
    for env in range(4):
        m, d = single(be, q[env], qd[env])
        np.testing.assert_allclose(be.bias[env].numpy(), d.qfrc_bias[:7], atol=1e-12)
        _, d0 = single(be, q[env])  # at rest the bias is gravity alone
        np.testing.assert_allclose(be.gravity[env].numpy(), d0.qfrc_bias[:7], atol=1e-10)


def test_gravity_compensation_holds_the_arm_still():
    """tau = g(q) held over 4 substeps, zero damping: drift under 1 mm over 2 s."""
    be = weighted_backend(3)
    q = random_poses(3, seed=5)
    be.reset(torch.arange(3), torch.from_numpy(q))
    start = be.ee_pos.clone()
    drift = torch.zeros(3, dtype=torch.float64)
    for _ in range(100):  # 100 x 20 ms
        be.step(be.gravity.clone(), substeps=4)
        drift = torch.maximum(drift, (be.ee_pos - start).norm(dim=1))
    assert (drift < 1e-3).all(), drift
    # and without compensation it falls: the test can fail
    be.reset(torch.arange(3), torch.from_numpy(q))
    for _ in range(25):
        be.step(torch.zeros(3, 7, dtype=torch.float64))
    assert ((be.ee_pos - start).norm(dim=1) > 0.01).all()


@BOTH_LAYOUTS
def test_batched_stepping_equals_a_serial_mj_step_loop_exactly(persistent: bool):
    n, steps = 6, 30
    be = weighted_backend(n, nthread=2, persistent=persistent)
    q = random_poses(n, seed=6)
    be.reset(torch.arange(n), torch.from_numpy(q))
    rng = np.random.default_rng(7)
    torques = rng.normal(scale=1.0, size=(steps, n, 7))
    m = be.model
    datas = []
    for env in range(n):
        d = mujoco.MjData(m)
        d.qpos[:7] = q[env]
        mujoco.mj_forward(m, d)
        datas.append(d)
    for t in range(steps):
        ctrl = torch.from_numpy(torques[t]) + be.gravity
        for env, d in enumerate(datas):
            d.ctrl[:7] = ctrl[env].numpy()
            mujoco.mj_step(m, d, 4)
        be.step(ctrl, substeps=4)
    assert (be.qpos[:, :7] - torch.from_numpy(q)).abs().max() > 0.05  # it really moved
    for env, d in enumerate(datas):
        np.testing.assert_array_equal(be.qpos[env].numpy(), d.qpos)
        np.testing.assert_array_equal(be.qvel[env].numpy(), d.qvel)


def test_randomizing_one_envs_damping_changes_only_that_env():
    n = 4
    be = weighted_backend(n)
    q = np.broadcast_to(HOME, (n, 7)).copy()
    qd = np.full((n, 7), 0.5)

    def run() -> torch.Tensor:
        be.reset(torch.arange(n), torch.from_numpy(q), torch.from_numpy(qd))
        for _ in range(20):
            be.step(be.gravity.clone())
        return be.qpos.clone()

    before = run()
    be.set_dof_params("dof_damping", torch.tensor([2]), torch.full((1, 7), 5.0))
    be.commit_model(torch.tensor([2]))
    after = run()
    assert torch.equal(after[[0, 1, 3]], before[[0, 1, 3]])
    assert not torch.allclose(after[2], before[2], atol=1e-3)
    np.testing.assert_allclose(be.env_model(2).dof_damping[:7], 5.0)
    np.testing.assert_allclose(be.env_model(1).dof_damping[:7], 0.0)


def test_payload_mass_randomization_changes_gravity_per_env():
    be = weighted_backend(3)
    be.reset(torch.arange(3), torch.from_numpy(np.broadcast_to(HOME, (3, 7)).copy()))
    g0 = be.gravity.clone()
    be.set_body_mass(torch.tensor([1]), "weight", torch.tensor([2.0]))
    be.commit_model(torch.tensor([1]))
    be.forward()
    assert torch.equal(be.gravity[[0, 2]], g0[[0, 2]])
    m, d = single(be, HOME)
    m2 = be.env_model(1)
    d2 = mujoco.MjData(m2)
    d2.qpos[:7] = HOME
    mujoco.mj_forward(m2, d2)
    np.testing.assert_allclose(be.gravity[1].numpy(), d2.qfrc_bias[:7], atol=1e-10)
    assert m2.body("weight").mass[0] == 2.0
    np.testing.assert_allclose(m2.body("weight").inertia, 2.0 * m.body("weight").inertia)


@BOTH_LAYOUTS
def test_contact_force_on_a_resting_body_is_its_weight(persistent: bool):
    spec = build_panda()
    box = spec.worldbody.add_body(name="box", pos=[0.6, 0.6, 0.05])
    box.add_freejoint()
    box.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], mass=2.0, contype=1, conaffinity=3
    )
    be = MujocoCpuBackend(
        spec, 2, contact_bodies=["box", "link7"], home_qpos=HOME, persistent=persistent
    )
    be.reset(torch.arange(2), torch.from_numpy(np.broadcast_to(HOME, (2, 7)).copy()))
    for _ in range(50):
        be.step(be.gravity.clone())
    force = be.contact_force("box")
    np.testing.assert_allclose(force.numpy(), [[0, 0, 2.0 * 9.81]] * 2, atol=1e-6)
    np.testing.assert_allclose(be.contact_force("link7").numpy(), 0.0)
    np.testing.assert_allclose(be.body_pos("box")[:, 2].numpy(), 0.05, atol=2e-3)


@BOTH_LAYOUTS
def test_free_body_reset_and_diverging_env_is_reset_not_propagated(persistent: bool):
    spec = build_panda()
    ball = spec.worldbody.add_body(name="ball", pos=[0.6, 0.0, 0.5])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], mass=0.2)
    be = MujocoCpuBackend(spec, 3, home_qpos=HOME, persistent=persistent)
    pos = torch.tensor([[0.5, 0.1, 0.4], [0.6, 0.0, 0.3], [0.7, -0.1, 0.2]], dtype=torch.float64)
    quat = torch.tensor([[1.0, 0, 0, 0]] * 3, dtype=torch.float64)
    be.reset(
        torch.arange(3),
        torch.from_numpy(np.broadcast_to(HOME, (3, 7)).copy()),
        free_bodies={"ball": (pos, quat)},
    )
    torch.testing.assert_close(be.body_pos("ball"), pos)
    be.qvel[1, 0] = float("nan")  # poison env 1
    healthy = be.qpos[[0, 2]].clone()
    be.step(be.gravity.clone())
    assert be.diverged.tolist() == [False, True, False]
    assert torch.isfinite(be.qpos).all() and torch.isfinite(be.bias).all()
    np.testing.assert_allclose(be.q[1].numpy(), HOME)
    assert be.num_diverged_total == 1
    assert (be.qpos[[0, 2], :7] - healthy[:, :7]).abs().max() < 1e-3  # the others went on
    be.step(be.gravity.clone())
    assert not be.diverged.any()


def test_bad_arguments_raise_clear_errors():
    be = weighted_backend(2)
    q = torch.from_numpy(np.broadcast_to(HOME, (2, 7)).copy())
    with pytest.raises(ValueError, match=r"ctrl must have shape \(2, 7\)"):
        be.step(torch.zeros(2, 6))
    with pytest.raises(IndexError, match="out of range"):
        be.reset(torch.tensor([0, 5]), q)
    with pytest.raises(ValueError, match="unique"):
        be.reset(torch.tensor([1, 1]), q)
    with pytest.raises(ValueError, match=r"qpos must have shape \(1, 7\)"):
        be.reset(torch.tensor([1]), torch.zeros(1, 6))
    with pytest.raises(KeyError, match="no body named 'puck'"):
        be.body_pos("puck")
    with pytest.raises(KeyError, match="no site named 'tip'"):
        MujocoCpuBackend(build_panda(), 1, ee_site="tip")
    with pytest.raises(KeyError, match="contact body 'puck'"):
        MujocoCpuBackend(build_panda(), 1, contact_bodies=["puck"])
    with pytest.raises(KeyError, match="no contact sensor"):
        be.contact_force("link7")
    with pytest.raises(ValueError, match="unknown dof field"):
        be.set_dof_params("dof_stiffness", torch.tensor([0]), torch.zeros(1, 7))
    with pytest.raises(ValueError, match="num_envs"):
        MujocoCpuBackend(build_panda(), 0)
    with pytest.raises(ValueError, match="per-env gravity is not supported"):
        be.model_field("opt.gravity")  # the gravity view would go stale


def test_per_env_and_per_thread_batches_agree_and_checkpoint_into_each_other():
    """Both batch layouts step bit-identically; a state_dict of one restores into the other
    (with per-env damping), and env_data describes the current state in both."""
    n = 3
    q = torch.from_numpy(random_poses(n, seed=8))
    damping = torch.tensor([[0.5] * 7, [2.0] * 7, [0.0] * 7], dtype=torch.float64)
    pair = [weighted_backend(n, persistent=p) for p in (True, False)]
    assert [be.persistent for be in pair] == [True, False]
    for be in pair:
        be.set_dof_params("dof_damping", torch.arange(n), damping)
        be.commit_model(torch.arange(n))
        be.reset(torch.arange(n), q)
        for t in range(10):
            be.step(be.gravity + 0.5 * np.sin(t), substeps=4)
    np.testing.assert_array_equal(pair[0].qpos.numpy(), pair[1].qpos.numpy())
    np.testing.assert_array_equal(pair[0].jacobian.numpy(), pair[1].jacobian.numpy())
    for be in pair:
        data = be.env_data(1)
        np.testing.assert_array_equal(data.qpos, be.qpos[1].numpy())
        np.testing.assert_allclose(data.site_xpos[be._ee], be.ee_pos[1].numpy(), atol=1e-12)
    state = pair[0].state_dict()
    other = weighted_backend(n, persistent=False)
    other.load_state_dict(state)
    for be in (pair[0], other):
        for _ in range(5):
            be.step(be.gravity.clone(), substeps=4)
    np.testing.assert_array_equal(pair[0].qpos.numpy(), other.qpos.numpy())
    assert (pair[0].qpos - pair[1].qpos).abs().max() > 0  # damping differs from before: it moved
