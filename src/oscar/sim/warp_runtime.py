"""MuJoCo Warp for the warp backend: its import (naming the extra that installs it), the Warp
device of a torch-style device name, and the backend's own kernels (sensor columns gathered,
scattered and flagged per world).

Every kernel runs over (worlds, columns): `src` and `out` are (N, ncolumns) float32 arrays of
MuJoCo Warp's data (e.g. `sensordata`), `index` the int32 columns.
"""

from __future__ import annotations

try:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no banner and module-load lines, warnings kept
    import mujoco_warp as mjw
except ImportError as err:  # the optional extra
    raise ImportError(
        "the warp backend needs MuJoCo Warp: pip install 'oscar-mujoco[gpu]'"
    ) from err

import torch


@wp.kernel
def gather_columns(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    out: wp.array2d(dtype=wp.float32),
):
    """out[w, i] = src[w, index[i]]."""
    world, i = wp.tid()
    out[world, i] = src[world, index[i]]


@wp.kernel
def scatter_columns(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    out: wp.array2d(dtype=wp.float32),
):
    """out[w, index[i]] = src[w, i]."""
    world, i = wp.tid()
    out[world, index[i]] = src[world, i]


@wp.kernel
def flag_nonzero(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    flags: wp.array(dtype=wp.bool),
):
    """flags[w] = True where src[w, index[i]] != 0 for some i."""
    world, i = wp.tid()
    if src[world, index[i]] != 0.0:
        flags[world] = True


@wp.kernel
def clear_flags(first: wp.array(dtype=wp.bool), second: wp.array(dtype=wp.bool)):
    world = wp.tid()
    first[world] = False
    second[world] = False


def warp_device(device: str | torch.device | None) -> wp.context.Device:
    """The Warp device of a torch-style device name; None picks CUDA where there is one."""
    if device is None:
        return wp.get_preferred_device()
    name = str(device)
    if name == "cuda":
        name = "cuda:0"
    try:
        return wp.get_device(name)
    except Exception as err:  # Warp raises a bare RuntimeError/ValueError for unknown devices
        devices = [str(d) for d in wp.get_devices()]
        raise ValueError(f"no Warp device {name!r}; devices: {devices}") from err


__all__ = [
    "clear_flags",
    "flag_nonzero",
    "gather_columns",
    "mjw",
    "scatter_columns",
    "warp_device",
    "wp",
]
