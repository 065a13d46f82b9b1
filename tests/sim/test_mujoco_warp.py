"""The MuJoCo Warp backend against the CPU backend, on Warp's CPU device (and on CUDA where there
is a GPU).

MuJoCo Warp computes in float32, the CPU backend in float64. On identical states (float32 values,
exactly representable in both) the views agree to a relative error max|warp - cpu| / max|cpu|, per
env and quantity, of at most `REL_FLOAT32` = 1e-5: a few hundred float32 roundings. One backend
of each kind is built per module (Warp's first step compiles its kernels) and shared by the tests;
each test starts from the home pose and the nominal model (the `warp` and `cpu` fixtures).
"""

from __future__ import annotations

import sys

import mujoco
import numpy as np
import pytest
import torch

wp = pytest.importorskip(
    "warp", reason="the warp backend needs the gpu extra: pip install 'oscar-mujoco[gpu]'"
)
pytest.importorskip(
    "mujoco_warp", reason="the warp backend needs the gpu extra: pip install 'oscar-mujoco[gpu]'"
)

from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER, build_panda  # noqa: E402
from oscar.robot.payloads import attach_weight  # noqa: E402
from oscar.sim import make_backend, registry  # noqa: E402
from oscar.sim.mujoco_cpu import MujocoCpuBackend  # noqa: E402
from oscar.sim.mujoco_warp import MujocoWarpBackend  # noqa: E402

HOME = DEFAULT_QPOS["trace"]
N = 4
REL_FLOAT32 = 1e-5
"""Relative error bound of float32 MuJoCo Warp against float64 MuJoCo on identical states."""
BOX_MASS = 2.0
CUDA = pytest.mark.skipif(
    not wp.is_cuda_available(), reason="needs a CUDA GPU (Warp finds no CUDA device)"
)


def scene() -> mujoco.MjSpec:
    """The Panda with a 1 kg box under the flange, and a free 2 kg box on the floor, away from
    the arm: masses, contacts and a free body in one scene (one kernel compile)."""
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    box = spec.worldbody.add_body(name="box", pos=[0.6, 0.6, 0.05])
    box.add_freejoint()
    box.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05] * 3,
                 mass=BOX_MASS, contype=1, conaffinity=3)  # fmt: skip
    return spec


OPTIONS = {"ee_site": "weight_site", "contact_bodies": ["box"], "home_qpos": HOME}


def home(n: int = N) -> torch.Tensor:
    return torch.from_numpy(np.broadcast_to(HOME, (n, 7)).copy())


def float32_poses(n: int, seed: int, spread: float = 0.4) -> tuple[torch.Tensor, torch.Tensor]:
    """Random arm poses and velocities, rounded to float32 (the same state in both backends)."""
    rng = np.random.default_rng(seed)
    q = np.clip(HOME + spread * rng.uniform(-1, 1, (n, 7)), JOINT_LOWER, JOINT_UPPER)
    qd = rng.normal(scale=0.5, size=(n, 7))
    return tuple(torch.from_numpy(x.astype(np.float32).astype(np.float64)) for x in (q, qd))


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    """max over envs of max|a - b| / max|b| (both (N, ...))."""
    a, b = a.double().cpu().flatten(1), b.double().cpu().flatten(1)
    return ((a - b).abs().amax(1) / b.abs().amax(1)).max().item()


def nominal(be) -> None:
    """Back to the nominal model (every field written so far) and the home pose."""
    for name in be.state_dict()["expanded"]:
        values = torch.as_tensor(np.array(getattr(be.model, name)))
        view = be.model_field(name)
        view[...] = values.to(view)
    be.commit_model()
    be.reset(torch.arange(be.num_envs), home(be.num_envs))


@pytest.fixture(scope="module")
def warp_module() -> MujocoWarpBackend:
    be = MujocoWarpBackend(scene(), N, device="cpu", **OPTIONS)
    be.step(be.gravity.clone())  # compile the step's kernels once, here
    return be


@pytest.fixture(scope="module")
def cpu_module() -> MujocoCpuBackend:
    return MujocoCpuBackend(scene(), N, **OPTIONS)


@pytest.fixture
def warp(warp_module: MujocoWarpBackend) -> MujocoWarpBackend:
    nominal(warp_module)
    return warp_module


@pytest.fixture
def cpu(cpu_module: MujocoCpuBackend) -> MujocoCpuBackend:
    nominal(cpu_module)
    return cpu_module


