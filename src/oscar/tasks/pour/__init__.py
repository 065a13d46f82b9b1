"""Cup pouring: config and distributions (`config`), the cup and the balls (`cup`), scene
(`scene`), the env (`env`) and the scripted pour (`expert`)."""

from oscar.tasks.pour.config import PourTaskConfig, pour_config
from oscar.tasks.pour.env import PourEnv
from oscar.tasks.pour.expert import (
    hold_expert,
    miss_offset,
    offset_expert,
    pour_expert,
    pour_reference,
)
from oscar.tasks.pour.scene import ROBOT_BASE, TABLE_HALF, TABLE_POS, TABLE_TOP

__all__ = [
    "ROBOT_BASE",
    "TABLE_HALF",
    "TABLE_POS",
    "TABLE_TOP",
    "PourEnv",
    "PourTaskConfig",
    "hold_expert",
    "miss_offset",
    "offset_expert",
    "pour_config",
    "pour_expert",
    "pour_reference",
]
