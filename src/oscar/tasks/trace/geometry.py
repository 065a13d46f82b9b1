"""The trace scene's fixed placement: where the robot base stands (world frame, m)."""

ROBOT_BASE = (-0.45, 0.0, 1.425)
"""m the trace robot base, world frame (on the stand, 0.45 m behind the paths' centre)."""