VIEWS = ("jacobian", "mass_matrix", "gravity", "bias", "ee_pos", "ee_quat", "ee_vel")


def test_views_match_the_cpu_backend_on_identical_states(warp, cpu):
    q, qd = float32_poses(N, seed=0, spread=1.0)
    for be in (warp, cpu):
        be.reset(torch.arange(N), q, qd)
    assert warp.qpos.dtype == torch.float64 and warp.device == torch.device("cpu")
    torch.testing.assert_close(warp.q, cpu.q, rtol=0, atol=0)  # the same state
    errors = {name: rel_err(getattr(warp, name), getattr(cpu, name)) for name in VIEWS}
    for name in ("link7", "weight", "box"):
        errors[f"body_pos({name})"] = rel_err(warp.body_pos(name), cpu.body_pos(name))
        errors[f"body_quat({name})"] = rel_err(warp.body_quat(name), cpu.body_quat(name))
    assert max(errors.values()) <= REL_FLOAT32, errors
    assert min(errors[name] for name in VIEWS) > 0  # float32 against float64: not exactly
    mass = warp.mass_matrix
    torch.testing.assert_close(mass, mass.transpose(1, 2), rtol=0, atol=0)
    assert (torch.linalg.eigvalsh(mass) > 0).all()
    torch.testing.assert_close(warp.ee_vel, torch.bmm(warp.jacobian, warp.qd[..., None])[..., 0])


def test_the_same_torques_held_for_one_second_give_the_same_trajectory(warp, cpu):
    """50 policy steps of 20 ms (4 substeps each, torques held): gravity compensation plus
    swinging torques of 1 N m, the same tensor fed to both backends, joint damping 1 N m s/rad.
    The arm moves by tenths of a radian; the float32 trajectory stays within 1e-4 rad (the ee
    within 0.1 mm) of the float64 one. (Undamped, the open-loop arm integrates the ~1e-6 N m
    float32 residual of the gravity torques into a drift of ~1e-4 rad in 1 s, even at rest.)"""
    q, _ = float32_poses(N, seed=1)
    for be in (warp, cpu):
        be.set_dof_params("dof_damping", torch.arange(N), torch.full((N, 7), 1.0))
        be.commit_model()
        be.reset(torch.arange(N), q)
    start = cpu.q.clone()
    freq = torch.linspace(0.5, 2.0, 7, dtype=torch.float64)
    worst = moved = 0.0
    for k in range(50):
        swing = torch.sin(2 * torch.pi * freq * 0.02 * k + torch.arange(N)[:, None])
        tau = cpu.gravity + swing
        for be in (warp, cpu):
            be.step(tau.clone(), substeps=4)
        worst = max(worst, (warp.q - cpu.q).abs().max().item())
        moved = max(moved, (cpu.q - start).abs().max().item())
    assert moved > 0.2, moved  # it really moved
    assert worst < 1e-4, worst
    torch.testing.assert_close(warp.ee_pos, cpu.ee_pos, rtol=0, atol=1e-4)
    torch.testing.assert_close(warp.time, cpu.time, rtol=1e-5, atol=0)
    torch.testing.assert_close(warp.body_pos("box"), cpu.body_pos("box"), rtol=0, atol=1e-4)
    assert not warp.diverged.any()


def test_contact_force_on_the_resting_box_is_its_weight(warp):
    for _ in range(25):
        warp.step(warp.gravity.clone())
    weight = torch.tensor([[0.0, 0.0, BOX_MASS * 9.81]] * N, dtype=torch.float64)
    torch.testing.assert_close(warp.contact_force("box"), weight, rtol=0, atol=1e-3)
    warp.forward()  # recomputing the stages keeps the last substep's contact forces
    torch.testing.assert_close(warp.contact_force("box"), weight, rtol=0, atol=1e-3)


