"""Simulator backends by name (`EnvConfig.backend`)."""

from __future__ import annotations

import functools
import importlib
import re
from typing import Any

import mujoco
import torch

from oscar.errors import UserError
from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend

BACKENDS: dict[str, type[SimBackend]] = {"cpu": MujocoCpuBackend}
"""Registry: name -> backend class. cpu is threaded C MuJoCo (`mujoco.batch.Batch`)."""

OPTIONAL_BACKENDS: dict[str, tuple[str, str, str]] = {
    "warp": ("oscar.sim.mujoco_warp", "MujocoWarpBackend", "oscar-mujoco[gpu]"),
}
"""Backends of optional extras, imported on first use: name -> (module, class, the extra that
installs their dependencies). warp is MuJoCo Warp (GPUs, or Warp's CPU device)."""


FIXED_DEVICE: dict[str, str] = {"cpu": "cpu"}
"""Backends that run on one device only: name -> that device. The others take a `device`
option (warp: "cuda", "cuda:<index>" or "cpu", Warp's CPU device)."""

DEVICE_CHOICES = ("cpu", "cuda", "cuda:<index>")
"""The forms a device name takes."""


def backend_names() -> list[str]:
    """The valid backend names (those of optional extras included, installed or not)."""
    return list(dict.fromkeys([*BACKENDS, *OPTIONAL_BACKENDS]))  # a loaded extra is in both


@functools.cache
def cuda_available() -> bool:
    """Whether the warp backend can run on a GPU here: torch is a CUDA build that sees a GPU,
    and MuJoCo Warp is installed and Warp finds a CUDA device. Warp is imported only when torch
    sees a GPU."""
    if not torch.cuda.is_available():
        return False
    try:
        import warp
    except ImportError:
        return False
    return bool(warp.is_cuda_available())


def default_backend() -> str:
    """The backend for runs at the paper's scale: warp where `cuda_available()`, else cpu."""
    return "warp" if cuda_available() else "cpu"


def backend_device(name: str, device: str | torch.device | None = None) -> torch.device:
    """The torch device a named backend runs on when asked for `device`.

    Args:
      name: one of `backend_names()`.
      device: "cpu", "cuda" or "cuda:<index>"; None for the backend's default (cpu: the CPU;
        warp: the first GPU where `cuda_available()`, else Warp's CPU device).

    Raises:
      UserError: (a ValueError) an unknown backend or device name, a backend whose optional
        extra is not installed, a device the backend cannot run on, or a GPU that is not there;
        each message is one line naming the valid choices (or the extra).
    """
    if name not in backend_names():
        raise UserError(f"unknown backend {name!r}; valid: {backend_names()}")
    try:
        backend_class(name)
    except ImportError as err:
        raise UserError(str(err)) from None
    if device is not None and not isinstance(device, torch.device):
        if not re.fullmatch(r"cpu|cuda(:\d+)?", str(device)):
            raise UserError(f"unknown device {device!r}; valid: {list(DEVICE_CHOICES)}")
        device = torch.device(device)
    fixed = FIXED_DEVICE.get(name)
    if fixed is not None:
        if device is not None and device.type != fixed:
            raise UserError(
                f"the {name} backend runs on device {fixed!r} only, not "
                f"{str(device)!r}; valid backends for a GPU: "
                f"{[b for b in backend_names() if b not in FIXED_DEVICE]}"
            )
        return torch.device(fixed)
    if device is None:
        return torch.device("cuda", 0) if cuda_available() else torch.device("cpu")
    if device.type == "cuda":
        if not cuda_available():
            raise UserError(
                f"device {str(device)!r} is not available: no CUDA GPU that both "
                "torch and Warp see; valid here: ['cpu']"
            )
        index = 0 if device.index is None else device.index
        if index >= torch.cuda.device_count():
            valid = ["cpu", *(f"cuda:{i}" for i in range(torch.cuda.device_count()))]
            raise UserError(f"device {str(device)!r} is not available; valid here: {valid}")
        return torch.device("cuda", index)
    return device


def make_backend(
    name: str,
    spec: mujoco.MjSpec,
    num_envs: int,
    device: str | torch.device | None = None,
    **options: Any,
) -> SimBackend:
    """Build N envs of a scene on a named backend.

    Args:
      name: one of `backend_names()`.
      spec: the scene (copied, not modified).
      num_envs: N, at least 1.
      device: where the envs run (`backend_device`; None: the backend's default).
      **options: the backend's own constructor options (e.g. `ee_site`, `contact_bodies`,
        `home_qpos`, `nthread` of `MujocoCpuBackend`).

    Raises:
      ValueError: unknown name or device (the message lists the valid ones).
      ImportError: the backend's optional extra is not installed (the message names it).
    """
    cls = backend_class(name)
    resolved = backend_device(name, device)
    if name not in FIXED_DEVICE:
        options["device"] = resolved
    return cls(spec, num_envs, **options)


def backend_class(name: str) -> type[SimBackend]:
    """The class of a named backend, importing an optional one on first use.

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
        return BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; valid: {backend_names()}") from None
