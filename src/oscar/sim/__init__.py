"""Batched simulation backends and their per-env randomization and rendering."""

from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend

__all__ = ["SimBackend", "MujocoCpuBackend"]
