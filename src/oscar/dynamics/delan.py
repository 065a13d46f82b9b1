"""Deep Lagrangian Network (DeLaN): the task-agnostic base of the learned dynamics.

Math (Lutter et al. 2019; paper eqs. 2-3). With q the joint angles (rad) and x = [cos q, sin q],
an MLP trunk maps x to n diagonal entries d, n(n-1)/2 strictly-lower entries o and a scalar
potential V (J):

    L(q) = lower-triangular, L_ii = act(d_i) > 0 (exp by default), L_ij = o_ij (i > j)
    H(q) = L L^T + eps I                                   (n, n) kg m^2, SPD by construction
    g(q) = dV/dq                                           (n,) N m
    c(q, qd) = Hdot qd - 1/2 d(qd^T H qd)/dq               (n,) N m
    Hdot = dH/dt = sum_k dH/dq_k qd_k                      (n, n) kg m^2/s
    tau = H qdd + c + g                                    inverse model
    qdd = H^-1 (tau - c - g)                               forward model (Cholesky solve)
    dE/dt = qd^T H qdd + 1/2 qd^T Hdot qd + qd^T g         energy rate (= qd^T tau_hat)

Derivatives with respect to q are exact and never use autograd: `LagrangianMLP` carries tangents
(forward mode: any number K of directions at once, dh_k = act'(a_k) * (W_k dh_{k-1})) and
cotangents (reverse mode, written out by hand) through the trunk. K = n identity directions give
the full Jacobian (the original "Lagrangian layers"); K = 1 direction qd gives Hdot, and one
reverse pass gives d(V - 1/2 qd^T H qd)/dq. All of it is ordinary differentiable torch, so the
parameter gradients of any loss built from it come from one plain `backward()`.

This module holds the network and its pieces; `oscar.dynamics.model` composes base, residual and
extrinsics and picks the derivative method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn
from torch.nn import functional as F

Activation = Literal["relu", "softplus", "tanh"]
ACTIVATIONS = ("relu", "softplus", "tanh")
DiagActivation = Literal["exp", "softplus"]


def check_choice(name: str, value: str, valid: tuple[str, ...]) -> None:
    """Raise a ValueError naming the field, the bad value and the valid choices."""
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid: {list(valid)}")


def activation_and_slope(name: str, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """act(a) and act'(a), both differentiable torch ops (act'' reaches parameter gradients)."""
    if name == "relu":
        return torch.relu(a), (a > 0).to(a.dtype)
    if name == "softplus":
        return F.softplus(a), torch.sigmoid(a)
    if name == "tanh":
        h = torch.tanh(a)
        return h, 1.0 - h * h
    raise ValueError(f"unknown activation {name!r}; valid: {list(ACTIVATIONS)}")


def activation(name: str, a: torch.Tensor) -> torch.Tensor:
    """act(a) alone (the plain path that autograd differentiates)."""
    if name == "relu":
        return torch.relu(a)
    if name == "softplus":
        return F.softplus(a)
    if name == "tanh":
        return torch.tanh(a)
    raise ValueError(f"unknown activation {name!r}; valid: {list(ACTIVATIONS)}")


