"""oscar-mujoco: OSCAR (data-driven operational space control) on MuJoCo."""

import os as _os

# Offscreen rendering without a display: EGL (Mesa renders on the CPU where there is no GPU).
# MuJoCo reads this when it is first imported, so it is set here, before any oscar module
# imports mujoco; an explicit MUJOCO_GL always wins.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