def test_per_env_randomization_changes_only_its_env(warp, cpu):
    q, qd = float32_poses(N, seed=2)

    def run() -> torch.Tensor:
        warp.reset(torch.arange(N), q, qd)
        for _ in range(10):
            warp.step(warp.gravity.clone())
        return warp.qpos.clone()

    before = run()
    warp.set_dof_params("dof_damping", torch.tensor([2]), torch.full((1, 7), 5.0))
    with pytest.raises(RuntimeError, match=r"commit_model"):
        run()
    warp.commit_model(torch.tensor([2]))
    after = run()
    assert torch.equal(after[[0, 1, 3]], before[[0, 1, 3]])
    assert (after[2] - before[2]).abs().max() > 1e-3
    np.testing.assert_allclose(warp.env_model(2).dof_damping[:7], 5.0)
    np.testing.assert_allclose(warp.env_model(1).dof_damping[:7], 0.0)

    # a payload mass: gravity of that env only, as the CPU backend's, and MuJoCo's constants
    for be in (warp, cpu):
        be.reset(torch.arange(N), q)
    g0 = warp.gravity.clone()
    for be in (warp, cpu):
        be.set_body_mass(torch.tensor([1]), "weight", torch.tensor([2.0]))
        be.commit_model(torch.tensor([1]))
        be.forward()
    assert torch.equal(warp.gravity[[0, 2, 3]], g0[[0, 2, 3]])
    assert rel_err(warp.gravity, cpu.gravity) <= REL_FLOAT32
    assert rel_err(warp.mass_matrix, cpu.mass_matrix) <= REL_FLOAT32
    assert warp.body_mass("weight").tolist() == [1.0, 2.0, 1.0, 1.0]
    model = warp.env_model(1)
    np.testing.assert_allclose(model.body_inertia, cpu.env_model(1).body_inertia, rtol=1e-6)
    fresh = cpu.env_model(1)  # MuJoCo's own constants of that model
    mujoco.mj_setConst(fresh, mujoco.MjData(fresh))
    for name in ("body_subtreemass", "dof_invweight0", "body_invweight0", "actuator_acc0"):
        np.testing.assert_allclose(getattr(model, name), getattr(fresh, name), rtol=1e-4)

    # any batched field through model_field: friction of the box in env 3
    gid = warp.model.geom("box_geom").id
    warp.model_field("geom_friction")[3, gid, 0] = torch.tensor(0.25, dtype=torch.float64)
    warp.commit_model(torch.tensor([3]))
    assert warp.env_model(3).geom_friction[gid, 0] == pytest.approx(0.25)
    assert warp.env_model(0).geom_friction[gid, 0] == warp.model.geom_friction[gid, 0]


