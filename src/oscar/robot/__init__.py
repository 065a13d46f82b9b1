"""The Franka Panda as an MjSpec, and the payloads that hang off its flange."""

from oscar.robot.panda import PandaConfig, build_panda
from oscar.robot.payloads import attach_pitcher, attach_weight

__all__ = ["PandaConfig", "build_panda", "attach_pitcher", "attach_weight"]
