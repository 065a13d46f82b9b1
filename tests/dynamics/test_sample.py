"""The dynamics sample: its flat layout (the one old checkpoints' rollouts were recorded in),
the round trip, errors that name both sides, and the learner taking it as a batch."""

import pytest
import torch

from oscar.dynamics.extrinsics import DEFAULT_HISTORY_LENGTH
from oscar.dynamics.learner import DynamicsLearner, LearnerConfig
from oscar.dynamics.sample import FLAT_LAYOUT, DynamicsSample


def distinct_sample(b: int, T: int, n: int) -> DynamicsSample:
    """Every float entry distinct, so that a misplaced column cannot go unnoticed."""
    values = torch.arange(b * (4 * n + 4 * n * T), dtype=torch.float32).reshape(b, -1) + 0.25
    q, qd, qdd, tau = values[:, : 4 * n].split(n, dim=-1)
    history = values[:, 4 * n :].reshape(b, T, 4 * n)
    valid = torch.arange(b) % 3 != 0
    return DynamicsSample(q, qd, qdd, tau, valid, history)


@pytest.mark.parametrize(("T", "n"), [(DEFAULT_HISTORY_LENGTH, 7), (3, 2)])
def test_flat_layout_is_q_qd_qdd_tau_valid_history(T, n):
    s = distinct_sample(5, T, n)
    flat = s.to_flat()
    oracle = torch.cat(
        (s.q, s.qd, s.qdd, s.tau, s.valid.float()[:, None], s.history.flatten(1)), -1
    )
    assert torch.equal(flat, oracle)
    assert flat.shape == (5, DynamicsSample.width(T, n)) == (5, 4 * n + 1 + 4 * n * T)
    back = DynamicsSample.from_flat(flat, T, n)
    for name in FLAT_LAYOUT:
        assert torch.equal(getattr(back, name), getattr(s, name)), name
    assert back.valid.dtype == torch.bool
    assert back.q.data_ptr() == flat.data_ptr()  # views, not copies


def test_zeros_indexing_and_errors():
    z = DynamicsSample.zeros(4, 6, 7)
    assert len(z) == 4 and not z.valid.any() and z.history.shape == (4, 6, 28)
    assert torch.equal(z.to_flat(), torch.zeros(4, DynamicsSample.width(6, 7)))
    s = distinct_sample(6, 2, 3)
    part = s[torch.tensor([4, 1])]
    assert torch.equal(part.tau, s.tau[[4, 1]]) and torch.equal(part.history, s.history[[4, 1]])
    assert len(s[2]) == 1
    with pytest.raises(ValueError, match="history_length 3 and 3 joints"):
        DynamicsSample.from_flat(s.to_flat(), 3, 3)
    s.qd = s.qd[:, :2]
    with pytest.raises(ValueError, match=r"qd must have shape \(6, 3\)"):
        s.to_flat()


def test_the_learner_takes_a_sample_as_its_mapping(make_model, random_states):
    model = make_model("mult_free_z", dtype=torch.float32)
    T = model.encoder.config.history_length
    q, qd, qdd, tau = random_states(32, dtype=torch.float32)
    hist = torch.randn(32, T, 28, generator=torch.Generator().manual_seed(3))
    valid = torch.arange(32) % 4 != 0
    sample = DynamicsSample(q, qd, qdd, tau, valid, hist)
    learner = DynamicsLearner(model, LearnerConfig())
    a = learner.losses(sample)
    b = learner.losses({"q": q, "qd": qd, "qdd": qdd, "tau": tau, "mask": valid, "history": hist})
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert float(a["valid"]) == pytest.approx(24 / 32)
