"""Training the DeLaN base on the closed-form two-link arm reaches the accuracy targets."""

import torch

from oscar.dynamics.delan import DelanConfig
from oscar.dynamics.learner import (
    DynamicsLearner,
    LearnerConfig,
    normalized_mse,
    relative_frobenius,
)
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.dynamics.twolink import TwoLinkArm

STEPS = 2500  # ~10-20 s on one core; the benchmark runs the full-size version


def test_two_link_torque_and_mass_matrix_targets():
    torch.manual_seed(0)
    arm = TwoLinkArm()
    g = torch.Generator().manual_seed(1)
    train, test = arm.sample(20000, g), arm.sample(4000, g)
    cfg = DynamicsModelConfig(num_joints=2, base=DelanConfig(hidden=64, depth=2))
    model = DynamicsModel(cfg)
    learner = DynamicsLearner(model, LearnerConfig(lr=3e-3, velocity_limit=None, max_grad_norm=0))
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(learner.optimizer, STEPS, 3e-5)
    with torch.no_grad():
        before = normalized_mse(model.inverse(test["q"], test["qd"], test["qdd"]), test["tau"])
    for _ in range(STEPS):
        idx = torch.randint(0, 20000, (512,), generator=g)
        learner.update({k: v[idx] for k, v in train.items()})
        schedule.step()
    q, qd, qdd = test["q"], test["qd"], test["qdd"]
    with torch.no_grad():
        nmse = normalized_mse(model.inverse(q, qd, qdd), test["tau"])
        H_err = relative_frobenius(model.mass_matrix(q), arm.mass_matrix(q.double()).float())
        terms = model.dynamics(q, qd)
    assert before > 0.5  # the untrained model is no better than the mean
    assert nmse < 1e-3, nmse
    assert H_err < 0.02, H_err
    # the parts separately, against the closed form (not only their sum)
    assert normalized_mse(terms.g, arm.gravity(q.double()).float()) < 1e-3
    assert normalized_mse(terms.c, arm.coriolis(q.double(), qd.double()).float()) < 1e-2