class LagrangianMLP(nn.Module):
    """MLP (depth hidden layers of `width`, then a linear output) with hand-written forward-mode
    tangents and reverse-mode cotangents with respect to its input.

    Tangent tensors are (B, K, n_in) -> (B, K, n_out) for K directions; cotangents are
    (B, M, n_out) -> (B, M, n_in) for M output weightings. Both reuse the slopes act'(a_k) that
    `trace` records, so a tangent or cotangent costs one matmul per layer.
    """

    def __init__(self, n_in: int, width: int, depth: int, n_out: int, act: str):
        super().__init__()
        check_choice("activation", act, ACTIVATIONS)
        if depth < 1 or width < 1:
            raise ValueError(f"need depth >= 1 and width >= 1, got depth {depth}, width {width}")
        self.act = act
        sizes = [n_in] + [width] * depth
        self.hidden = nn.ModuleList(
            nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.out = nn.Linear(width, n_out)

    def initialize(self, gain_hidden: float, gain_output: float, bias: float) -> None:
        """Xavier-normal weights (hidden and output gains), constant biases."""
        for layer in self.hidden:
            nn.init.xavier_normal_(layer.weight, gain=gain_hidden)
            nn.init.constant_(layer.bias, bias)
        nn.init.xavier_normal_(self.out.weight, gain=gain_output)
        nn.init.constant_(self.out.bias, bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Plain evaluation, (..., n_in) -> (..., n_out)."""
        h = x
        for layer in self.hidden:
            h = activation(self.act, layer(h))
        return self.out(h)

    def trace(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Evaluation that also returns the slopes act'(a_k), (B, width) each."""
        h, slopes = x, []
        for layer in self.hidden:
            h, s = activation_and_slope(self.act, layer(h))
            slopes.append(s)
        return self.out(h), slopes

    def tangent(self, slopes: list[torch.Tensor], x_t: torch.Tensor) -> torch.Tensor:
        """Forward mode: input tangents (B, K, n_in) -> output tangents (B, K, n_out)."""
        t = x_t
        for layer, s in zip(self.hidden, slopes, strict=True):
            t = F.linear(t, layer.weight) * s.unsqueeze(1)
        return F.linear(t, self.out.weight)

    def cotangent(self, slopes: list[torch.Tensor], y_c: torch.Tensor) -> torch.Tensor:
        """Reverse mode: output cotangents (B, M, n_out) -> input cotangents (B, M, n_in)."""
        c = y_c @ self.out.weight
        for layer, s in zip(reversed(self.hidden), reversed(slopes), strict=True):
            c = (c * s.unsqueeze(1)) @ layer.weight
        return c


def tril_scatter(n: int) -> torch.Tensor:
    """(n(n+1)/2, n*n) 0/1 matrix: flat L = l @ S for l = [diagonal (n), strict lower row-major]."""
    rows, cols = tril_order(n)
    s = torch.zeros(len(rows), n * n, dtype=torch.float64)
    s[torch.arange(len(rows)), rows * n + cols] = 1.0
    return s


def symmetric_scatter(n: int) -> torch.Tensor:
    """(n(n+1)/2, n*n) 0/1 matrix placing each entry at (i, j) and (j, i)."""
    rows, cols = tril_order(n)
    s = torch.zeros(len(rows), n * n, dtype=torch.float64)
    idx = torch.arange(len(rows))
    s[idx, rows * n + cols] = 1.0
    s[idx, cols * n + rows] = 1.0
    return s


def tril_order(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(rows, cols) of the n(n+1)/2 lower-triangular entries: the diagonal first, then the strict
    lower triangle row by row."""
    diag = torch.arange(n)
    low = torch.tril_indices(n, n, offset=-1)
    return torch.cat((diag, low[0])), torch.cat((diag, low[1]))


def embed(q: torch.Tensor) -> torch.Tensor:
    """x = [cos q, sin q], (..., n) rad -> (..., 2n)."""
    return torch.cat((torch.cos(q), torch.sin(q)), dim=-1)


def embed_tangent(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """dx along directions v (B, K, n) -> (B, K, 2n): [-sin q * v, cos q * v]."""
    return torch.cat((-torch.sin(q).unsqueeze(1) * v, torch.cos(q).unsqueeze(1) * v), dim=-1)


def embed_pullback(q: torch.Tensor, x_c: torch.Tensor) -> torch.Tensor:
    """Cotangent of x (B, M, 2n) -> cotangent of q (B, M, n)."""
    n = q.shape[-1]
    return -torch.sin(q).unsqueeze(1) * x_c[..., :n] + torch.cos(q).unsqueeze(1) * x_c[..., n:]


@dataclass
class DelanConfig:
    """The DeLaN base network (defaults: the original OSCAR's `oscar.yaml`)."""

    hidden: int = 128
    """Width of each trunk layer."""
    depth: int = 3
    """Number of trunk layers."""
    activation: Activation = "softplus"
    """Trunk nonlinearity: "relu" (the original's; V is piecewise linear in x, so g is piecewise
    constant and dH/dq jumps), "softplus" (our default) or "tanh". On the closed-form two-link
    arm (2 x 64 net, 3000 steps) softplus reached torque nMSE 5e-5 and 0.7 % H error where relu
    stalled at 1.3e-2 and 8.7 %."""
    diag_activation: DiagActivation = "exp"
    """Map from the diagonal head to L_ii > 0: "exp" (original) or "softplus"."""
    diagonal_epsilon: float = 1e-3
    """eps in H = L L^T + eps I (kg m^2), added to H, not to L (original: 1e-3)."""
    gain_hidden: float = 1.41
    """Xavier-normal gain of the trunk layers (original 1.41)."""
    gain_output: float = 0.1
    """Xavier-normal gain of the heads. The original's yaml asks for 0.1 but a key typo made it
    1.41; we use the intended value."""
    bias_init: float = 1e-4
    """Constant initial bias of every layer (original 1e-4)."""
    diag_bias_init: float = 0.1
    """Initial bias of the L-diagonal head (original 0.1)."""

    def validate(self) -> None:
        check_choice("activation", self.activation, ACTIVATIONS)
        check_choice("diag_activation", self.diag_activation, ("exp", "softplus"))
        if self.diagonal_epsilon < 0:
            raise ValueError(f"diagonal_epsilon must be >= 0, got {self.diagonal_epsilon}")


@dataclass
class BasePass:
    """One evaluation of the base at a batch of B states, with optional tangents.

    Tangent fields (suffix _t) carry K directions on dim 1; they are None without directions.
    """

    o: torch.Tensor
    """(B, m + 1) raw head outputs: diagonal (n), strict lower (n(n-1)/2), V."""
    slopes: list[torch.Tensor]
    """Trunk slopes act'(a_k), (B, width) each."""
    dl_do: torch.Tensor
    """(B, n) derivative of L_ii with respect to its raw output."""
    lv: torch.Tensor
    """(B, m) entries of L in `tril_order` (diagonal post-activation), m = n(n+1)/2."""
    L: torch.Tensor
    """(B, n, n) lower-triangular factor."""
    H: torch.Tensor
    """(B, n, n) kg m^2 mass matrix L L^T + eps I."""
    V: torch.Tensor
    """(B,) J potential energy."""
    lv_t: torch.Tensor | None = None
    """(B, K, m) tangents of lv."""
    H_t: torch.Tensor | None = None
    """(B, K, n, n) tangents of H."""
    V_t: torch.Tensor | None = None
    """(B, K) tangents of V."""


class DeepLagrangianNetwork(nn.Module):
    """DeLaN base: [cos q, sin q] -> MLP trunk -> heads for L (positive diagonal) and V.

    `evaluate` gives H, V and their tangents along any K directions; `pullback` maps cotangents
    on (H, V, L entries) back to x = [cos q, sin q]. `plain` is the same function written for
    autograd (no hand derivatives): the test oracle and the "autograd" derivative method.
    """

    def __init__(self, num_joints: int = 7, config: DelanConfig | None = None):
        super().__init__()
        cfg = config or DelanConfig()
        cfg.validate()
        if num_joints < 1:
            raise ValueError(f"num_joints must be >= 1, got {num_joints}")
        self.config = cfg
        self.n = n = num_joints
        self.m = n * (n + 1) // 2
        self.mlp = LagrangianMLP(2 * n, cfg.hidden, cfg.depth, self.m + 1, cfg.activation)
        self.mlp.initialize(cfg.gain_hidden, cfg.gain_output, cfg.bias_init)
        with torch.no_grad():
            self.mlp.out.bias[:n] = cfg.diag_bias_init
        self.register_buffer("scatter", tril_scatter(n).to(torch.get_default_dtype()))
        self.register_buffer("eye", torch.eye(n, dtype=torch.get_default_dtype()))
        rows, cols = tril_order(n)
        self.register_buffer("tril_rows", rows, persistent=False)
        self.register_buffer("tril_cols", cols, persistent=False)

    @property
    def input_dim(self) -> int:
        return 2 * self.n

    def _diag(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.config.diag_activation == "exp":
            e = torch.exp(d)
            return e, e
        return F.softplus(d), torch.sigmoid(d)

    def _matrix(self, lv: torch.Tensor) -> torch.Tensor:
        """(..., m) entries -> (..., n, n) lower-triangular."""
        return (lv @ self.scatter).unflatten(-1, (self.n, self.n))

    def plain(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(L entries, H, V) from x (..., 2n) by differentiable ops only (autograd oracle)."""
        o = self.mlp(x)
        n, m = self.n, self.m
        lv = torch.cat((self._diag(o[..., :n])[0], o[..., n:m]), dim=-1)
        L = self._matrix(lv)
        H = L @ L.mT + self.config.diagonal_epsilon * self.eye
        return lv, H, o[..., m]

    def evaluate(self, x: torch.Tensor, x_t: torch.Tensor | None = None) -> BasePass:
        """H, V (and tangents along x_t (B, K, 2n) when given) at x (B, 2n)."""
        n, m = self.n, self.m
        o, slopes = self.mlp.trace(x)
        ld, dl_do = self._diag(o[:, :n])
        lv = torch.cat((ld, o[:, n:m]), dim=-1)
        L = self._matrix(lv)
        H = L @ L.mT + self.config.diagonal_epsilon * self.eye
        p = BasePass(o=o, slopes=slopes, dl_do=dl_do, lv=lv, L=L, H=H, V=o[:, m])
        if x_t is not None:
            o_t = self.mlp.tangent(slopes, x_t)  # (B, K, m + 1)
            p.lv_t = torch.cat((dl_do.unsqueeze(1) * o_t[..., :n], o_t[..., n:m]), dim=-1)
            X = self._matrix(p.lv_t) @ L.mT.unsqueeze(1)  # (B, K, n, n) Ldot L^T
            p.H_t = X + X.mT
            p.V_t = o_t[..., m]
        return p

    def pullback(
        self,
        p: BasePass,
        H_c: torch.Tensor | None,
        V_c: torch.Tensor | None,
        l_c: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Cotangents on H (B, M, n, n; symmetric), V (B, M) and l (B, M, m) -> on x (B, M, 2n).

        For phi = sum(H_c * H) + V_c V + sum(l_c * l), returns d phi / dx. None means zero.
        """
        n, m = self.n, self.m
        parts = [t for t in (H_c, V_c, l_c) if t is not None]
        if not parts:
            raise ValueError("pullback needs at least one cotangent")
        B, M = parts[0].shape[:2]
        if H_c is not None:
            L_c = 2.0 * (H_c @ p.L.unsqueeze(1))  # (B, M, n, n) d phi/dL for symmetric H_c
            l_c2 = L_c.flatten(-2) @ self.scatter.T  # (B, M, m) lower entries
            l_c = l_c2 if l_c is None else l_c + l_c2
        if l_c is None:
            l_c = p.o.new_zeros(B, M, m)
        o_c = torch.cat(
            (
                l_c[..., :n] * p.dl_do.unsqueeze(1),
                l_c[..., n:],
                (V_c if V_c is not None else p.o.new_zeros(B, M)).unsqueeze(-1),
            ),
            dim=-1,
        )
        return self.mlp.cotangent(p.slopes, o_c)
