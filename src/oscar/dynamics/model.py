"""The learned dynamics model: DeLaN base + optional residual + optional extrinsics encoder.

Math. With x = [cos q, sin q] and z the extrinsics latent (dz/dq = 0):

    base:      H_b(q) = L L^T + eps I,  V_b(q)                    (oscar.dynamics.delan)
    residual:  H = H_b (elementwise) F(q, z),  V = V_b f_V(q, z)  multiplicative (paper eq. 5)
               H = H_b + L_r L_r^T,            V = V_b + V_r      additive (ablation)
    terms:     g = dV/dq,  Hdot = sum_k dH/dq_k qd_k,  c = Hdot qd - 1/2 d(qd^T H qd)/dq
    inverse:   tau = H qdd + c + g
    forward:   qdd = H^-1 (tau - c - g), by Cholesky solve
    energy:    dE/dt = qd^T H qdd + 1/2 qd^T Hdot qd + qd^T g

Every H the model returns is SPD with lambda_min >= eps/2: the base and the additive and "psd"
residuals guarantee it by construction; the "free" multiplicative residual is verified by a
batched Cholesky of H - eps/2 I and its matrix factor dropped where that fails (see
`oscar.dynamics.residual`).

Derivative methods (`DynamicsModelConfig.derivatives`), all exact:

- "tangent" (default, fastest): one hand-written forward-mode tangent along qd through base and
  residual gives Hdot (and qd^T g); one hand-written reverse pass of the cotangent
  (H_c, V_c) = (-1/2 qd qd^T, 1) gives g - 1/2 d(qd^T H qd)/dq. About 3 trunk passes.
- "lagrangian" (the original's Lagrangian layers): n identity tangents carry the full Jacobian
  dH/dq (B, n, n, n) and g = dV/dq through the forward pass. About n + 1 trunk passes.
- "autograd": torch.func.jvp (forward mode) for Hdot and torch.func.vjp for the gradients, on
  the plain network (no hand derivatives); the reference the other two are tested against.

The controller calls `mass_matrix`, `coriolis`, `gravity` (or `dynamics` for all three in one
pass) under no-grad; inputs of any float dtype are cast to the model's.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import torch
from torch import nn

from oscar.dynamics.delan import (
    BasePass,
    DeepLagrangianNetwork,
    DelanConfig,
    check_choice,
    embed,
    embed_pullback,
    embed_tangent,
)
from oscar.dynamics.extrinsics import ExtrinsicsConfig, ExtrinsicsEncoder
from oscar.dynamics.residual import (
    RESIDUAL_KINDS,
    DynamicsResidual,
    ResidualConfig,
    ResidualKind,
    ResidualPass,
)

DerivativeMethod = Literal["tangent", "lagrangian", "autograd"]
DERIVATIVE_METHODS = ("tangent", "lagrangian", "autograd")


@dataclass
class DynamicsModelConfig:
    """What the dynamics model is made of. The paper's variants: `MODEL_VARIANTS` below."""

    num_joints: int = 7
    """n, the number of joints."""
    base: DelanConfig = field(default_factory=DelanConfig)
    """The DeLaN base network."""
    use_residual: bool = False
    """Add the task-specific residual on top of the base."""
    residual: ResidualKind = "multiplicative"
    """"multiplicative" (paper eq. 5) or "additive" (ablation)."""
    residual_net: ResidualConfig = field(default_factory=ResidualConfig)
    """The residual network and its factor form."""
    use_extrinsics: bool = False
    """Encode a history window into a latent z fed to the residual (needs use_residual)."""
    extrinsics: ExtrinsicsConfig = field(default_factory=ExtrinsicsConfig)
    """The extrinsics encoder."""
    freeze_base: bool = False
    """Keep the base's parameters fixed (no gradients, not in the optimizer)."""
    derivatives: DerivativeMethod = "tangent"
    """How derivatives with respect to q are computed (all exact; see the module docstring)."""

    def validate(self) -> None:
        check_choice("derivatives", self.derivatives, DERIVATIVE_METHODS)
        check_choice("residual", self.residual, RESIDUAL_KINDS)
        if self.use_extrinsics and not self.use_residual:
            raise ValueError(
                "use_extrinsics=True needs use_residual=True: the latent enters only the residual"
            )
        self.base.validate()
        self.residual_net.validate()
        self.extrinsics.validate()


