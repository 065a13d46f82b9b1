"""The scripted trace expert: it knows the goal path and leads the OSC along it."""

from __future__ import annotations

import math

import torch

from oscar.controllers.rotations import orientation_error
from oscar.tasks.scripted import osc_command
from oscar.tasks.trace.env import TraceEnv


def trace_expert(env: TraceEnv, kp: float = 300.0) -> torch.Tensor:
    """Point the OSC at the next waypoint, led by the goal's velocity.

    The goal of one policy step is p_d = p_next + (kd / kp) v_goal, with v_goal the path's
    finite-difference velocity: the lead cancels a PD's steady lag on a moving target,
    (kd / kp) v = 2 zeta / sqrt(kp) v. Orientation: the shortest rotation to the next goal.
    """
    be = env.backend
    index = env.episode_length_buf.clamp(max=env.task.episode_length - 2)
    rows = torch.arange(env.num_envs, device=env.device)
    now, nxt = env.path_pos[rows, index], env.path_pos[rows, index + 1]
    lead = 2.0 / math.sqrt(kp) * (nxt - now) / env.policy_dt
    delta_pos = nxt + lead - be.ee_pos
    delta_rot = orientation_error(env.path_quat[rows, index + 1], be.ee_quat)
    return osc_command(env, delta_pos, delta_rot, kp=kp)
