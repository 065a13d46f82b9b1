"""oscar-mujoco: OSCAR (data-driven operational space control) on MuJoCo."""

__version__ = "0.1.0"
