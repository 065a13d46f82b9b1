"""Fitting the DeLaN base to the closed-form two-link arm with the library's stock offline
settings (`fit` with `pretrain_learner_config()`, nothing robot-specific) reaches the accuracy
targets: held-out torque nMSE below 1e-3, relative error of H below 2 %, gravity and Coriolis
terms separately close to the closed form."""

import torch

from oscar.dynamics import FitConfig, fit
from oscar.dynamics.delan import DelanConfig
from oscar.dynamics.learner import normalized_mse, pretrain_learner_config, relative_frobenius
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.dynamics.twolink import TwoLinkArm

STEPS = 1500  # ~10-20 s on one core; the study (oscar.experiments.studies.delan_panda) runs more


def test_two_link_torque_and_mass_matrix_targets():
    torch.manual_seed(0)
    arm = TwoLinkArm()
    g = torch.Generator().manual_seed(1)
    train, test = arm.sample(20000, g), arm.sample(4000, g)
    cfg = DynamicsModelConfig(num_joints=2, base=DelanConfig(hidden=64, depth=2))
    model = DynamicsModel(cfg)
    with torch.no_grad():
        before = normalized_mse(model.inverse(test["q"], test["qd"], test["qdd"]), test["tau"])
    result = fit(model, train, FitConfig(steps=STEPS, seed=1), pretrain_learner_config())
    assert result.steps == STEPS and result.learner.updates == STEPS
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
