"""Task-specific residual on top of the DeLaN base (paper eqs. 5-6).

The residual is a second `LagrangianMLP` over r = [cos q, sin q, z, l_base, V_base], with z the
extrinsics latent (dz/dq = 0) and l_base, V_base the base's L entries (diagonal post-activation)
and potential. Derivatives with respect to q follow the chain rule through every input: the
tangent of r is [dx, 0, dl_base, dV_base], and cotangents on r flow back into the base.

Kinds (`DynamicsModelConfig.residual`):

- "multiplicative" (the paper's): H = H_base (elementwise) F, V = V_base f_V, with every factor
  in [e^-eps, e^eps] (eps = `magnitude`, 0.1). Chain rule (eq. 6):
  dH/dq = dH_base/dq (elementwise) F + H_base (elementwise) dF/dq,
  dV/dq = g_base f_V + V_base df_V/dq.
  Two forms of the symmetric factor F (`factor`):

  * "free" (paper / original): each of the n(n+1)/2 entries F_ij = F_ji = exp(eps tanh(o_ij)).
    F is generally indefinite, and H_base (elementwise) F is then NOT guaranteed SPD: for a base
    with strongly correlated joints (|H_ij| close to sqrt(H_ii H_jj), e.g. Panda joints 1 and 3
    near q2 = 0) a factor above 1 on H_ij and below 1 on the diagonal makes a 2x2 minor negative.
    The model therefore checks every H with a batched Cholesky of H - eps_b/2 I (eps_b the
    base's diagonal epsilon) and, for a sample where it fails, drops the residual's matrix
    factor (F = 1, so H = H_base, whose lambda_min >= eps_b); f_V is kept. Every H the model
    returns thus has lambda_min >= eps_b/2; the derivatives are those of the function actually
    used (exact on both sides of the switch, which is a measure-zero set).
    `DynamicsModel.last_fallback_fraction` reports how often it happens (on the Panda payload
    benchmark: 0.03-0.25 % of held-out samples, so the check is not hypothetical).
  * "psd": F = P P^T with rows p_i = exp(a_i) u_i / |u_i|, u_i = (1, beta_i), so F is a Gram
    matrix, PSD with positive diagonal, and H_base (elementwise) F is SPD for every base and every
    input by the Schur product theorem, with lambda_min(H) >= lambda_min(H_base) min_i F_ii.
    Bounds: a_i = (eps/4) tanh(.) and |beta_i| <= b = sqrt(tanh(eps/4)) give
    F_ii = e^(2 a_i) in [e^-eps/2, e^eps/2] and F_ij = e^(a_i + a_j) cos(angle) in
    [e^-eps, e^eps/2]. The price: a PSD F has
    |F_ij| <= sqrt(F_ii F_jj), so this form can scale rows/columns of H but only shrink its
    correlations, and at F = 1 the shrinkage is second order (only the n scalings move first).

- "additive" (ablation): H = H_base + L_r L_r^T, V = V_base + V_r, with L_r lower-triangular
  (unconstrained diagonal) so the added term is PSD and H stays SPD for every input. It can only
  add inertia (as a payload does: it adds J_p^T M_p J_p).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from oscar.dynamics.delan import (
    ACTIVATIONS,
    Activation,
    BasePass,
    LagrangianMLP,
    check_choice,
    symmetric_scatter,
    tril_scatter,
)

ResidualKind = Literal["multiplicative", "additive"]
RESIDUAL_KINDS = ("multiplicative", "additive")
FactorForm = Literal["free", "psd"]
FACTOR_FORMS = ("free", "psd")


@dataclass
class ResidualConfig:
    """The residual network (defaults: the original's `delan_residual.yaml` except as noted)."""

    hidden: int = 64
    """Width of each residual trunk layer (original 64)."""
    depth: int = 3
    """Number of residual trunk layers (original 3)."""
    activation: Activation = "softplus"
    """Trunk nonlinearity (original "relu"; see `DelanConfig.activation`)."""
    magnitude: float = 0.1
    """eps: multiplicative factors lie in [e^-eps, e^eps] (paper and original 0.1)."""
    factor: FactorForm = "free"
    """Form of the multiplicative factor: "free" (paper; SPD by check and fallback) or "psd"
    (SPD by construction, less expressive); see the module docstring."""
    gain_hidden: float = 1.41
    """Xavier-normal gain of the trunk layers."""
    gain_output: float = 0.01
    """Xavier-normal gain of the heads. The original used 1.41, which starts the factors spread
    over their whole range; a small gain starts the residual near identity (F ~ 1, or a near-zero
    additive term), so switching it on does not disturb a pretrained base."""
    bias_init: float = 0.0
    """Constant initial bias of every residual layer (original 0)."""

    def validate(self) -> None:
        check_choice("residual activation", self.activation, ACTIVATIONS)
        check_choice("residual factor", self.factor, FACTOR_FORMS)
        if not self.magnitude > 0:
            raise ValueError(f"residual magnitude must be positive, got {self.magnitude}")


@dataclass
class ResidualPass:
    """One residual evaluation: the factor (or additive term) and what the derivatives need."""

    slopes: list[torch.Tensor]
    F: torch.Tensor
    """(B, n, n) multiplicative factor F, or additive term L_r L_r^T (kg m^2)."""
    fV: torch.Tensor
    """(B,) potential factor f_V, or additive potential V_r (J)."""
    aux: dict[str, torch.Tensor]
    """Form-specific intermediates for tangents and cotangents."""
    keep: torch.Tensor | None = None
    """(B,) bool, "free" form only: False where the matrix factor was dropped (fallback)."""
    F_t: torch.Tensor | None = None
    """(B, K, n, n) tangents of F."""
    fV_t: torch.Tensor | None = None
    """(B, K) tangents of fV."""


class DynamicsResidual(nn.Module):
    """The residual network and its combination with the base (see the module docstring)."""

    def __init__(
        self,
        num_joints: int,
        latent_dim: int,
        kind: ResidualKind = "multiplicative",
        config: ResidualConfig | None = None,
    ):
        super().__init__()
        cfg = config or ResidualConfig()
        cfg.validate()
        check_choice("residual", kind, RESIDUAL_KINDS)
        self.config, self.kind = cfg, kind
        self.n = n = num_joints
        self.m = m = n * (n + 1) // 2
        self.latent_dim = latent_dim
        self.input_dim = 2 * n + latent_dim + m + 1
        self.form = cfg.factor if kind == "multiplicative" else "additive"
        self.rank = max(1, (n - 1) // 2)  # extra Gram dimensions of the "psd" form
        n_out = n + n * self.rank + 1 if self.form == "psd" else m + 1
        self.mlp = LagrangianMLP(self.input_dim, cfg.hidden, cfg.depth, n_out, cfg.activation)
        self.mlp.initialize(cfg.gain_hidden, cfg.gain_output, cfg.bias_init)
        dtype = torch.get_default_dtype()
        self.register_buffer("sym", symmetric_scatter(n).to(dtype))
        self.register_buffer("scatter", tril_scatter(n).to(dtype))
        eps = cfg.magnitude
        self.alpha = eps / 4.0  # "psd": a_i in [-eps/4, eps/4]
        self.beta_scale = math.sqrt(math.tanh(eps / 4.0) / self.rank)  # per component

    @property
    def needs_check(self) -> bool:
        """Whether H must be verified SPD (only the "free" multiplicative factor)."""
        return self.form == "free"

    # -- inputs ---------------------------------------------------------------------------
    def inputs(self, x: torch.Tensor, z: torch.Tensor | None, l_base, V_base) -> torch.Tensor:
        """r = [x, z, l_base, V_base], (..., input_dim)."""
        parts = [x] + ([z] if self.latent_dim else []) + [l_base, V_base.unsqueeze(-1)]
        return torch.cat(parts, dim=-1)

    def input_tangent(self, x_t: torch.Tensor, bp: BasePass) -> torch.Tensor:
        """Tangent of r (B, K, input_dim): [dx, 0 (dz/dq = 0), dl_base, dV_base]."""
        B, K = x_t.shape[:2]
        parts = [x_t]
        if self.latent_dim:
            parts.append(x_t.new_zeros(B, K, self.latent_dim))
        parts += [bp.lv_t, bp.V_t.unsqueeze(-1)]
        return torch.cat(parts, dim=-1)

    def split_cotangent(self, r_c: torch.Tensor):
        """Cotangent of r -> (on x, on l_base, on V_base); the latent's part is dropped."""
        n2, k = 2 * self.n, 2 * self.n + self.latent_dim
        return r_c[..., :n2], r_c[..., k : k + self.m], r_c[..., k + self.m]

    # -- the factor -----------------------------------------------------------------------
    def _factor(self, o: torch.Tensor):
        """(F, fV, aux) from the raw outputs o (..., n_out); differentiable torch ops."""
        n, m, eps = self.n, self.m, self.config.magnitude
        if self.form == "free":
            t = torch.tanh(o)
            f = torch.exp(eps * t)
            F = (f[..., :m] @ self.sym).unflatten(-1, (n, n))
            return F, f[..., m], {"df": f * eps * (1.0 - t * t)}
        if self.form == "additive":
            L = (o[..., :m] @ self.scatter).unflatten(-1, (n, n))
            return L @ L.mT, o[..., m], {"L": L}
        ta = torch.tanh(o[..., :n])
        tb = torch.tanh(o[..., n : n + n * self.rank]).unflatten(-1, (n, self.rank))
        u = torch.cat((torch.ones_like(tb[..., :1]), self.beta_scale * tb), dim=-1)
        norm = torch.linalg.vector_norm(u, dim=-1, keepdim=True)  # (..., n, 1)
        c = u / norm
        ea = torch.exp(self.alpha * ta).unsqueeze(-1)
        P = ea * c  # (..., n, r + 1)
        tv = torch.tanh(o[..., -1])
        fV = torch.exp(eps * tv)
        aux = {
            "P": P,
            "c": c,
            "norm": norm,
            "ea": ea,
            "da": self.alpha * (1.0 - ta * ta),
            "db": self.beta_scale * (1.0 - tb * tb),
            "dV": fV * eps * (1.0 - tv * tv),
        }
        return P @ P.mT, fV, aux

    def plain(self, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(F, fV) from r by differentiable ops only (autograd oracle)."""
        F, fV, _ = self._factor(self.mlp(r))
        return F, fV

    def evaluate(self, r: torch.Tensor, r_t: torch.Tensor | None = None) -> ResidualPass:
        """Factor (or additive term) at r (B, input_dim) and its tangents along r_t (B, K, .)."""
        o, slopes = self.mlp.trace(r)
        F, fV, aux = self._factor(o)
        rp = ResidualPass(slopes=slopes, F=F, fV=fV, aux=aux)
        if r_t is not None:
            o_t = self.mlp.tangent(slopes, r_t)
            rp.F_t, rp.fV_t = self._factor_tangent(rp, o_t)
        return rp

    def _factor_tangent(self, rp: ResidualPass, o_t: torch.Tensor):
        n, m, aux = self.n, self.m, rp.aux
        if self.form == "free":
            f_t = aux["df"].unsqueeze(1) * o_t
            return (f_t[..., :m] @ self.sym).unflatten(-1, (n, n)), f_t[..., m]
        if self.form == "additive":
            X = (o_t[..., :m] @ self.scatter).unflatten(-1, (n, n)) @ aux["L"].mT.unsqueeze(1)
            return X + X.mT, o_t[..., m]
        P, c, norm, ea = (aux[k].unsqueeze(1) for k in ("P", "c", "norm", "ea"))
        a_t = aux["da"].unsqueeze(1) * o_t[..., :n]  # (B, K, n)
        b_t = aux["db"].unsqueeze(1) * o_t[..., n : n + n * self.rank].unflatten(-1, (n, self.rank))
        u_t = torch.cat((torch.zeros_like(b_t[..., :1]), b_t), dim=-1)
        c_t = (u_t - c * (c * u_t).sum(-1, keepdim=True)) / norm
        P_t = a_t.unsqueeze(-1) * P + ea * c_t
        X = P_t @ P.mT
        return X + X.mT, aux["dV"].unsqueeze(1) * o_t[..., -1]

    def drop_factor(self, rp: ResidualPass, keep: torch.Tensor) -> None:
        """Fallback of the "free" form: F = 1 (and zero tangent) where keep (B,) is False."""
        rp.keep = keep
        k = keep[:, None, None]
        rp.F = torch.where(k, rp.F, torch.ones_like(rp.F))
        if rp.F_t is not None:
            rp.F_t = rp.F_t * k.unsqueeze(1).to(rp.F_t.dtype)

    def pullback(self, rp: ResidualPass, F_c: torch.Tensor, fV_c: torch.Tensor) -> torch.Tensor:
        """Cotangents on F (B, M, n, n; symmetric) and fV (B, M) -> on r (B, M, input_dim)."""
        aux = rp.aux
        if self.form == "free":
            if rp.keep is not None:
                F_c = F_c * rp.keep[:, None, None, None].to(F_c.dtype)
            f_c = torch.cat((F_c.flatten(-2) @ self.sym.T, fV_c.unsqueeze(-1)), dim=-1)
            o_c = f_c * aux["df"].unsqueeze(1)
        elif self.form == "additive":
            L_c = 2.0 * (F_c @ aux["L"].unsqueeze(1))
            o_c = torch.cat((L_c.flatten(-2) @ self.scatter.T, fV_c.unsqueeze(-1)), dim=-1)
        else:
            P, c, norm, ea = (aux[k].unsqueeze(1) for k in ("P", "c", "norm", "ea"))
            P_c = 2.0 * (F_c @ P)  # (B, M, n, r + 1)
            a_c = (P_c * P).sum(-1)
            cc = ea * P_c
            u_c = (cc - c * (c * cc).sum(-1, keepdim=True)) / norm
            b_c = u_c[..., 1:] * aux["db"].unsqueeze(1)
            o_c = torch.cat(
                (
                    a_c * aux["da"].unsqueeze(1),
                    b_c.flatten(-2),
                    (fV_c * aux["dV"].unsqueeze(1)).unsqueeze(-1),
                ),
                dim=-1,
            )
        return self.mlp.cotangent(rp.slopes, o_c)

    # -- combination with the base ---------------------------------------------------------
    def combine(self, H_b, V_b, F, fV):
        """(H, V) from the base's (H_b, V_b) and the residual's (F, fV); any leading dims."""
        if self.kind == "multiplicative":
            return H_b * F, V_b * fV
        return H_b + F, V_b + fV

    def combine_tangent(self, bp: BasePass, rp: ResidualPass):
        """Tangents (H_t, V_t) of the combination (eq. 6 for the multiplicative kind)."""
        if self.kind == "multiplicative":
            H_t = bp.H_t * rp.F.unsqueeze(1) + bp.H.unsqueeze(1) * rp.F_t
            V_t = bp.V_t * rp.fV.unsqueeze(1) + bp.V.unsqueeze(1) * rp.fV_t
            return H_t, V_t
        return bp.H_t + rp.F_t, bp.V_t + rp.fV_t

    def combine_pullback(self, bp: BasePass, rp: ResidualPass, H_c, V_c):
        """Cotangents on (H, V) -> on (H_b, V_b, F, fV)."""
        if self.kind == "multiplicative":
            return (
                H_c * rp.F.unsqueeze(1),
                V_c * rp.fV.unsqueeze(1),
                H_c * bp.H.unsqueeze(1),
                V_c * bp.V.unsqueeze(1),
            )
        return H_c, V_c, H_c, V_c
