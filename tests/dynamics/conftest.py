"""Shared fixtures for the dynamics tests.

Every test runs with one torch thread: the development machine has 2 cores shared with other
work, and OpenMP with 2 threads on a contended machine is many times slower for these batch
sizes than one thread.
"""

import pytest
import torch

from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.dynamics.residual import ResidualConfig


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


VARIANTS = {
    "base": dict(),
    "mult_free": dict(use_residual=True),
    "mult_free_z": dict(use_residual=True, use_extrinsics=True),
    "mult_psd_z": dict(use_residual=True, use_extrinsics=True, factor="psd"),
    "additive_z": dict(use_residual=True, use_extrinsics=True, residual="additive"),
}


def _make_model(
    variant: str = "base",
    dtype: torch.dtype = torch.float64,
    seed: int = 0,
    activation: str = "softplus",
    residual_gain: float = 1.0,
    small: bool = True,
    **overrides,
) -> DynamicsModel:
    """A 7-joint model of a variant; residual heads with a real (not near-identity) spread."""
    kw = dict(VARIANTS[variant])
    factor = kw.pop("factor", "free")
    torch.manual_seed(seed)
    cfg = DynamicsModelConfig(
        residual_net=ResidualConfig(
            factor=factor,
            gain_output=residual_gain,
            activation=activation,
            hidden=32 if small else 64,
        ),
        **kw,
        **overrides,
    )
    cfg.base.activation = activation
    if small:
        cfg.base.hidden = 48
        cfg.extrinsics.hidden = (64, 32)
        cfg.extrinsics.history_length = 5
    return DynamicsModel(cfg).to(dtype)


def _random_states(b: int, dtype=torch.float64, seed: int = 1, n: int = 7):
    g = torch.Generator().manual_seed(seed)
    q = (torch.rand(b, n, generator=g, dtype=dtype) * 2 - 1) * 3.0
    qd = torch.randn(b, n, generator=g, dtype=dtype)
    qdd = torch.randn(b, n, generator=g, dtype=dtype) * 3.0
    tau = torch.randn(b, n, generator=g, dtype=dtype) * 5.0
    return q, qd, qdd, tau


def _latent_for(model: DynamicsModel, b: int, seed: int = 2):
    if not model.uses_extrinsics:
        return None, None
    g = torch.Generator().manual_seed(seed)
    cfg = model.encoder.config
    hist = torch.randn(b, cfg.history_length, 4 * model.n, generator=g, dtype=model.dtype)
    return hist, model.encode(hist).detach()


@pytest.fixture
def make_model():
    """Factory: make_model(variant, dtype=float64, seed, activation, residual_gain, ...)."""
    return _make_model


@pytest.fixture
def random_states():
    """Factory: random_states(b, dtype, seed, n) -> q, qd, qdd, tau."""
    return _random_states


@pytest.fixture
def latent_for():
    """Factory: latent_for(model, b) -> (history window, z) or (None, None)."""
    return _latent_for
