"""Simulator backends by name (`EnvConfig.backend`)."""

from __future__ import annotations

import importlib
from typing import Any

import mujoco

from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend

BACKENDS: dict[str, type[SimBackend]] = {"cpu": MujocoCpuBackend}
"""Registry: name -> backend class. cpu is threaded C MuJoCo (`mujoco.batch.Batch`)."""

OPTIONAL_BACKENDS: dict[str, tuple[str, str, str]] = {
    "warp": ("oscar.sim.mujoco_warp", "MujocoWarpBackend", "oscar-mujoco[gpu]"),
}
"""Backends of optional extras, imported on first use: name -> (module, class, the extra that
installs their dependencies). warp is MuJoCo Warp (GPUs, or Warp's CPU device)."""


def backend_names() -> list[str]:
    """The valid backend names (those of optional extras included, installed or not)."""
    return [*BACKENDS, *OPTIONAL_BACKENDS]


def make_backend(name: str, spec: mujoco.MjSpec, num_envs: int, **options: Any) -> SimBackend:
    """Build N envs of a scene on a named backend.

    Args:
      name: one of `backend_names()`.
      spec: the scene (copied, not modified).
      num_envs: N, at least 1.
      **options: the backend's own constructor options (e.g. `ee_site`, `contact_bodies`,
        `home_qpos`, `nthread` of `MujocoCpuBackend`).

    Raises:
      ValueError: unknown name (the message lists the valid ones).
      ImportError: the backend's optional extra is not installed (the message names it).
    """
    if name in OPTIONAL_BACKENDS and name not in BACKENDS:
        module, cls_name, extra = OPTIONAL_BACKENDS[name]
        try:
            BACKENDS[name] = getattr(importlib.import_module(module), cls_name)
        except ImportError as err:
            raise ImportError(
                f"backend {name!r} needs the optional extra: pip install '{extra}' ({err})"
            ) from None
    try:
        cls = BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; valid: {backend_names()}") from None
    return cls(spec, num_envs, **options)
