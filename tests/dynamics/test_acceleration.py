"""The EMA finite-difference acceleration estimate against closed-form signals."""

import math

import pytest
import torch

from oscar.dynamics.acceleration import AccelerationEstimator

DT = 0.02


def sinusoid(t: torch.Tensor, amp: torch.Tensor, omega: torch.Tensor, phase: torch.Tensor):
    """qd(t) = A sin(w t + phi) per env and joint: (T, N, n)."""
    return amp * torch.sin(omega * t[:, None, None] + phase)


def test_matches_the_closed_form_filter_of_a_sinusoid():
    g = torch.Generator().manual_seed(0)
    n_envs, n = 3, 7
    amp = torch.rand(n_envs, n, generator=g, dtype=torch.float64) + 0.5
    omega = 2 * math.pi * (0.2 + 2.0 * torch.rand(n_envs, n, generator=g, dtype=torch.float64))
    phase = torch.rand(n_envs, n, generator=g, dtype=torch.float64) * 6.0
    alpha, steps = 0.5, 200
    t = torch.arange(steps + 1, dtype=torch.float64) * DT
    qd = sinusoid(t, amp, omega, phase)
    est = AccelerationEstimator(n_envs, n, dt=DT, smoothing=alpha)
    est.reset(None, qd[0])
    out = torch.stack([est.update(qd[k]) for k in range(1, steps + 1)])
    # closed form: the interval means a_k = A (sin(w t_k + phi) - sin(w t_{k-1} + phi)) / dt and
    # the filter seeded with a_1: y_k = (1 - alpha)^(k-1) a_1 + sum_j alpha (1 - alpha)^j a_{k-j}
    a = amp * 2 * torch.cos(omega * (t[1:, None, None] - DT / 2) + phase)
    a = a * torch.sin(omega * DT / 2) / DT
    for k in (1, 2, 5, 50, steps):
        y = (1 - alpha) ** (k - 1) * a[0]
        for j in range(k - 1):
            y = y + alpha * (1 - alpha) ** j * a[k - 1 - j]
        torch.testing.assert_close(out[k - 1], y, rtol=1e-11, atol=1e-11)
    # steady state against the true qdd = A w cos(w t + phi): the EMA of the interval mean is
    # the phasor A w e^{i(w t + phi)} times the interval mean's sinc(w dt / 2) e^{-i w dt / 2}
    # and the filter's alpha / (1 - (1 - alpha) e^{-i w dt})
    x = omega * DT
    sinc = torch.sin(x / 2) / (x / 2)
    z = torch.exp(torch.complex(torch.zeros_like(x), -x))
    gain = (
        sinc * torch.exp(torch.complex(torch.zeros_like(x), -x / 2)) * alpha / (1 - (1 - alpha) * z)
    )
    phasor = amp * omega * torch.exp(torch.complex(torch.zeros_like(x), omega * t[-1] + phase))
    torch.testing.assert_close(out[-1], (gain * phasor).real, rtol=1e-9, atol=1e-9)
    true = amp * omega * torch.cos(omega * t[-1] + phase)
    assert (out[-1] - true).abs().max() > 1e-3  # the filter lags: it is not the true qdd


def test_constant_acceleration_is_exact_from_the_first_step():
    est = AccelerationEstimator(2, 7, dt=DT, smoothing=0.5)
    acc = torch.linspace(-3, 3, 14, dtype=torch.float64).view(2, 7)
    est.reset(None, torch.zeros(2, 7, dtype=torch.float64))
    for k in range(1, 6):
        torch.testing.assert_close(est.update(acc * k * DT), acc, rtol=1e-12, atol=1e-12)


def test_reset_restarts_only_those_envs():
    est = AccelerationEstimator(3, 2, dt=DT, smoothing=0.5)
    ramp = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    for k in range(4):
        est.update(ramp.expand(3, 2) * k * DT)  # envs start without a reference: no estimate
    assert (est.steps == 3).all()
    torch.testing.assert_close(est.estimate, ramp.expand(3, 2))
    # env 1 is reset to rest: its next difference is taken from there, the others go on
    est.reset([1], torch.zeros(1, 2, dtype=torch.float64))
    assert est.steps.tolist() == [3, 0, 3]
    qd = ramp.expand(3, 2) * 4 * DT
    out = est.update(qd.clone())
    torch.testing.assert_close(out[[0, 2]], ramp.expand(2, 2))
    torch.testing.assert_close(out[1], qd[1] / DT)  # (qd - 0) / dt, seeding the filter
    # reset without a reference: the next update only records qd (estimate 0, not valid)
    est.reset([0])
    out = est.update(qd * 2)
    assert torch.equal(out[0], torch.zeros(2, dtype=torch.float64)) and est.steps[0] == 0
    with pytest.raises(ValueError, match="smoothing"):
        AccelerationEstimator(1, smoothing=0.0)