@dataclass(frozen=True)
class ModelVariant:
    """The three switches that tell the paper's model variants apart (`MODEL_VARIANTS`)."""

    residual: ResidualKind | Literal["none"]
    """The residual on the base: "multiplicative" (paper eq. 5), "additive", or "none" (the
    base alone)."""
    extrinsics: bool
    """Condition the residual on the history window's latent (ignored without a residual)."""
    freeze_base: bool
    """Keep the base's parameters fixed."""

    def config(self, **overrides: Any) -> DynamicsModelConfig:
        """A fresh model config of this variant; `DynamicsModelConfig` fields in `overrides`
        take precedence."""
        if self.residual == "none":
            kw: dict[str, Any] = {"freeze_base": self.freeze_base}
        else:
            kw = {
                "use_residual": True,
                "residual": self.residual,
                "use_extrinsics": self.extrinsics,
                "freeze_base": self.freeze_base,
            }
        return DynamicsModelConfig(**{**kw, **overrides})


MODEL_VARIANTS: dict[str, ModelVariant] = {
    # phase I, pretraining: the base alone, trained
    "base": ModelVariant("none", extrinsics=False, freeze_base=False),
    # phase II, OSCAR: frozen pretrained base + multiplicative residual + extrinsics
    "oscar": ModelVariant("multiplicative", extrinsics=True, freeze_base=True),
    # ablations of phase II
    "additive_residual": ModelVariant("additive", extrinsics=True, freeze_base=True),
    "no_extrinsics": ModelVariant("multiplicative", extrinsics=False, freeze_base=True),
    "no_residual_finetune": ModelVariant("none", extrinsics=False, freeze_base=False),
    "no_residual_freeze": ModelVariant("none", extrinsics=False, freeze_base=True),
}
"""The paper's model variants by name: the one table of them. A training run sets the same
switches (`oscar.rl.config.DynamicsTrainConfig`) and its phase decides the freezing
(`oscar.rl.phases`); the "no pretraining" ablation is "oscar" without a pretrained base."""


def model_variant(name: str, **overrides: Any) -> DynamicsModelConfig:
    """The model config of a named variant (`MODEL_VARIANTS`), with `DynamicsModelConfig`
    overrides."""
    if name not in MODEL_VARIANTS:
        raise ValueError(f"unknown model variant {name!r}; valid: {sorted(MODEL_VARIANTS)}")
    return MODEL_VARIANTS[name].config(**overrides)


class DynamicsTerms(NamedTuple):
    """H (B, n, n) kg m^2, c (B, n) N m, g (B, n) N m."""

    H: torch.Tensor
    c: torch.Tensor
    g: torch.Tensor


class Prediction(NamedTuple):
    """Everything the losses need, from one pass."""

    tau: torch.Tensor
    """(B, n) N m inverse-model torque H qdd + c + g."""
    qdd: torch.Tensor
    """(B, n) rad/s^2 forward-model acceleration H^-1 (tau - c - g)."""
    power: torch.Tensor
    """(B,) W model energy rate dE/dt at the measured qdd."""
    H: torch.Tensor
    """(B, n, n) kg m^2."""
    fallback: torch.Tensor | None = None
    """() the "free" residual's fraction of samples whose matrix factor was dropped (None for
    the other forms): this pass's own, where `last_fallback_fraction` is the model's last."""


@dataclass
class _Primal:
    """One evaluation at B states (and tangents along K directions, dim 1)."""

    q: torch.Tensor
    base: BasePass
    res: ResidualPass | None
    H: torch.Tensor
    V: torch.Tensor
    H_t: torch.Tensor | None
    V_t: torch.Tensor | None
    fallback: torch.Tensor | None = None


