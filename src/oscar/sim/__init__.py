"""Batched simulation backends and their per-env randomization and rendering."""

from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend
from oscar.sim.registry import (
    BACKENDS,
    backend_device,
    backend_names,
    cuda_available,
    default_backend,
    make_backend,
)

__all__ = [
    "BACKENDS",
    "MujocoCpuBackend",
    "SimBackend",
    "backend_device",
    "backend_names",
    "cuda_available",
    "default_backend",
    "make_backend",
]
