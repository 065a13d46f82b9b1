"""Samples a constraint outside the model acted in: a base fitted to a scripted motion that rests
on a joint limit learns the arm's gravity with the learner's mask and misses it without.

The motion (MuJoCo, the CPU backend): 64 Pandas hold poses near home under gravity
compensation and a computed-torque PD. Half of them hold joint4 0.01 rad inside its upper
limit; their twins, at the same poses, aim 0.2 rad beyond it and press on with 15 N m more, so
they rest on the limit, whose force takes the excess: there tau - g is more than 15 N m on
joint4, and nothing in H qdd + c + g explains it. The backend flags exactly those samples
(`joint_limit`).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from oscar.dynamics import DynamicsSample, FitConfig, fit
from oscar.dynamics.learner import LearnerConfig
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.robot.panda import DEFAULT_QPOS, JOINT_UPPER, build_panda
from oscar.sim.mujoco_cpu import MujocoCpuBackend

J4 = 3
PUSH = 15.0
"""N m joint4 presses with beyond what its PD asks, in the envs resting on the limit."""
BOUND = 2.0
"""N m: the mean gravity error on joint4 a base fitted with the mask stays within, and one
fitted without it exceeds (the unmasked fit splits the limit's force with gravity)."""


def limit_motion(
    n: int = 64, steps: int = 40, settle: int = 10
) -> tuple[DynamicsSample, torch.Tensor]:
    """The samples of the motion (module docstring) after `settle` steps, and the true gravity
    torques (B, 7) at their states."""
    home = np.asarray(DEFAULT_QPOS["trace"])
    be = MujocoCpuBackend(build_panda(), n, home_qpos=home)
    half = n // 2
    g = torch.Generator().manual_seed(0)
    poses = torch.from_numpy(home) + 0.1 * (
        2 * torch.rand(half, 7, generator=g, dtype=torch.float64) - 1
    )
    poses[:, J4] = JOINT_UPPER[J4] - 0.01
    target = torch.cat((poses, poses))
    be.reset(torch.arange(n), target)
    target[half:, J4] = JOINT_UPPER[J4] + 0.2
    rows, gravity = [], []
    previous = be.qd.clone()
    for step in range(steps):
        acc = 100.0 * (target - be.q) - 20.0 * be.qd
        tau = be.gravity + torch.bmm(be.mass_matrix, acc[..., None])[..., 0]
        tau[half:, J4] += PUSH
        be.step(tau, 4)
        qdd = (be.qd - previous) / (4 * be.timestep)
        previous = be.qd.clone()
        if step >= settle:  # what the env records (oscar.tasks.base.TaskEnv._step)
            rows.append(
                DynamicsSample(
                    q=be.q.float(),
                    qd=be.qd.float(),
                    qdd=qdd.float(),
                    tau=be.applied_torque.float(),
                    valid=~be.diverged,
                    history=torch.zeros(n, 1, 28),
                    joint_limit=be.arm_limit_hit.clone(),
                    arm_world_contact=be.arm_world_contact.clone(),
                )
            )
            gravity.append(be.gravity.clone())
    names = ("q", "qd", "qdd", "tau", "valid", "history", "joint_limit", "arm_world_contact")
    data = DynamicsSample(**{k: torch.cat([getattr(r, k) for r in rows]) for k in names})
    return data, torch.cat(gravity)


def fitted_gravity_error(data: DynamicsSample, gravity: torch.Tensor, mask: bool) -> torch.Tensor:
    """(B, 7) N m |g_hat - g| of a small base fitted to `data` (inverse-dynamics loss only: the
    samples are static, they pin down g and not H), with or without the learner's mask."""
    torch.manual_seed(0)
    cfg = DynamicsModelConfig()
    cfg.base.hidden, cfg.base.depth = 32, 2
    model = DynamicsModel(cfg).float()
    learner = LearnerConfig(lr=2e-2, forward_weight=0.0, power_weight=0.0, mask_constrained=mask)
    fit(model, data, FitConfig(steps=300, batch_size=64), learner)
    with torch.no_grad():
        return (model.gravity(data.q).double() - gravity).abs()


@pytest.fixture(scope="module")
def motion() -> tuple[DynamicsSample, torch.Tensor]:
    return limit_motion()


def test_the_backend_flags_the_envs_resting_on_the_limit(motion):
    data, gravity = motion
    flagged = data.joint_limit.view(-1, 64)  # (steps, envs)
    assert flagged[:, 32:].all() and not flagged[:, :32].any()
    assert not data.arm_world_contact.any() and data.valid.all()
    excess = data.tau[data.joint_limit, J4].double() - gravity[data.joint_limit, J4]
    assert excess.mean() > PUSH  # the limit takes the PD's pull and the push
    assert (
        data.tau[~data.joint_limit, J4].double() - gravity[~data.joint_limit, J4]
    ).abs().mean() < 0.5


def test_with_the_mask_a_base_learns_gravity_that_it_misses_without(motion):
    data, gravity = motion
    masked = fitted_gravity_error(data, gravity, mask=True)
    unmasked = fitted_gravity_error(data, gravity, mask=False)
    assert masked[:, J4].mean() < BOUND < unmasked[:, J4].mean(), (
        masked[:, J4].mean(),
        unmasked[:, J4].mean(),
    )
    assert masked.mean() < unmasked.mean()
