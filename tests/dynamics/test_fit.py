"""`fit`: the cosine schedule, the budget, datasets of either kind, and clear errors."""

import math

import pytest
import torch

from oscar.dynamics import DynamicsSample, FitConfig, fit
from oscar.dynamics.fit import cosine_lr
from oscar.dynamics.learner import DynamicsLearner, LearnerConfig
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.dynamics.twolink import TwoLinkArm


def test_cosine_is_torchs_cosine_annealing_in_closed_form():
    lr0, steps, r = 3e-3, 40, 0.01
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=lr0)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=r * lr0)
    for k in range(steps + 1):
        assert cosine_lr(lr0, k / steps, r) == pytest.approx(opt.param_groups[0]["lr"], rel=1e-9)
        opt.step()
        sched.step()
    assert cosine_lr(lr0, 0.0, r) == lr0 and cosine_lr(lr0, 2.0, r) == pytest.approx(r * lr0)


def test_a_two_joint_model_fits_with_the_stock_learner_config():
    """The stock `LearnerConfig` knows no robot: a 2-joint model trains with it as it is."""
    torch.manual_seed(0)
    model = DynamicsModel(DynamicsModelConfig(num_joints=2))
    data = TwoLinkArm().sample(256, torch.Generator().manual_seed(0))
    seen = []
    result = fit(
        model,
        data,
        FitConfig(steps=5, batch_size=32),
        callback=lambda k, t, losses: seen.append((k, losses["loss"])),
    )
    assert result.steps == 5 and [k for k, _ in seen] == [1, 2, 3, 4, 5]
    assert all(math.isfinite(loss) for _, loss in seen) and result.losses["valid"] == 1.0
    lr = result.learner.optimizer.param_groups[0]["lr"]  # the last step's: f = 4 / 5
    assert lr == pytest.approx(cosine_lr(LearnerConfig().lr, 4 / 5, 0.01))


def test_a_sample_dataset_and_a_time_budget(make_model, random_states):
    model = make_model("mult_free_z", dtype=torch.float32)
    T = model.encoder.config.history_length
    q, qd, qdd, tau = random_states(64, dtype=torch.float32)
    valid = torch.arange(64) % 2 == 0
    data = DynamicsSample(q, 0.5 * qd, qdd, tau, valid, torch.randn(64, T, 28))
    result = fit(model, data, FitConfig(seconds=0.5, batch_size=16), LearnerConfig(lr=1e-3))
    assert result.steps >= 1 and 0.0 < result.losses["valid"] < 1.0


def test_bad_requests_are_reported(make_model):
    model = make_model("base", dtype=torch.float32)
    data = {
        "q": torch.zeros(4, 7),
        "qd": torch.zeros(4, 7),
        "qdd": torch.zeros(4, 7),
        "tau": torch.zeros(3, 7),
    }
    with pytest.raises(ValueError, match="needs a budget"):
        fit(model, data, FitConfig())
    with pytest.raises(ValueError, match="differ in length"):
        fit(model, data, FitConfig(steps=1))
    frozen = make_model("base", dtype=torch.float32, freeze_base=True)
    with pytest.raises(RuntimeError, match="frozen"):
        fit(frozen, {k: v[:3] for k, v in data.items()}, FitConfig(steps=1))
    with pytest.raises(ValueError, match="velocity_limit needs 7 values"):
        DynamicsLearner(model, LearnerConfig(velocity_limit=(1.0, 2.0)))
