"""The backend interface: the ordering rule for model writes, zero-copy model fields, backends by
name, and an interface that declares what the CPU backend offers."""

import copy
import inspect

import mujoco
import numpy as np
import pytest
import torch

from oscar.robot.panda import DEFAULT_QPOS, LINK_NAMES, build_panda
from oscar.robot.payloads import attach_weight
from oscar.sim import SimBackend, backend_names, make_backend
from oscar.sim.mujoco_cpu import MujocoCpuBackend
from oscar.sim.randomization import apply_joint_randomization, joint_randomization
from oscar.sim.registry import OPTIONAL_BACKENDS, backend_class

HOME = DEFAULT_QPOS["trace"]
# the fields mj_setConst derives from masses, inertias and armature
DERIVED = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")


def ball_backend(n: int) -> SimBackend:
    """A Panda with a 1 kg box under the flange and a free ball on the floor."""
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    ball = spec.worldbody.add_body(name="ball", pos=[0.6, 0.0, 0.05])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], mass=0.2)
    return make_backend("cpu", spec, n, ee_site="weight_site", home_qpos=HOME)


def home(n: int) -> torch.Tensor:
    return torch.from_numpy(np.broadcast_to(HOME, (n, 7)).copy())


def set_const_of(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of `model` with its constants recomputed by MuJoCo's own mj_setConst."""
    fresh = copy.copy(model)
    mujoco.mj_setConst(fresh, mujoco.MjData(fresh))
    return fresh


def test_pending_model_writes_make_step_reset_forward_and_placement_raise():
    be = ball_backend(2)
    ids = torch.tensor([1])
    be.set_dof_params("dof_armature", ids, torch.full((1, 7), 0.01))
    be.model_field("geom_size")  # a writable view handed out counts as a write
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    calls = {
        "step": lambda: be.step(torch.zeros(2, 7, dtype=torch.float64)),
        "reset": lambda: be.reset(ids, home(1)),
        "forward": lambda: be.forward(),
        "set_free_body": lambda: be.set_free_body(ids, "ball", torch.zeros(1, 3), quat),
    }
    for name, call in calls.items():
        with pytest.raises(RuntimeError, match=rf"{name}\(\).*\['dof_armature', 'geom_size'\]"):
            call()
    be.commit_model(ids)
    for call in calls.values():  # committed: each runs
        call()
    be.set_body_mass(ids, "ball", torch.tensor([0.5]))
    with pytest.raises(RuntimeError, match=r"\['body_mass', 'body_inertia'\].*commit_model"):
        be.step(torch.zeros(2, 7, dtype=torch.float64))


def test_commit_model_gives_the_constants_of_mujocos_own_set_const():
    be = ball_backend(3)
    link3 = be.model.body("link3").id
    written = torch.tensor([0, 2])
    be.set_dof_params("dof_armature", written, torch.full((2, 7), 0.02))
    be.set_body_mass(written, "weight", torch.tensor([3.0, 0.5]))
    masses = be.model_field("body_mass")
    masses[written, link3] = 2.0 * float(be.model.body_mass[link3])  # an arm link, by hand
    stale = be.env_model(0)  # written, not yet committed: the nominal constants
    for name in DERIVED:
        np.testing.assert_array_equal(getattr(stale, name), getattr(be.model, name))
        assert not np.allclose(getattr(set_const_of(stale), name), getattr(be.model, name))
    be.commit_model(written)
    for env in (0, 2):
        model = be.env_model(env)
        reference = set_const_of(model)
        for name in DERIVED:
            np.testing.assert_array_equal(getattr(model, name), getattr(reference, name))
    for name in DERIVED:  # env 1 was not written
        np.testing.assert_array_equal(getattr(be.env_model(1), name), getattr(be.model, name))
    # the gravity view follows the masses, also the one written through model_field
    be.reset(torch.arange(3), home(3))
    for env in range(3):
        model = be.env_model(env)
        data = mujoco.MjData(model)
        data.qpos[:7] = HOME
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(be.gravity[env].numpy(), data.qfrc_bias[:7], atol=1e-10)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        np.testing.assert_allclose(be.mass_matrix[env].numpy(), full[:7, :7], rtol=1e-12)
    assert not torch.allclose(be.gravity[0], be.gravity[1])


def test_one_commit_after_all_writes_steps_as_a_commit_after_each():
    """mj_setConst of an env depends only on its model: committing once at the end of a reset's
    writes is the same simulation, bit for bit, as committing after every write."""
    n = 4
    ids = torch.arange(n)
    weight = torch.linspace(0.5, 2.0, n, dtype=torch.float64)
    config = joint_randomization("train")
    sampled = apply_joint_randomization(
        ball_backend(n), ids, config, torch.Generator().manual_seed(3)
    )
    each, once = ball_backend(n), ball_backend(n)
    links = [each.model.body(name).id for name in LINK_NAMES[1:]]
    ball = each.model.body("ball").id
    # one commit after each write, in the randomization's order
    for field, key in (("dof_frictionloss", "friction"), ("dof_damping", "damping")):
        each.set_dof_params(field, ids, sampled[key])
        each.commit_model(ids)
    inertia = (
        torch.from_numpy(each.model.body_inertia[links]) + sampled["inertia_offset"][:, None, None]
    )
    each.model_field("body_inertia")[ids[:, None], torch.tensor(links)[None, :]] = inertia
    each.commit_model(ids)
    each.set_dof_params("dof_armature", ids, sampled["armature"])
    each.commit_model(ids)
    each.set_body_mass(ids, "weight", weight)
    each.commit_model(ids)
    each.model_field("body_mass")[ids, ball] = 0.7
    each.commit_model(ids)
    # the same writes, one commit
    apply_joint_randomization(once, ids, config, torch.Generator().manual_seed(3))
    once.set_body_mass(ids, "weight", weight)
    once.model_field("body_mass")[ids, ball] = 0.7
    once.commit_model(ids)
    for be in (each, once):
        be.reset(ids, home(n))
        for t in range(15):
            be.step(be.gravity + 0.3 * np.sin(t))
    np.testing.assert_array_equal(each.qpos.numpy(), once.qpos.numpy())
    for name in DERIVED:
        np.testing.assert_array_equal(
            getattr(each.env_model(2), name), getattr(once.env_model(2), name)
        )
    np.testing.assert_array_equal(each.env_model(1).body_inertia, once.env_model(1).body_inertia)
    assert (each.q - home(n)).abs().max() > 1e-3  # it moved


def test_model_field_is_a_live_zero_copy_torch_view():
    be = ball_backend(2)
    damping = be.model_field("dof_damping")
    assert isinstance(damping, torch.Tensor)
    assert damping.shape == (2, be.model.nv) and damping.dtype == torch.float64
    assert damping.device == be.device
    damping[1, :7] = torch.full((7,), 3.0, dtype=torch.float64)  # write through it
    be.commit_model(torch.tensor([1]))
    np.testing.assert_array_equal(be.env_model(1).dof_damping[:7], 3.0)
    np.testing.assert_array_equal(be.env_model(0).dof_damping[:7], be.model.dof_damping[:7])
    be.set_dof_params("dof_damping", torch.tensor([0]), torch.full((1, 7), 0.25))
    be.commit_model(torch.tensor([0]))
    np.testing.assert_array_equal(damping[0, :7].numpy(), 0.25)  # the setter's write shows
    again = be.model_field("dof_damping")
    assert again.data_ptr() == damping.data_ptr()  # the same memory, not a copy
    be.commit_model()
    np.testing.assert_array_equal(be.model.dof_damping, 0.0)  # the nominal model is untouched


def test_backends_by_name():
    assert backend_names()[0] == "cpu"
    be = make_backend("cpu", build_panda(), 2, home_qpos=HOME, nthread=1)
    assert isinstance(be, MujocoCpuBackend) and isinstance(be, SimBackend)
    assert be.num_envs == 2 and be.device == torch.device("cpu")
    with pytest.raises(ValueError, match=r"unknown backend 'physx'; valid: \['cpu'.*\]"):
        make_backend("physx", build_panda(), 2)


# what the CPU backend offers beyond the interface: its own construction and bookkeeping
CPU_ONLY = {"spec", "persistent", "ee_site", "home_qpos", "max_joint_speed", "num_diverged_total"}


def test_the_interface_declares_every_public_member_of_the_cpu_backend():
    be = ball_backend(1)
    public = {name for name in dir(be) if not name.startswith("_")}
    declared = {name for name in dir(SimBackend) if not name.startswith("_")}
    declared |= set(inspect.get_annotations(SimBackend))
    assert public - CPU_ONLY <= declared, sorted(public - CPU_ONLY - declared)
    assert "set_const" not in public and "set_body_inertia" not in public


TEMPLATE = (
    "step",
    "reset",
    "set_free_body",
    "forward",
    "set_dof_params",
    "set_body_mass",
    "set_geom_friction",
    "model_field",
    "commit_model",
    "load_state_dict",
)
"""The public methods the interface implements itself (validation, the ordering rule)."""


def test_every_backend_drives_and_writes_through_the_interfaces_own_methods():
    classes = [MujocoCpuBackend]
    for name in OPTIONAL_BACKENDS:
        try:
            classes.append(backend_class(name))
        except ImportError:  # the extra is not installed: nothing of it to check
            pass
    for cls in classes:
        overridden = [n for n in TEMPLATE if getattr(cls, n) is not getattr(SimBackend, n)]
        assert not overridden, (cls.__name__, overridden)
