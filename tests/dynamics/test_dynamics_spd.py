"""H stays symmetric positive definite with every residual; the residual factors stay bounded."""

import math

import pytest
import torch

from oscar.dynamics.delan import embed

N = 256


def correlated_base(model) -> None:
    """Make the base strongly correlated: L's first column 3 everywhere, so H_b ~ 9 1 1^T + D
    has joint correlations around 0.99 (like Panda joints 1 and 3 near q2 = 0)."""
    base = model.base
    n = base.n
    with torch.no_grad():
        base.mlp.out.weight.mul_(0.01)
        rows = torch.tril_indices(n, n, offset=-1)
        for k in range(rows.shape[1]):
            if rows[1, k] == 0:
                base.mlp.out.bias[n + k] = 3.0


def saturate_residual(model, diag: float, off: float) -> None:
    """Drive the residual heads to fixed raw outputs (tanh saturates at +-1 for |o| >> 1)."""
    res = model.residual
    n = res.n
    with torch.no_grad():
        res.mlp.out.weight.zero_()
        res.mlp.out.bias.zero_()
        if res.form == "free":
            res.mlp.out.bias[:n] = diag
            res.mlp.out.bias[n:-1] = off


def min_eig(H: torch.Tensor) -> torch.Tensor:
    return torch.linalg.eigvalsh(0.5 * (H + H.mT)).min(-1).values


@pytest.mark.parametrize("variant", ["base", "mult_free_z", "mult_psd_z", "additive_z"])
def test_H_is_spd_for_wild_residuals(variant, make_model, random_states, latent_for):
    model = make_model(variant, residual_gain=5.0)  # residual outputs spread over their range
    q, _, _, _ = random_states(N)
    _, z = latent_for(model, N)
    H = model.mass_matrix(q, z)
    assert torch.equal(H, H.mT)
    eps = model.base.config.diagonal_epsilon
    assert (min_eig(H) >= 0.5 * eps * (1 - 1e-9)).all()


def test_free_factor_can_break_spd_and_the_fallback_restores_it(make_model, random_states):
    model = make_model("mult_free")
    correlated_base(model)
    saturate_residual(model, diag=-30.0, off=30.0)  # F_ii = e^-eps, F_ij = e^eps
    q, _, _, _ = random_states(N)
    lv, H_b, V_b = model.base.plain(embed(q))
    F, _ = model.residual.plain(model.residual.inputs(embed(q), None, lv, V_b))
    eps = model.residual.config.magnitude
    assert torch.allclose(
        F.diagonal(dim1=-2, dim2=-1), torch.full((N, 7), math.exp(-eps), dtype=F.dtype)
    )
    raw = H_b * F
    assert (min_eig(raw) < 0).float().mean() > 0.5  # the plain Hadamard product is indefinite
    H = model.mass_matrix(q)
    assert model.last_fallback_fraction > 0.5
    assert (min_eig(H) >= 0.5 * model.base.config.diagonal_epsilon * (1 - 1e-9)).all()
    dropped = min_eig(raw) < 0.5 * model.base.config.diagonal_epsilon
    assert torch.equal(H[dropped], H_b[dropped])  # fallback: the base's H
    assert torch.equal(H[~dropped], raw[~dropped])
    # the derivatives are those of the function actually used, the same by every method
    qd = torch.randn(N, 7, dtype=q.dtype)
    terms = {}
    for method in ("tangent", "lagrangian", "autograd"):
        model.derivatives = method
        terms[method] = model.dynamics(q, qd)
    for method in ("tangent", "lagrangian"):
        for a, b in zip(terms[method], terms["autograd"], strict=True):
            assert torch.allclose(a, b, rtol=1e-9, atol=1e-9)


def test_psd_factor_keeps_spd_by_construction(make_model, random_states, latent_for):
    model = make_model("mult_psd_z", residual_gain=5.0)
    correlated_base(model)
    q, _, _, _ = random_states(N)
    _, z = latent_for(model, N)
    lv, H_b, V_b = model.base.plain(embed(q))
    F, _ = model.residual.plain(model.residual.inputs(embed(q), z, lv, V_b))
    assert (min_eig(F) > -1e-12).all()  # F is a Gram matrix
    H = model.mass_matrix(q, z)
    assert not model.residual.needs_check
    # Schur: lambda_min(H_b (.) F) >= lambda_min(H_b) min_i F_ii
    bound = min_eig(H_b) * F.diagonal(dim1=-2, dim2=-1).min(-1).values
    assert (min_eig(H) >= bound * (1 - 1e-9)).all()


def test_additive_term_is_psd(make_model, random_states, latent_for):
    model = make_model("additive_z", residual_gain=5.0)
    q, _, _, _ = random_states(N)
    _, z = latent_for(model, N)
    H_b = model.base.plain(embed(q))[1]
    extra = model.mass_matrix(q, z) - H_b
    assert extra.abs().max() > 1e-3  # the residual does something
    assert (min_eig(extra) > -1e-10).all()


@pytest.mark.parametrize("variant", ["mult_free_z", "mult_psd_z"])
@pytest.mark.parametrize("gain", [5.0, 50.0])
def test_factors_stay_in_bounds(variant, gain, make_model, random_states, latent_for):
    model = make_model(variant, residual_gain=gain)
    q, _, _, _ = random_states(N)
    _, z = latent_for(model, N)
    lv, _, V_b = model.base.plain(embed(q))
    F, fV = model.residual.plain(model.residual.inputs(embed(q), z, lv, V_b))
    eps = model.residual.config.magnitude
    lo, hi = math.exp(-eps) * (1 - 1e-12), math.exp(eps) * (1 + 1e-12)
    assert ((F >= lo) & (F <= hi)).all() and ((fV >= lo) & (fV <= hi)).all()
    assert torch.equal(F, F.mT)
    if gain == 50.0:  # saturated: the factors reach (close to) the ends of the range
        assert F.min() < math.exp(-0.4 * eps) and F.max() > math.exp(0.4 * eps)
        assert fV.log().abs().max() > 0.9 * eps
