"""The dynamics sample: its flat layout (the earlier one, which old checkpoints' rollouts were
recorded in, a prefix of it), the round trip, errors that name both sides, and the learner
taking it as a batch and leaving out the samples a constraint acted in."""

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
    joint_limit, contact = torch.arange(b) % 2 == 0, torch.arange(b) % 4 == 1
    return DynamicsSample(q, qd, qdd, tau, valid, history, joint_limit, contact)


@pytest.mark.parametrize(("T", "n"), [(DEFAULT_HISTORY_LENGTH, 7), (3, 2)])
def test_flat_layout_is_q_qd_qdd_tau_valid_history_then_the_flags(T, n):
    s = distinct_sample(5, T, n)
    flat = s.to_flat()
    flags = (s.valid, s.joint_limit, s.arm_world_contact)
    valid, joint_limit, contact = (f.float()[:, None] for f in flags)
    oracle = torch.cat(
        (s.q, s.qd, s.qdd, s.tau, valid, s.history.flatten(1), joint_limit, contact), -1
    )
    assert torch.equal(flat, oracle)
    assert flat.shape == (5, DynamicsSample.width(T, n)) == (5, 4 * n + 1 + 4 * n * T + 2)
    back = DynamicsSample.from_flat(flat, T, n)
    for name in FLAT_LAYOUT:
        assert torch.equal(getattr(back, name), getattr(s, name)), name
    assert back.valid.dtype == back.joint_limit.dtype == back.arm_world_contact.dtype == torch.bool
    assert back.q.data_ptr() == flat.data_ptr()  # views, not copies
    assert torch.equal(back.clean, s.valid & ~s.joint_limit & ~s.arm_world_contact)


def test_rows_of_the_earlier_layout_are_padded_with_unflagged_columns():
    """Before the flags, a row was [q | qd | qdd | tau | valid | history]: an old checkpoint's
    rows read as samples with no flag set; any other width is refused, naming the valid ones."""
    T, n = 3, 2
    s = distinct_sample(4, T, n)
    old = torch.cat((s.q, s.qd, s.qdd, s.tau, s.valid.float()[:, None], s.history.flatten(1)), -1)
    assert old.shape[-1] == 4 * n + 1 + 4 * n * T == DynamicsSample.width(T, n, fields=6)
    with pytest.raises(ValueError, match="earlier layout: read them with pad_flat"):
        DynamicsSample.from_flat(old, T, n)
    back = DynamicsSample.from_flat(DynamicsSample.pad_flat(old, T, n), T, n)
    for name in ("q", "qd", "qdd", "tau", "valid", "history"):
        assert torch.equal(getattr(back, name), getattr(s, name)), name
    assert not back.joint_limit.any() and not back.arm_world_contact.any()
    current = s.to_flat()
    assert DynamicsSample.pad_flat(current, T, n) is current
    with pytest.raises(ValueError, match=r"have 35 columns \(or \[33, 34\] in an earlier layout\)"):
        DynamicsSample.pad_flat(old[:, :-1], T, n)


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


def test_the_learner_leaves_out_samples_with_a_constraint_flag(make_model, random_states):
    """With `mask_constrained` (the default) a sample flagged with a joint limit or an arm-world
    contact weighs nothing: the losses are those of the batch without it; without the mask
    they are those of the batch with it, unflagged."""
    model = make_model("mult_free_z", dtype=torch.float32)
    T = model.encoder.config.history_length
    q, qd, qdd, tau = random_states(32, dtype=torch.float32)
    hist = torch.randn(32, T, 28, generator=torch.Generator().manual_seed(3))
    valid = torch.arange(32) % 4 != 0
    limit, contact = torch.arange(32) % 5 == 1, torch.arange(32) % 7 == 2
    flagged = DynamicsSample(q, qd, qdd, tau, valid, hist, limit, contact)
    keep = flagged.clean
    assert (valid & ~keep).any()  # some valid samples are flagged
    masked = DynamicsLearner(model, LearnerConfig()).losses(flagged)
    dropped = DynamicsLearner(model, LearnerConfig()).losses(
        DynamicsSample(q[keep], qd[keep], qdd[keep], tau[keep], valid[keep], hist[keep])
    )
    for key in ("loss", "inverse", "forward", "power"):
        torch.testing.assert_close(masked[key], dropped[key], msg=key)
    assert float(masked["valid"]) == pytest.approx(float(keep.float().mean()))
    unmasked = DynamicsLearner(model, LearnerConfig(mask_constrained=False)).losses(flagged)
    plain = DynamicsLearner(model, LearnerConfig()).losses(
        DynamicsSample(q, qd, qdd, tau, valid, hist)
    )
    for key in unmasked:
        assert torch.equal(unmasked[key], plain[key]), key
