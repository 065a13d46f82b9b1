"""Every derivative of the dynamics model against autograd on the plain network, in float64.

The oracle differentiates `DynamicsModel.energies` (H and V by ordinary torch ops, no hand
derivatives) with torch.autograd; the model's own methods use hand-written tangents and
cotangents ("tangent"), full Lagrangian Jacobians ("lagrangian") or torch.func ("autograd").
"""

import pytest
import torch

from oscar.dynamics.delan import embed
from oscar.dynamics.model import DERIVATIVE_METHODS, DynamicsModel, DynamicsModelConfig
from oscar.dynamics.twolink import TwoLinkArm

TOL = 1e-8
B = 6


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach(), b.detach()
    return float(torch.linalg.vector_norm(a - b) / torch.linalg.vector_norm(b))


def oracle(model: DynamicsModel, q, qd, z):
    """dH/dq (B, k, n, n), Hdot, c, g from autograd on the plain H(q), V(q)."""
    dH = torch.autograd.functional.jacobian(lambda x: model.energies(x, z)[0].sum(0), q)
    dH = dH.permute(2, 3, 0, 1)  # (B, k, i, j) = dH_ij / dq_k
    g = torch.autograd.functional.jacobian(lambda x: model.energies(x, z)[1].sum(0), q)
    Hdot = torch.einsum("bkij,bk->bij", dH, qd)
    c = Hdot @ qd.unsqueeze(-1)
    c = c.squeeze(-1) - 0.5 * torch.einsum("bi,bkij,bj->bk", qd, dH, qd)
    return dH, Hdot, c, g


@pytest.mark.parametrize("method", DERIVATIVE_METHODS)
@pytest.mark.parametrize(
    "variant", ["base", "mult_free", "mult_free_z", "mult_psd_z", "additive_z"]
)
def test_terms_match_autograd(variant, method, make_model, random_states, latent_for):
    model = make_model(variant)
    model.derivatives = method
    q, qd, _, _ = random_states(B)
    _, z = latent_for(model, B)
    dH, _, c, g = oracle(model, q, qd, z)
    H_ref = model.energies(q, z)[0]
    terms = model.dynamics(q, qd, z)
    assert rel(terms.H, H_ref) < TOL
    assert rel(terms.c, c) < TOL
    assert rel(terms.g, g) < TOL
    assert rel(model.coriolis(q, qd, z), c) < TOL
    assert rel(model.gravity(q, z), g) < TOL
    assert rel(model.mass_matrix(q, z), H_ref) < TOL
    assert model.last_fallback_fraction == 0.0  # the checks above ran on the unmodified product


@pytest.mark.parametrize("variant", ["base", "mult_free_z", "mult_psd_z", "additive_z"])
def test_mass_matrix_jacobian_and_time_derivative(variant, make_model, random_states, latent_for):
    model = make_model(variant)
    q, qd, _, _ = random_states(B)
    _, z = latent_for(model, B)
    dH, Hdot, _, _ = oracle(model, q, qd, z)
    dH_model = model.mass_matrix_jacobian(q, z)
    assert rel(dH_model, dH) < TOL
    assert rel(torch.einsum("bkij,bk->bij", dH_model, qd), Hdot) < TOL
    # the hand-written tangent along qd is the same time derivative
    p = model._primal(*model._inputs(q, z=z)[:1], z, qd.unsqueeze(1))
    assert rel(p.H_t[:, 0], Hdot) < TOL


@pytest.mark.parametrize("activation", ["relu", "tanh"])
@pytest.mark.parametrize("method", ["tangent", "lagrangian"])
def test_other_activations(activation, method, make_model, random_states):
    model = make_model("mult_free", activation=activation)
    model.derivatives = method
    q, qd, _, _ = random_states(B)
    _, _, c, g = oracle(model, q, qd, None)
    terms = model.dynamics(q, qd)
    assert rel(terms.c, c) < TOL and rel(terms.g, g) < TOL


@pytest.mark.parametrize("variant", ["mult_free_z", "mult_psd_z"])
def test_residual_chain_rule_eq6(variant, make_model, random_states, latent_for):
    """dH/dq = dH_b/dq (.) F + H_b (.) dF/dq and g = g_b f_V + V_b df_V/dq, each piece by
    autograd on its own network, against the model's assembled derivatives."""
    model = make_model(variant)
    q, _, _, _ = random_states(B)
    _, z = latent_for(model, B)
    base, res = model.base, model.residual

    def base_parts(x_q):
        return base.plain(embed(x_q))

    def res_parts(x_q):
        lv, _, V_b = base_parts(x_q)
        return res.plain(res.inputs(embed(x_q), z, lv, V_b))

    def jac(f):
        return torch.autograd.functional.jacobian(lambda x: f(x).sum(0), q).movedim(-2, 0)

    _, H_b, V_b = base_parts(q)
    F, fV = res_parts(q)
    dH_b = jac(lambda x: base_parts(x)[1]).movedim(-1, 1)  # (B, k, n, n)
    dF = jac(lambda x: res_parts(x)[0]).movedim(-1, 1)
    g_b = jac(lambda x: base_parts(x)[2])
    dfV = jac(lambda x: res_parts(x)[1])
    expected = dH_b * F.unsqueeze(1) + H_b.unsqueeze(1) * dF
    assert rel(model.mass_matrix_jacobian(q, z), expected) < TOL
    assert rel(model.gravity(q, z), g_b * fV[:, None] + V_b[:, None] * dfV) < TOL
    assert rel(model.mass_matrix(q, z), H_b * F) < TOL