class DynamicsModel(nn.Module):
    """Batched learned rigid-body dynamics (see the module docstring)."""

    def __init__(self, config: DynamicsModelConfig | None = None):
        super().__init__()
        cfg = config or DynamicsModelConfig()
        cfg.validate()
        self.config = cfg
        self.n = n = cfg.num_joints
        self.base = DeepLagrangianNetwork(n, cfg.base)
        latent = cfg.extrinsics.latent_dim if cfg.use_extrinsics else 0
        self.encoder = ExtrinsicsEncoder(n, cfg.extrinsics) if cfg.use_extrinsics else None
        self.residual = (
            DynamicsResidual(n, latent, cfg.residual, cfg.residual_net)
            if cfg.use_residual
            else None
        )
        self.derivatives: str = cfg.derivatives
        self._fallback: torch.Tensor | None = None
        if cfg.freeze_base:
            self.base.requires_grad_(False)

    # -- bookkeeping ------------------------------------------------------------------------
    @property
    def dtype(self) -> torch.dtype:
        return self.base.eye.dtype

    @property
    def uses_extrinsics(self) -> bool:
        return self.encoder is not None

    def train(self, mode: bool = True) -> DynamicsModel:
        super().train(mode)
        if self.config.freeze_base:
            self.base.eval()
        return self

    @property
    def last_fallback_fraction(self) -> float:
        """ "free" residual: fraction of the last evaluation's samples whose factor was dropped."""
        return 0.0 if self._fallback is None else float(self._fallback)

    def trainable_parameters(self) -> list[nn.Parameter]:
        """Parameters the learner optimizes (the base's only if not frozen)."""
        return [p for p in self.parameters() if p.requires_grad]

    def load_base(self, state: dict[str, torch.Tensor]) -> None:
        """Load a pretrained base from a `DynamicsModel.state_dict()` (its "base." entries) or
        from a `DeepLagrangianNetwork.state_dict()`; residual and encoder keep their init."""
        prefix = "base."
        if any(k.startswith(prefix) for k in state):
            state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
        self.base.load_state_dict(state)

    def encode(self, history: torch.Tensor) -> torch.Tensor:
        """History window (B, T, 4n) -> latent z (B, latent_dim)."""
        if self.encoder is None:
            raise ValueError("this model has no extrinsics encoder (use_extrinsics=False)")
        return self.encoder(history.to(self.dtype))

    def _inputs(self, q, *others, z=None):
        dtype, n = self.dtype, self.n
        if q.ndim != 2 or q.shape[1] != n:
            raise ValueError(f"q must have shape (B, {n}), got {tuple(q.shape)}")
        out = [q.to(dtype)]
        for name, t in others:
            if tuple(t.shape) != tuple(q.shape):
                raise ValueError(f"{name} must have shape {tuple(q.shape)}, got {tuple(t.shape)}")
            out.append(t.to(dtype))
        if self.encoder is not None:
            d = self.encoder.config.latent_dim
            if z is None:
                raise ValueError("this model uses extrinsics: pass the latent z (see encode)")
            if tuple(z.shape) != (q.shape[0], d):
                raise ValueError(f"z must have shape ({q.shape[0]}, {d}), got {tuple(z.shape)}")
            z = z.to(dtype)
        else:
            z = None
        return (*out, z)

    # -- one evaluation (hand-written derivatives) ----------------------------------------
    def _spd_keep(self, H: torch.Tensor) -> torch.Tensor:
        """(B,) bool: H - eps/2 I is positive definite (Cholesky succeeds)."""
        with torch.no_grad():
            margin = 0.5 * self.base.config.diagonal_epsilon
            return torch.linalg.cholesky_ex(H.detach() - margin * self.base.eye).info == 0

    def _primal(self, q, z, dirs: torch.Tensor | None) -> _Primal:
        x = embed(q)
        x_t = embed_tangent(q, dirs) if dirs is not None else None
        bp = self.base.evaluate(x, x_t)
        res = self.residual
        if res is None:
            return _Primal(q, bp, None, bp.H, bp.V, bp.H_t, bp.V_t)
        r = res.inputs(x, z, bp.lv, bp.V)
        rp = res.evaluate(r, res.input_tangent(x_t, bp) if x_t is not None else None)
        H, V = res.combine(bp.H, bp.V, rp.F, rp.fV)
        fallback = None
        if res.needs_check:  # no host sync: the fallback is applied as a select everywhere
            keep = self._spd_keep(H)
            self._fallback = fallback = 1.0 - keep.to(H.dtype).mean()
            res.drop_factor(rp, keep)
            H = bp.H * rp.F
        H_t, V_t = res.combine_tangent(bp, rp) if x_t is not None else (None, None)
        return _Primal(q, bp, rp, H, V, H_t, V_t, fallback)

    def _pullback(self, p: _Primal, H_c: torch.Tensor, V_c: torch.Tensor) -> torch.Tensor:
        """d/dq of sum(H_c * H) + V_c V, cotangents (B, M, n, n) and (B, M) -> (B, M, n)."""
        res = self.residual
        if res is None:
            x_c = self.base.pullback(p.base, H_c, V_c)
        else:
            Hb_c, Vb_c, F_c, fV_c = res.combine_pullback(p.base, p.res, H_c, V_c)
            x_r, l_r, V_r = res.split_cotangent(res.pullback(p.res, F_c, fV_c))
            x_c = self.base.pullback(p.base, Hb_c, Vb_c + V_r, l_r) + x_r
        return embed_pullback(p.q, x_c)

    # -- plain function for autograd ------------------------------------------------------
    def energies(self, q: torch.Tensor, z: torch.Tensor | None = None, keep=None):
        """(H, V) by differentiable ops only, any leading dims: the autograd reference.

        keep: (B,) bool of the "free" residual's SPD fallback (computed here if None)."""
        x = embed(q)
        l_b, H_b, V_b = self.base.plain(x)
        res = self.residual
        if res is None:
            return H_b, V_b
        F, fV = res.plain(res.inputs(x, z, l_b, V_b))
        if res.needs_check:
            if keep is None:
                keep = self._plain_keep(q, z)
            F = torch.where(keep[..., None, None], F, torch.ones_like(F))
        return res.combine(H_b, V_b, F, fV)

    def _plain_keep(self, q, z) -> torch.Tensor | None:
        """The "free" residual's SPD fallback mask (B,) from the plain path; None otherwise."""
        res = self.residual
        if res is None or not res.needs_check:
            return None
        with torch.no_grad():
            x = embed(q)
            l_b, H_b, V_b = self.base.plain(x)
            F, _ = res.plain(res.inputs(x, z, l_b, V_b))
            keep = self._spd_keep(H_b * F)
        self._fallback = 1.0 - keep.to(q.dtype).mean()
        return keep

    # -- terms ------------------------------------------------------------------------------
    def _terms(self, q, qd, z, separate: bool) -> _Terms:
        """H, Hdot qd, c + g (and c, g separately if asked), qd^T g."""
        method = self.derivatives
        B, n = q.shape
        if method == "tangent":
            if self.residual is None:
                return self._base_terms(q, qd, separate)
            p = self._primal(q, z, qd.unsqueeze(1))
            Hdq = _mv(p.H_t[:, 0], qd)
            kin = -0.5 * qd.unsqueeze(-1) * qd.unsqueeze(-2)  # (B, n, n)
            if separate:
                H_c = torch.stack((kin, torch.zeros_like(kin)), dim=1)
                V_c = q.new_tensor([0.0, 1.0]).expand(B, 2)
                qc = self._pullback(p, H_c, V_c)
                c, g = Hdq + qc[:, 0], qc[:, 1]
                return _Terms(p.H, Hdq, c + g, p.V_t[:, 0], c, g)
            qc = self._pullback(p, kin.unsqueeze(1), q.new_ones(B, 1))
            return _Terms(p.H, Hdq, Hdq + qc[:, 0], p.V_t[:, 0], fallback=p.fallback)
        if method == "lagrangian":
            p = self._primal(q, z, self.base.eye.expand(B, n, n))
            dH = p.H_t  # (B, k, n, n) dH/dq_k
            Hdq = torch.einsum("bk,bkij,bj->bi", qd, dH, qd)
            kin = -0.5 * torch.einsum("bi,bkij,bj->bk", qd, dH, qd)
            g = p.V_t
            c = Hdq + kin
            return _Terms(p.H, Hdq, c + g, (g * qd).sum(-1), c, g, fallback=p.fallback)
        keep = self._plain_keep(q, z)

        def f(qq):
            return self.energies(qq, z, keep)

        with warnings.catch_warnings():  # torch.func's first call scripts its decompositions
            warnings.filterwarnings("ignore", message=".*torch.jit.script.*deprecated")
            (H, V), (Hdot, Vdot) = torch.func.jvp(f, (q,), (qd,))
            _, vjp = torch.func.vjp(f, q)
        Hdq = _mv(Hdot, qd)
        kin = -0.5 * qd.unsqueeze(-1) * qd.unsqueeze(-2)
        (kin_q,) = vjp((kin, torch.zeros_like(V)))
        (g,) = vjp((torch.zeros_like(H), torch.ones_like(V)))
        c = Hdq + kin_q
        fallback = None if keep is None else 1.0 - keep.to(q.dtype).mean()
        return _Terms(H, Hdq, c + g, Vdot, c, g, fallback=fallback)

    def _base_terms(self, q, qd, separate: bool) -> _Terms:
        """The "tangent" method for the base alone, in matrix-vector form.

        With u = L^T qd and w = Ldot^T qd: Hdot qd = Ldot u + L w; the cotangent of
        phi = V - 1/2 |L^T qd|^2 on L is -qd u^T (lower part); H is never formed unless asked
        for (batched 7x7 matrix products are slow on the CPU, matrix-vector sums are not)."""
        base = self.base
        n, m = base.n, base.m
        B = q.shape[0]
        o, slopes = base.mlp.trace(embed(q))
        o_t = base.mlp.tangent(slopes, embed_tangent(q, qd.unsqueeze(1)))[:, 0]
        ld, dl_do = base._diag(o[:, :n])
        L = base._matrix(torch.cat((ld, o[:, n:m]), dim=-1))
        L_t = base._matrix(torch.cat((dl_do * o_t[:, :n], o_t[:, n:m]), dim=-1))
        u, w = _mvT(L, qd), _mvT(L_t, qd)
        Hdq = _mv(L_t, u) + _mv(L, w)
        rows, cols = base.tril_rows, base.tril_cols
        lk = -(qd[:, rows] * u[:, cols])  # (B, m) cotangent of -1/2 |L^T qd|^2 on l
        ok = torch.cat((lk[:, :n] * dl_do, lk[:, n:]), dim=-1)
        if separate:
            zero = o.new_zeros(B, m)
            o_c = torch.stack(
                (
                    torch.cat((ok, o.new_zeros(B, 1)), dim=-1),
                    torch.cat((zero, o.new_ones(B, 1)), dim=-1),
                ),
                dim=1,
            )
        else:
            o_c = torch.cat((ok, o.new_ones(B, 1)), dim=-1).unsqueeze(1)
        qc = embed_pullback(q, base.mlp.cotangent(slopes, o_c))
        eps = base.config.diagonal_epsilon
        t = _Terms(None, Hdq, Hdq + qc[:, 0], o_t[:, m], L=L, eps=eps, eye=base.eye)
        if separate:
            t.c, t.g = Hdq + qc[:, 0], qc[:, 1]
            t.cg = t.c + t.g
        return t

    # -- public API (batched, batch-first) --------------------------------------------------
    def mass_matrix(self, q: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n) rad -> (B, n, n) kg m^2, SPD."""
        q, z = self._inputs(q, z=z)
        if self.derivatives == "autograd":
            return self.energies(q, z)[0]
        return self._primal(q, z, None).H

    def gravity(self, q: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n) rad -> (B, n) N m, g = dV/dq."""
        q, z = self._inputs(q, z=z)
        if self.derivatives == "tangent":
            p = self._primal(q, z, None)
            B, n = q.shape
            return self._pullback(p, q.new_zeros(B, 1, n, n), q.new_ones(B, 1))[:, 0]
        return self._terms(q, torch.zeros_like(q), z, separate=True).g

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor, z: torch.Tensor | None = None):
        """(B, n) rad, (B, n) rad/s -> (B, n) N m, c = Hdot qd - 1/2 d(qd^T H qd)/dq."""
        q, qd, z = self._inputs(q, ("qd", qd), z=z)
        return self._terms(q, qd, z, separate=True).c

    def dynamics(self, q: torch.Tensor, qd: torch.Tensor, z: torch.Tensor | None = None):
        """H, c, g in one pass (what the OSC controller needs each step)."""
        q, qd, z = self._inputs(q, ("qd", qd), z=z)
        t = self._terms(q, qd, z, separate=True)
        return DynamicsTerms(t.matrix(), t.c, t.g)

    def inverse(self, q, qd, qdd, z: torch.Tensor | None = None) -> torch.Tensor:
        """Inverse model tau = H qdd + c + g, (B, n) N m."""
        q, qd, qdd, z = self._inputs(q, ("qd", qd), ("qdd", qdd), z=z)
        t = self._terms(q, qd, z, separate=False)
        return t.mv(qdd) + t.cg

    def forward(self, q, qd, tau, z: torch.Tensor | None = None) -> torch.Tensor:
        """Forward model qdd = H^-1 (tau - c - g) by Cholesky solve, (B, n) rad/s^2.

        (This is the module's __call__: model(q, qd, tau, z).)"""
        q, qd, tau, z = self._inputs(q, ("qd", qd), ("tau", tau), z=z)
        t = self._terms(q, qd, z, separate=False)
        return _solve(t.matrix(), tau - t.cg)

    def energy_rate(self, q, qd, qdd, z: torch.Tensor | None = None) -> torch.Tensor:
        """dE/dt = qd^T H qdd + 1/2 qd^T Hdot qd + qd^T g, (B,) W."""
        return self.predict(q, qd, qdd, torch.zeros_like(q), z).power

    def predict(self, q, qd, qdd, tau, z: torch.Tensor | None = None) -> Prediction:
        """Inverse torque, forward acceleration and energy rate from one pass (for losses)."""
        q, qd, qdd, tau, z = self._inputs(q, ("qd", qd), ("qdd", qdd), ("tau", tau), z=z)
        t = self._terms(q, qd, z, separate=False)
        H = t.matrix()
        Hqdd = t.mv(qdd)
        power = (qd * Hqdd).sum(-1) + 0.5 * (qd * t.Hdq).sum(-1) + t.Vdot
        return Prediction(Hqdd + t.cg, _solve(H, tau - t.cg), power, H, t.fallback)

    def mass_matrix_jacobian(self, q: torch.Tensor, z: torch.Tensor | None = None):
        """dH/dq, (B, n) -> (B, n, n, n) with [:, k] = dH/dq_k (Lagrangian tangents)."""
        q, z = self._inputs(q, z=z)
        B, n = q.shape
        return self._primal(q, z, self.base.eye.expand(B, n, n)).H_t


