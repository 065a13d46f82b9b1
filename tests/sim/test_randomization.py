"""Joint-parameter randomization: ranges, per-env values, resampling, and its effect on MuJoCo."""

import mujoco
import numpy as np
import pytest
import torch

from oscar.robot.panda import DEFAULT_QPOS, LINK_NAMES, build_panda
from oscar.sim.mujoco_cpu import MujocoCpuBackend
from oscar.sim.randomization import Range, apply_joint_randomization, joint_randomization


def test_log_uniform_range_statistics():
    r = Range(0.001, 0.1)
    x = r.sample((20000,), torch.Generator().manual_seed(0))
    assert r.contains(x)
    # log10 of a log-uniform sample is uniform on [-3, -1]: mean -2, std 2/sqrt(12)
    assert torch.log10(x).mean().item() == pytest.approx(-2.0, abs=0.02)
    assert torch.log10(x).std().item() == pytest.approx(2 / np.sqrt(12), abs=0.02)
    with pytest.raises(ValueError, match="positive"):
        Range(0.0, 1.0)
    with pytest.raises(ValueError, match="below"):
        Range(2.0, 1.0, log=False)


def test_sampled_parameters_reach_the_models_and_are_resampled_at_reset():
    n = 6
    be = MujocoCpuBackend(build_panda(), n, home_qpos=DEFAULT_QPOS["trace"])
    cfg = joint_randomization("train")
    gen = torch.Generator().manual_seed(1)
    ids = torch.arange(n)
    first = apply_joint_randomization(be, ids, cfg, gen)
    be.commit_model(ids)
    for name in ("friction", "damping", "armature"):
        assert getattr(cfg, name).contains(first[name])
        assert first[name].unique().numel() == n * 7  # differ between envs and joints
    assert cfg.inertia_offset.contains(first["inertia_offset"])
    links = [be.model.body(x).id for x in LINK_NAMES[1:]]
    for env in (0, 4):
        m = be.env_model(env)
        np.testing.assert_allclose(m.dof_damping[:7], first["damping"][env].numpy())
        np.testing.assert_allclose(m.dof_frictionloss[:7], first["friction"][env].numpy())
        np.testing.assert_allclose(m.dof_armature[:7], first["armature"][env].numpy())
        np.testing.assert_allclose(
            m.body_inertia[links],
            be.model.body_inertia[links] + first["inertia_offset"][env].item(),
        )
        # the armature is in MuJoCo's mass matrix
        d = mujoco.MjData(m)
        d.qpos[:7] = DEFAULT_QPOS["trace"]
        mujoco.mj_forward(m, d)
        full = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, full)
        be.reset(torch.tensor([env]), torch.from_numpy(DEFAULT_QPOS["trace"][None]))
        np.testing.assert_allclose(be.mass_matrix[env].numpy(), full, rtol=1e-12)
    second = apply_joint_randomization(be, torch.tensor([0, 1]), cfg, gen)
    be.commit_model(torch.tensor([0, 1]))
    assert not torch.equal(second["damping"], first["damping"][:2])
    np.testing.assert_allclose(be.env_model(0).dof_damping[:7], second["damping"][0].numpy())
    np.testing.assert_allclose(be.env_model(2).dof_damping[:7], first["damping"][2].numpy())


def test_named_distributions():
    assert joint_randomization("pretrain").damping.high == 0.001
    ood = joint_randomization("zero_shot")
    assert (ood.friction.low, ood.damping.low, ood.armature.low, ood.inertia_offset.low) == (
        0.01,
        0.1,
        0.005,
        0.01,
    )
    with pytest.raises(
        ValueError, match="valid: \\['pretrain', 'train', 'zero_shot', 'finetune'\\]"
    ):
        joint_randomization("ood")