@pytest.mark.parametrize("variant", ["base", "mult_free_z", "mult_psd_z", "additive_z"])
def test_parameter_gradients_match_autograd(variant, make_model, random_states, latent_for):
    """A loss built from every prediction has the same parameter gradients through the
    hand-written derivatives as through torch.func (second-order terms included)."""
    model = make_model(variant)
    q, qd, qdd, tau = random_states(B)
    hist, _ = latent_for(model, B)
    grads = {}
    for method in DERIVATIVE_METHODS:
        model.derivatives = method
        model.zero_grad()
        z = model.encode(hist) if hist is not None else None
        p = model.predict(q, qd, qdd, tau, z)
        loss = (p.tau**2).sum() + (p.qdd**2).sum() + (p.power**2).sum()
        loss.backward()
        grads[method] = torch.cat([p.grad.flatten() for p in model.parameters()])
    assert rel(grads["tangent"], grads["autograd"]) < TOL
    assert rel(grads["lagrangian"], grads["autograd"]) < TOL


@pytest.mark.parametrize("variant", ["base", "mult_psd_z"])
def test_forward_inverts_inverse_and_energy_rate(variant, make_model, random_states, latent_for):
    model = make_model(variant)
    q, qd, qdd, _ = random_states(B)
    _, z = latent_for(model, B)
    tau = model.inverse(q, qd, qdd, z)
    assert rel(model(q, qd, tau, z), qdd) < TOL
    # dE/dt with E = 1/2 qd^T H(q) qd + V(q), by autograd along (qd, qdd)
    q_, qd_ = q.clone().requires_grad_(), qd.clone().requires_grad_()
    H, V = model.energies(q_, z)
    E = 0.5 * torch.einsum("bi,bij,bj->b", qd_, H, qd_) + V
    dE_dq, dE_dqd = torch.autograd.grad(E.sum(), (q_, qd_))
    rate = (dE_dq * qd).sum(-1) + (dE_dqd * qdd).sum(-1)
    assert rel(model.energy_rate(q, qd, qdd, z), rate) < TOL
    assert rel(model.energy_rate(q, qd, qdd, z), (qd * tau).sum(-1)) < TOL  # dE/dt = qd^T tau


def test_two_link_closed_form_is_lagrangian():
    """The ground truth itself: its c and g follow from its H and potential by autograd."""
    arm = TwoLinkArm(m1=1.3, m2=0.7, l1=0.9, lc1=0.4, lc2=0.35, I1=0.1, I2=0.05)
    g = torch.Generator().manual_seed(0)
    q, qd = torch.randn(5, 2, generator=g, dtype=torch.float64), torch.randn(5, 2, generator=g)
    qd = qd.double()
    dH = torch.autograd.functional.jacobian(lambda x: arm.mass_matrix(x).sum(0), q)
    dH = dH.permute(2, 3, 0, 1)
    c = torch.einsum("bkij,bk,bj->bi", dH, qd, qd) - 0.5 * torch.einsum(
        "bi,bkij,bj->bk", qd, dH, qd
    )
    assert rel(arm.coriolis(q, qd), c) < 1e-12

    def potential(x):
        s1, s12 = torch.sin(x[:, 0]), torch.sin(x[:, 0] + x[:, 1])
        return arm.G * ((arm.m1 * arm.lc1 + arm.m2 * arm.l1) * s1 + arm.m2 * arm.lc2 * s12)

    grav = torch.autograd.functional.jacobian(lambda x: potential(x).sum(0), q)
    assert rel(arm.gravity(q), grav) < 1e-12


def test_inputs_are_validated(make_model, random_states):
    model = make_model("mult_free_z")
    q, qd, _, _ = random_states(3)
    with pytest.raises(ValueError, match="latent z"):
        model.gravity(q)
    with pytest.raises(ValueError, match="q must have shape"):
        model.gravity(q[:, :6], torch.zeros(3, 8))
    with pytest.raises(ValueError, match="qd must have shape"):
        model.coriolis(q, qd[:2], torch.zeros(3, 8))
    with pytest.raises(ValueError, match="use_residual"):
        DynamicsModel(DynamicsModelConfig(use_extrinsics=True))
    with pytest.raises(ValueError, match="valid: \\['tangent'"):
        DynamicsModel(DynamicsModelConfig(derivatives="jacfwd"))
    with pytest.raises(ValueError, match="valid: \\['multiplicative'"):
        DynamicsModel(DynamicsModelConfig(use_residual=True, residual="hadamard"))


def test_float32_inputs_and_no_grad(make_model, random_states):
    model = make_model("base", dtype=torch.float32)
    q, qd, _, _ = random_states(4, dtype=torch.float64)
    with torch.no_grad():
        terms = model.dynamics(q, qd)
    assert terms.H.dtype == torch.float32 and not terms.H.requires_grad
    ref = make_model("base").dynamics(q, qd)  # same seed, float64
    assert rel(terms.g.double(), ref.g) < 1e-5
