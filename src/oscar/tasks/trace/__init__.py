"""Path tracing: config and distributions (`config`), goal paths (`paths`), the robot base's
placement (`geometry`), scene (`scene`), the env (`env`) and the scripted expert (`expert`)."""

from oscar.tasks.trace.config import TraceTaskConfig, trace_config
from oscar.tasks.trace.env import TraceEnv
from oscar.tasks.trace.expert import trace_expert
from oscar.tasks.trace.geometry import ROBOT_BASE

__all__ = ["ROBOT_BASE", "TraceEnv", "TraceTaskConfig", "trace_config", "trace_expert"]