def test_reset_of_given_envs_leaves_the_others_as_they_were(warp, cpu):
    q, qd = float32_poses(N, seed=3)
    for be in (warp, cpu):
        be.reset(torch.arange(N), q, qd)
        for _ in range(25):  # the box comes to rest, the arm swings
            be.step(be.gravity.clone())
    kept = {name: getattr(warp, name).clone()
            for name in ("qpos", "qvel", "time", "applied_torque", *VIEWS)}  # fmt: skip
    kept["contact"] = warp.contact_force("box").clone()
    ids = torch.tensor([3, 1])
    q_new, qd_new = float32_poses(2, seed=4)
    box_pos = torch.tensor([[0.5, -0.5, 0.2], [0.7, 0.5, 0.3]], dtype=torch.float64)
    box_quat = torch.tensor([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    for be in (warp, cpu):
        be.reset(ids, q_new, qd_new, free_bodies={"box": (box_pos, box_quat)})
    others = [0, 2]
    for name in ("qpos", "qvel", "time", *VIEWS):
        assert torch.equal(getattr(warp, name)[others], kept[name][others]), name
    assert torch.equal(warp.contact_force("box")[others], kept["contact"][others])
    torch.testing.assert_close(warp.q[ids], q_new, rtol=0, atol=0)
    torch.testing.assert_close(warp.qd[ids], qd_new, rtol=0, atol=0)
    torch.testing.assert_close(warp.body_pos("box")[ids], box_pos, rtol=0, atol=1e-7)
    torch.testing.assert_close(warp.body_quat("box")[ids], box_quat / box_quat.norm(dim=1)[:, None])
    assert warp.time[ids].tolist() == [0.0, 0.0]
    assert (warp.contact_force("box")[ids] == 0).all()  # no contact solved yet in them
    assert (warp.applied_torque[ids] == 0).all() and (cpu.applied_torque[ids] == 0).all()
    assert torch.equal(warp.applied_torque[others], kept["applied_torque"][others])
    for name in VIEWS:  # the reset envs' views: the CPU backend's at the same state
        assert rel_err(getattr(warp, name)[ids], getattr(cpu, name)[ids]) <= REL_FLOAT32, name
    with pytest.raises(IndexError, match="out of range"):
        warp.reset(torch.tensor([0, N]), home(2))
    with pytest.raises(ValueError, match="unique"):
        warp.reset(torch.tensor([1, 1]), home(2))
    with pytest.raises(ValueError, match=r"qpos must have shape \(1, 7\)"):
        warp.reset(torch.tensor([1]), torch.zeros(1, 6))


def test_a_diverging_env_is_reset_and_flagged_not_propagated(warp):
    warp.qvel[1, 0] = float("nan")  # poison env 1
    healthy = warp.qpos[[0, 2, 3]].clone()
    warp.step(warp.gravity.clone())
    assert warp.diverged.tolist() == [False, True, False, False]
    total = warp.num_diverged_total
    assert total >= 1
    assert torch.isfinite(warp.qpos).all() and torch.isfinite(warp.bias).all()
    torch.testing.assert_close(warp.q[1], torch.from_numpy(HOME), rtol=0, atol=1e-6)
    assert (warp.qpos[[0, 2, 3], :7] - healthy[:, :7]).abs().max() < 1e-3  # the others went on
    warp.qvel[2, 3] = 500.0  # beyond max_joint_speed: diverged as well
    warp.step(warp.gravity.clone())
    assert warp.diverged.tolist() == [False, False, True, False]
    assert warp.num_diverged_total == total + 1
    warp.step(warp.gravity.clone())
    assert not warp.diverged.any()


def test_the_validity_flags_are_the_cpu_backends_on_identical_states(warp, cpu):
    """Random torques up to the limits from random poses: the arm at its joint limits and the
    weight (here part of the arm: no payload declared) or a link on the floor, in some substep
    of most steps. Each step starts both backends from the same float32 state; their flags
    agree, every step and env, and both flags occur."""
    q, qd = float32_poses(N, seed=8, spread=1.0)
    cpu.reset(torch.arange(N), q, qd)
    rng = np.random.default_rng(8)
    seen = torch.zeros(2)
    for _ in range(25):
        state = cpu.state_dict()
        state["state"] = state["state"].astype(np.float32).astype(np.float64)
        for be in (warp, cpu):
            be.load_state_dict(state)
        ctrl = torch.from_numpy(rng.normal(scale=40.0, size=(N, 7)))
        for be in (warp, cpu):
            be.step(ctrl.clone())
        assert warp.arm_limit_hit.dtype == torch.bool
        assert torch.equal(warp.arm_limit_hit, cpu.arm_limit_hit)
        assert torch.equal(warp.arm_world_contact, cpu.arm_world_contact)
        seen += torch.stack((cpu.arm_limit_hit.any(), cpu.arm_world_contact.any())).float()
    assert seen.min() > 0, seen


def test_state_dict_round_trip_is_exact_and_cpu_checkpoints_load(warp, cpu):
    q, qd = float32_poses(N, seed=5)
    warp.set_dof_params("dof_damping", torch.tensor([0, 3]), torch.full((2, 7), 2.0))
    warp.commit_model(torch.tensor([0, 3]))
    warp.reset(torch.arange(N), q, qd)
    for _ in range(3):
        warp.step(warp.gravity.clone())
    state = warp.state_dict()
    assert "dof_damping" in state["expanded"]

    def run() -> torch.Tensor:
        for t in range(5):
            warp.step(warp.gravity + 0.5 * np.sin(t))
        return torch.cat((warp.qpos, warp.qvel, warp.mass_matrix.flatten(1)), dim=1).clone()

    first = run()
    nominal(warp)  # elsewhere, and a nominal damping, before loading
    warp.load_state_dict(state)
    np.testing.assert_allclose(warp.env_model(3).dof_damping[:7], 2.0)
    assert torch.equal(run(), first)

    # a CPU backend's checkpoint: its state and per-env parameters, rounded to float32
    cpu.set_dof_params("dof_damping", torch.tensor([1]), torch.full((1, 7), 3.0))
    cpu.commit_model(torch.tensor([1]))
    cpu.reset(torch.arange(N), q, qd)
    for _ in range(3):
        cpu.step(cpu.gravity.clone())
    warp.load_state_dict(cpu.state_dict())
    np.testing.assert_allclose(warp.env_model(1).dof_damping[:7], 3.0)
    torch.testing.assert_close(warp.qpos, cpu.qpos, rtol=0, atol=1e-6)
    for name in VIEWS:
        assert rel_err(getattr(warp, name), getattr(cpu, name)) <= REL_FLOAT32, name
    with pytest.raises(ValueError, match="does not fit"):
        warp.load_state_dict({**state, "state": state["state"][:2]})


def test_env_data_is_mujocos_forward_of_the_env(warp):
    q, qd = float32_poses(N, seed=6)
    warp.reset(torch.arange(N), q, qd)
    data = warp.env_data(2)
    np.testing.assert_array_equal(data.qpos, warp.qpos[2].numpy())
    np.testing.assert_allclose(data.site_xpos[warp._ee], warp.ee_pos[2].numpy(), atol=1e-6)
    np.testing.assert_allclose(data.qfrc_bias[:7], warp.bias[2].numpy(), rtol=1e-4, atol=1e-5)


def test_model_writes_must_be_committed_and_bad_arguments_raise(warp):
    view = warp.model_field("body_mass")
    assert view.shape == (N, warp.model.nbody) and view.dtype == torch.float64
    assert view is warp.model_field("body_mass")  # one live tensor
    aabb = warp.model_field("geom_aabb")
    assert aabb.shape == (N, warp.model.ngeom, 6)  # MjModel's per-env layout
    calls = {
        "step": lambda: warp.step(torch.zeros(N, 7, dtype=torch.float64)),
        "reset": lambda: warp.reset(torch.tensor([0]), home(1)),
        "forward": lambda: warp.forward(),
    }
    for name, call in calls.items():
        with pytest.raises(RuntimeError, match=rf"{name}\(\).*\['body_mass', 'geom_aabb'\]"):
            call()
    warp.commit_model()
    with pytest.raises(ValueError, match=r"ctrl must have shape \(4, 7\)"):
        warp.step(torch.zeros(N, 6))
    with pytest.raises(ValueError, match="not a per-env model field of MuJoCo Warp"):
        warp.model_field("body_parentid")
    with pytest.raises(ValueError, match="unknown dof field"):
        warp.set_dof_params("dof_stiffness", torch.tensor([0]), torch.zeros(1, 7))
    with pytest.raises(KeyError, match="no body named 'puck'"):
        warp.body_pos("puck")
    with pytest.raises(KeyError, match="no contact sensor"):
        warp.contact_force("link7")
    with pytest.raises(ValueError, match="mass must be positive"):
        warp.set_body_mass(torch.tensor([0]), "weight", torch.tensor([0.0]))
    with pytest.raises(ValueError, match="no Warp device"):
        MujocoWarpBackend(build_panda(), 1, device="tpu")


def test_graph_replay_steps_bit_identically_to_eager_launches():
    spec = scene()
    pair = [MujocoWarpBackend(spec, 2, device="cpu", graph=g, **OPTIONS) for g in (True, False)]
    q, qd = float32_poses(2, seed=7)
    for be in pair:
        be.set_body_mass(torch.tensor([1]), "weight", torch.tensor([1.5]))
        be.commit_model(torch.tensor([1]))
        be.reset(torch.arange(2), q, qd)
        for t in range(3):
            be.step(be.gravity + np.sin(t), substeps=2)
        be.reset(torch.tensor([0]), home(1))
        be.step(be.gravity.clone())
    assert torch.equal(pair[0].qpos, pair[1].qpos)
    assert torch.equal(pair[0].mass_matrix, pair[1].mass_matrix)


def test_the_registry_builds_warp_by_name_and_names_the_missing_extra(monkeypatch):
    be = make_backend("warp", build_panda(), 1, device="cpu", home_qpos=HOME)
    assert isinstance(be, MujocoWarpBackend) and be.num_envs == 1
    monkeypatch.delitem(registry.BACKENDS, "warp")  # imported on first use: forget it
    monkeypatch.setitem(sys.modules, "oscar.sim.mujoco_warp", None)  # as if not installed
    with pytest.raises(ImportError, match=r"oscar-mujoco\[gpu\]"):
        make_backend("warp", build_panda(), 1)
    with pytest.raises(ValueError, match=r"unknown backend 'mjx'.*'cpu'.*'warp'"):
        make_backend("mjx", build_panda(), 1)


@CUDA
def test_on_cuda_the_views_live_on_the_gpu_and_match_the_cpu_backend(cpu):
    be = MujocoWarpBackend(scene(), N, device="cuda", **OPTIONS)
    assert be.device.type == "cuda" and be.jacobian.device.type == "cuda"
    q, qd = float32_poses(N, seed=8, spread=1.0)
    for backend in (be, cpu):
        backend.reset(torch.arange(N), q, qd)
    for name in VIEWS:
        assert rel_err(getattr(be, name), getattr(cpu, name)) <= REL_FLOAT32, name
    for _ in range(10):
        tau = cpu.gravity.clone()
        be.step(tau.cuda())
        cpu.step(tau)
    assert (be.q.cpu() - cpu.q).abs().max() < 1e-4