def _mv(A: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """A v for (B, n, n), (B, n) as a broadcast sum (faster than a batched 7x7 matmul)."""
    return (A * v.unsqueeze(-2)).sum(-1)


def _mvT(A: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """A^T v for (B, n, n), (B, n)."""
    return (A * v.unsqueeze(-1)).sum(-2)


class _Terms:
    """Result of one derivative pass: H (or its factor L), Hdot qd, c + g, qd^T g, c and g,
    and the "free" residual's fallback fraction of this pass (None for the other forms)."""

    def __init__(self, H, Hdq, cg, Vdot, c=None, g=None, L=None, eps=0.0, eye=None, fallback=None):
        self.H, self.Hdq, self.cg, self.Vdot, self.c, self.g = H, Hdq, cg, Vdot, c, g
        self.L, self.eps, self.eye, self.fallback = L, eps, eye, fallback

    def matrix(self) -> torch.Tensor:
        """(B, n, n) H, formed from L if only the factor is held."""
        if self.H is None:
            self.H = self.L @ self.L.mT + self.eps * self.eye
        return self.H

    def mv(self, v: torch.Tensor) -> torch.Tensor:
        """H v, (B, n)."""
        if self.H is None:
            return _mv(self.L, _mvT(self.L, v)) + self.eps * v
        return _mv(self.H, v)


def _solve(H: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """H^-1 rhs for SPD H (B, n, n), rhs (B, n): one batched LU solve (`torch.linalg.solve_ex`,
    no host sync on failure), one op forward and one backward. `benchmarks/learner_step.py`
    times it against batched Cholesky; docs/results/notes.md, "Learned-dynamics speed", has the
    figures against the Cholesky factorization unrolled over columns it replaced."""
    return torch.linalg.solve_ex(H, rhs)[0]
