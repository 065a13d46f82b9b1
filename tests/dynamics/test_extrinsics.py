"""History window semantics, the encoder, and the dz/dq = 0 assumption."""

import numpy as np
import pytest
import torch

from oscar.dynamics.extrinsics import ExtrinsicsConfig, ExtrinsicsEncoder, HistoryBuffer
from oscar.dynamics.learner import DynamicsLearner, LearnerConfig

TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def step(t: int, n_envs: int):
    """A recognisable step: q = t + env/10, qd = -q, tau = 10 t per env."""
    env = torch.arange(n_envs, dtype=torch.float64)[:, None]
    q = (t + env / 10).expand(n_envs, 7).clone()
    return q, -q, torch.full((n_envs, 7), 10.0 * t, dtype=torch.float64) + env


def test_window_is_the_last_steps_oldest_first():
    buf = HistoryBuffer(3, length=4, torque_limit=TAU_MAX, dtype=torch.float64)
    assert torch.equal(buf.window, torch.zeros(3, 4, 28, dtype=torch.float64))
    for t in range(6):
        buf.push(*step(t, 3))
    w = buf.window  # steps 2, 3, 4, 5
    for k, t in enumerate(range(2, 6)):
        q, qd, tau = step(t, 3)
        expected = torch.cat((q.cos(), q.sin(), qd, tau / torch.from_numpy(TAU_MAX)), -1)
        assert torch.equal(w[:, k], expected)
    # after two pushes the window is zero-padded at the old end
    fresh = HistoryBuffer(1, length=4, torque_limit=TAU_MAX, dtype=torch.float64)
    fresh.push(*step(0, 1))
    fresh.push(*step(1, 1))
    assert torch.equal(fresh.window[:, :2], torch.zeros(1, 2, 28, dtype=torch.float64))
    assert torch.equal(fresh.window[0, 3, :7], step(1, 1)[0][0].cos())


def test_reset_clears_only_those_envs():
    buf = HistoryBuffer(4, length=3, torque_limit=TAU_MAX, dtype=torch.float64)
    for t in range(5):
        buf.push(*step(t, 4))
    before = buf.window.clone()
    buf.reset(torch.tensor([1, 3]))
    after = buf.window.clone()
    assert torch.equal(after[[1, 3]], torch.zeros(2, 3, 28, dtype=torch.float64))
    assert torch.equal(after[[0, 2]], before[[0, 2]])
    buf.push(*step(5, 4))  # the reset envs start filling again from the newest end
    w = buf.window
    assert torch.equal(w[[1, 3], :2], torch.zeros(2, 2, 28, dtype=torch.float64))
    assert torch.equal(w[[1, 3], 2, 14:21], step(5, 4)[1][[1, 3]])
    assert torch.equal(w[[0, 2], :2], before[[0, 2], 1:])
    with pytest.raises(IndexError, match="env ids"):
        buf.reset([4])


def test_normalization_is_not_in_place_and_reads_are_idempotent():
    buf = HistoryBuffer(2, length=3, torque_limit=TAU_MAX, dtype=torch.float64)
    q, qd, tau = step(1, 2)
    tau_copy = tau.clone()
    buf.push(q, qd, tau)
    assert torch.equal(tau, tau_copy)  # the caller's torque is untouched
    enc = ExtrinsicsEncoder(7, ExtrinsicsConfig(history_length=3, hidden=(16,))).double()
    first = enc(buf.window)
    for _ in range(3):  # the original's bug divided by tau_max again on every mini-epoch
        assert torch.equal(enc(buf.window), first)
    assert torch.allclose(buf.window[:, -1, 21:], tau / torch.from_numpy(TAU_MAX))


def test_encoder_shape_and_errors():
    enc = ExtrinsicsEncoder(7)
    sizes = [m.weight.shape for m in enc.net if isinstance(m, torch.nn.Linear)]
    assert sizes == [(512, 700), (256, 512), (128, 256), (8, 128)]  # the original's encoder
    assert enc(torch.zeros(5, 25, 28)).shape == (5, 8)
    with pytest.raises(ValueError, match=r"\(B, 25, 28\)"):
        enc(torch.zeros(5, 24, 28))
    with pytest.raises(ValueError, match="torque_limit"):
        HistoryBuffer(2, torque_limit=[1.0, 2.0])


def test_latent_has_no_q_derivative_and_still_learns(make_model, random_states, latent_for):
    """The model's q-derivatives treat z as a constant input; the encoder still gets
    parameter gradients through the residual."""
    model = make_model("mult_free_z")
    q, qd, qdd, tau = random_states(8)
    hist, z = latent_for(model, 8)
    q_ = q.clone().requires_grad_()
    V = model.energies(q_, z)[1]
    (g_ref,) = torch.autograd.grad(V.sum(), q_)
    assert torch.allclose(model.gravity(q, z), g_ref, rtol=1e-10, atol=1e-12)
    # changing z changes the dynamics (z reaches the residual)
    assert not torch.allclose(model.gravity(q, z + 1.0), g_ref)
    learner = DynamicsLearner(model, LearnerConfig(lr=1e-3, velocity_limit=None))
    enc_before = [p.detach().clone() for p in model.encoder.parameters()]
    learner.update({"q": q, "qd": qd, "qdd": qdd, "tau": tau, "history": hist})
    changed = [
        not torch.equal(a, b) for a, b in zip(enc_before, model.encoder.parameters(), strict=True)
    ]
    assert all(changed)


def test_a_window_length_mismatch_is_an_error_at_construction(make_model):
    from oscar.dynamics.conditioned import ConditionedDynamics

    model = make_model("mult_free_z")  # its encoder reads 5-step windows
    with pytest.raises(
        ValueError, match="windows of 25 steps, but the dynamics model's .* reads 5"
    ):
        ConditionedDynamics(model, history_length=25)
    ConditionedDynamics(model, history_length=5)
    ConditionedDynamics(make_model("base"), history_length=25)  # no encoder reads no window
