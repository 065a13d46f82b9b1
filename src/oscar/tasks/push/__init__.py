"""Puck pushing: config and distributions (`config`), geometry (`geometry`), scene (`scene`), the
env (`env`) and the scripted pusher (`expert`)."""

from oscar.tasks.push.config import PushTaskConfig, push_config
from oscar.tasks.push.env import PushEnv
from oscar.tasks.push.expert import PushExpert, PushExpertConfig
from oscar.tasks.push.geometry import (
    ARM_BODIES,
    ROBOT_BASE,
    TILE_HALF_HEIGHT,
    goal_platform_pos,
    sample_bend_paths,
    tile_centers,
)

__all__ = [
    "ARM_BODIES",
    "ROBOT_BASE",
    "TILE_HALF_HEIGHT",
    "PushEnv",
    "PushExpert",
    "PushExpertConfig",
    "PushTaskConfig",
    "goal_platform_pos",
    "push_config",
    "sample_bend_paths",
    "tile_centers",
]
