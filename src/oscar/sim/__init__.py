"""Batched simulation backends and their per-env randomization and rendering."""

from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend
from oscar.sim.registry import BACKENDS, backend_names, make_backend

__all__ = ["BACKENDS", "MujocoCpuBackend", "SimBackend", "backend_names", "make_backend"]
