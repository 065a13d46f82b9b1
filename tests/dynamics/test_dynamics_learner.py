"""The learner: loss decreases, checkpoints restore exactly, freezing, masking, normalization."""

import copy
import math

import pytest
import torch

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig, RunningMoments
from oscar.robot.panda import VELOCITY_LIMIT

PANDA_LIMIT = tuple(VELOCITY_LIMIT.tolist())  # the stock config has none: the robot sets it


def batch_of(random_states, b=64, seed=1, dtype=torch.float32):
    q, qd, qdd, tau = random_states(b, dtype=dtype, seed=seed)
    return {"q": q, "qd": 0.5 * qd, "qdd": qdd, "tau": tau}


def params(module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_update_reduces_the_loss(make_model, random_states):
    model = make_model("base", dtype=torch.float32)
    learner = DynamicsLearner(model, LearnerConfig(lr=3e-3))
    batch = batch_of(random_states)
    first = learner.evaluate(batch)["loss"]
    for _ in range(100):
        out = learner.update(batch)
    assert set(out) >= {"loss", "inverse", "forward", "power", "grad_norm", "valid"}
    assert learner.evaluate(batch)["loss"] < 0.5 * first
    assert learner.updates == 100


def test_state_dict_round_trip_is_exact(make_model, random_states):
    model = make_model("mult_free_z", dtype=torch.float32)
    cfg = LearnerConfig(lr=1e-3, normalize_joints=True, max_samples=48)
    learner = DynamicsLearner(model, cfg)
    hist = torch.randn(64, model.encoder.config.history_length, 28)
    batch = {**batch_of(random_states), "history": hist}
    for _ in range(3):
        learner.update(batch)
    state = copy.deepcopy(learner.state_dict())
    twin = DynamicsLearner(make_model("mult_free_z", dtype=torch.float32, seed=7), cfg)
    twin.load_state_dict(state)
    stale = DynamicsLearner(make_model("mult_free_z", dtype=torch.float32, seed=7), cfg)
    stale.model.load_state_dict(state["model"])  # same weights, fresh optimizer and statistics
    out_a, out_b, out_c = learner.update(batch), twin.update(batch), stale.update(batch)
    assert out_a == out_b
    for a, b in zip(learner.model.parameters(), twin.model.parameters(), strict=True):
        assert torch.equal(a, b)
    assert out_c != out_a  # the optimizer state and statistics do matter
    assert twin.updates == learner.updates == 4


def test_frozen_base_stays_bit_for_bit(make_model, random_states):
    model = make_model("mult_free_z", dtype=torch.float32, freeze_base=True)
    learner = DynamicsLearner(model, LearnerConfig(lr=1e-3))
    base0, res0 = params(model.base), params(model.residual)
    hist = torch.randn(64, model.encoder.config.history_length, 28)
    for _ in range(5):
        learner.update({**batch_of(random_states), "history": hist})
    assert all(torch.equal(a, b) for a, b in zip(base0, params(model.base), strict=True))
    assert all(not torch.equal(a, b) for a, b in zip(res0, params(model.residual), strict=True))
    assert not any(p.requires_grad for p in model.base.parameters())
    opt_params = {id(p) for g in learner.optimizer.param_groups for p in g["params"]}
    assert not opt_params & {id(p) for p in model.base.parameters()}
    model.train()
    assert not model.base.training and model.residual.training


def test_samples_over_the_velocity_limit_are_masked(make_model, random_states):
    model = make_model("base", dtype=torch.float32)
    learner = DynamicsLearner(model, LearnerConfig(velocity_limit=PANDA_LIMIT))
    good = batch_of(random_states, b=32)
    bad = batch_of(random_states, b=8, seed=5)
    bad["qd"][:, 4] = float(VELOCITY_LIMIT[4]) * 1.01  # one joint just over its limit
    bad["tau"] = bad["tau"] * 1e6
    mixed = {k: torch.cat((good[k], bad[k])) for k in good}
    a, b = learner.losses(good), learner.losses(mixed)
    for k in ("loss", "inverse", "forward", "power"):
        assert torch.allclose(a[k], b[k], rtol=1e-6)
    assert float(b["valid"]) == pytest.approx(32 / 40)
    unmasked = DynamicsLearner(model, LearnerConfig(velocity_limit=None)).losses(mixed)
    assert float(unmasked["loss"].detach()) > 1e6 * float(a["loss"].detach())
    # an explicit mask works the same way
    masked = {**mixed, "mask": torch.arange(40) < 32}
    c = DynamicsLearner(model, LearnerConfig(velocity_limit=None)).losses(masked)
    assert torch.allclose(a["loss"], c["loss"], rtol=1e-6)


def test_per_joint_normalization(make_model, random_states):
    model = make_model("base", dtype=torch.float64)
    learner = DynamicsLearner(model, LearnerConfig(normalize_joints=True, velocity_limit=None))
    batch = batch_of(random_states, b=200, dtype=torch.float64)
    batch["tau"][:, 0] *= 100.0  # a shoulder-like joint with a much larger torque scale
    learner.losses(batch, update_stats=True)
    var = learner.stats["tau"].variance()
    assert torch.allclose(var, batch["tau"].var(0, unbiased=False), rtol=1e-10)
    pred = model.predict(batch["q"], batch["qd"], batch["qdd"], batch["tau"])
    expected = (((pred.tau - batch["tau"]) ** 2) / var).sum(-1).mean()
    assert torch.allclose(learner.losses(batch)["inverse"], expected, rtol=1e-10)


def test_running_moments_merge_batches():
    m = RunningMoments(3, torch.float64, torch.device("cpu"))
    x = torch.randn(100, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 5.0
    w = (torch.arange(100) % 3 != 0).double()
    for chunk in range(4):
        sl = slice(25 * chunk, 25 * chunk + 25)
        m.update(x[sl], w[sl])
    kept = x[w.bool()]
    assert torch.allclose(m.variance(), kept.var(0, unbiased=False), rtol=1e-12)
    assert torch.allclose(m.mean, kept.mean(0), rtol=1e-12)


def test_bad_batches_and_frozen_models_are_reported(make_model, random_states):
    model = make_model("mult_free_z", dtype=torch.float32)
    learner = DynamicsLearner(model)
    batch = batch_of(random_states)
    with pytest.raises(KeyError, match="history"):
        learner.update(batch)
    with pytest.raises(KeyError, match="missing \\['qdd'\\]"):
        learner.update({k: v for k, v in batch.items() if k != "qdd"})
    with pytest.raises(KeyError, match="unknown batch keys \\['qddd'\\]"):
        learner.update({**batch, "qddd": batch["qdd"]})
    frozen = make_model("base", dtype=torch.float32, freeze_base=True)
    with pytest.raises(RuntimeError, match="frozen"):
        DynamicsLearner(frozen).update(batch)


def test_model_variants_are_fresh_configs():
    from oscar.dynamics.model import MODEL_VARIANTS, model_variant

    a, b = model_variant("oscar"), model_variant("oscar")
    assert a is not b and a.base is not b.base  # no shared mutable defaults
    assert (a.use_residual, a.use_extrinsics, a.freeze_base) == (True, True, True)
    assert a.residual == "multiplicative"
    assert model_variant("additive_residual").residual == "additive"
    no_z = model_variant("no_extrinsics")
    assert not no_z.use_extrinsics and no_z.use_residual
    assert model_variant("no_residual_freeze").freeze_base and not model_variant("base").freeze_base
    assert not model_variant("no_residual_finetune").use_residual
    assert model_variant("oscar", freeze_base=False).freeze_base is False
    assert set(MODEL_VARIANTS) >= {"base", "oscar", "additive_residual", "no_extrinsics"}
    with pytest.raises(ValueError, match="unknown model variant 'osc'; valid: \\['additive"):
        model_variant("osc")


@pytest.mark.slow
def test_compiled_loss_matches_eager(make_model, random_states):
    """torch.compile of the loss gives the same losses and update (tens of seconds to compile)."""
    batch = batch_of(random_states, b=256)
    eager = DynamicsLearner(make_model("base", dtype=torch.float32), LearnerConfig(lr=1e-3))
    cfg = LearnerConfig(lr=1e-3, compile=True)
    comp = DynamicsLearner(make_model("base", dtype=torch.float32), cfg)
    for _ in range(2):
        a, b = eager.update(batch), comp.update(batch)
        assert a["loss"] == pytest.approx(b["loss"], rel=1e-5)
    for p, r in zip(eager.model.parameters(), comp.model.parameters(), strict=True):
        torch.testing.assert_close(p, r, rtol=1e-4, atol=1e-6)


def test_steps_per_batch_is_that_many_updates_with_statistics_counted_once(
    make_model, random_states
):
    """K steps per batch are K updates on it, each drawing its own subset; the normalization
    statistics count the batch once."""
    cfg = dict(lr=1e-3, normalize_joints=True, max_samples=48)
    batch = batch_of(random_states)
    multi = DynamicsLearner(
        make_model("base", dtype=torch.float32), LearnerConfig(**cfg, steps_per_batch=3)
    )
    single = DynamicsLearner(make_model("base", dtype=torch.float32), LearnerConfig(**cfg))
    first = multi.update(batch)
    outs = [single.update(batch) for _ in range(3)]
    assert first == outs[0]  # the first step's losses
    assert multi.updates == single.updates == 3
    assert multi.stats["tau"].count == 48 and single.stats["tau"].count == 3 * 48  # subsets
    # normalization aside (no statistics), the same three steps bit for bit
    a = DynamicsLearner(
        make_model("base", dtype=torch.float32),
        LearnerConfig(lr=1e-3, max_samples=48, steps_per_batch=3),
    )
    b = DynamicsLearner(
        make_model("base", dtype=torch.float32), LearnerConfig(lr=1e-3, max_samples=48)
    )
    a.update(batch)
    for _ in range(3):
        b.update(batch)
    for pa, pb in zip(a.model.parameters(), b.model.parameters(), strict=True):
        assert torch.equal(pa, pb)
    with pytest.raises(ValueError, match="steps_per_batch"):
        LearnerConfig(steps_per_batch=0).validate()


def test_cosine_decay_follows_its_closed_form_and_resumes(make_model, random_states):
    """lr_k = lr0 (r + (1 - r) (1 + cos(pi k / K)) / 2), then r lr0; the step uses it; the
    count is saved."""
    lr0, r, K = 2e-3, 0.05, 8
    cfg = LearnerConfig(lr=lr0, decay_updates=K, final_lr_fraction=r)
    learner = DynamicsLearner(make_model("base", dtype=torch.float32), cfg)
    batch = batch_of(random_states)
    used = []
    for k in range(K + 3):
        expected = lr0 * (r + (1 - r) * 0.5 * (1 + math.cos(math.pi * min(k, K) / K)))
        assert learner.learning_rate() == pytest.approx(expected, rel=1e-12)
        learner.update(batch)
        used.append(learner.optimizer.param_groups[0]["lr"])
    assert used[0] == pytest.approx(lr0) and used[K // 2] == pytest.approx(lr0 * (1 + r) / 2)
    assert used[-1] == pytest.approx(r * lr0)
    twin = DynamicsLearner(make_model("base", dtype=torch.float32), cfg)
    twin.load_state_dict(learner.state_dict())
    assert twin.learning_rate() == learner.learning_rate() == pytest.approx(r * lr0)
    constant = DynamicsLearner(make_model("base", dtype=torch.float32), LearnerConfig(lr=lr0))
    for _ in range(3):
        constant.update(batch)
    assert constant.learning_rate() == constant.optimizer.param_groups[0]["lr"] == lr0
    with pytest.raises(ValueError, match="final_lr_fraction"):
        LearnerConfig(final_lr_fraction=1.5).validate()


@pytest.mark.parametrize("variant", ["mult_free_z", "additive_z"])
def test_sharded_steps_are_the_same_steps_to_float_rounding(variant, make_model, random_states):
    """Shards' losses and gradients summed = the batch's (the means divide by the whole batch's
    valid count, masked samples included); the update is deterministic whichever thread ends
    first (two sharded learners agree bit for bit)."""
    cfg = dict(lr=1e-3, normalize_joints=True, max_samples=48)
    model = make_model(variant, dtype=torch.float32)
    hist = torch.randn(64, model.encoder.config.history_length, 28)
    mask = torch.rand(64, generator=torch.Generator().manual_seed(0)) > 0.3
    batch = {**batch_of(random_states), "history": hist, "mask": mask}
    learners = [
        DynamicsLearner(copy.deepcopy(model), LearnerConfig(**cfg, shards=s)) for s in (1, 3, 3)
    ]
    for _ in range(4):
        one, three, again = (learner.update(batch) for learner in learners)
        assert one.keys() == three.keys()
        assert 0.0 < one["valid"] < 1.0  # some samples masked, so the count matters
        for key in one:
            assert three[key] == pytest.approx(one[key], rel=2e-5, abs=1e-7), key
        assert three == again
    ref, sharded, twin = (list(learner.model.parameters()) for learner in learners)
    for a, b, c in zip(ref, sharded, twin, strict=True):
        # Adam normalizes each gradient entry: one near zero moves by up to lr (1e-3) either
        # way, so float32 rounding in the sums may show as up to ~1e-3 lr there
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
        assert torch.equal(b, c)
    with pytest.raises(ValueError, match="shards"):
        LearnerConfig(shards=0).validate()


def test_samples_recorded_under_inference_mode_train(make_model, random_states):
    """A rollout's samples are inference tensors; the learner copies what it trains on (with
    and without a subset), and the step equals one on ordinary tensors."""
    batch = batch_of(random_states)
    with torch.inference_mode():
        recorded = {k: v.clone() for k, v in batch.items()}
    for cap in (None, 48):
        a = DynamicsLearner(make_model("base", dtype=torch.float32), LearnerConfig(max_samples=cap))
        b = DynamicsLearner(make_model("base", dtype=torch.float32), LearnerConfig(max_samples=cap))
        assert a.update(recorded) == b.update(batch)
        for pa, pb in zip(a.model.parameters(), b.model.parameters(), strict=True):
            assert torch.equal(pa, pb)
