"""Scripted policies that know the task's ground truth: experts for tests, benchmarks and videos.

They emit normalized commands for the OSC family (`osc_fixed`: 6-D, `osc`/`oscar`: 18-D VICES),
so a task's physics and metrics can be checked with a policy that must succeed.
"""

from __future__ import annotations

import math

import torch

from oscar.controllers.osc import OSCController
from oscar.controllers.rotations import orientation_error
from oscar.tasks.trace import TraceEnv


def osc_command(
    env,
    delta_pos: torch.Tensor,
    delta_rot: torch.Tensor,
    kp: float = 300.0,
    damping_ratio: float = 1.0,
) -> torch.Tensor:
    """Normalized OSC command (N, A) for a physical delta pose (m, rad axis-angle), with the
    given stiffness and damping ratio on every axis if the controller is VICES."""
    ctrl = env.controller
    if not isinstance(ctrl, OSCController):
        raise TypeError(f"scripted OSC commands need an OSC-family controller, got {ctrl.name!r}")
    n = env.num_envs
    physical = [delta_pos, delta_rot]
    if ctrl.config.impedance == "variable":
        physical += [
            torch.full((n, 6), kp, dtype=torch.float64),
            torch.full((n, 6), damping_ratio, dtype=torch.float64),
        ]
    return ctrl.normalize_command(torch.cat(physical, dim=-1)).float()


def trace_expert(env: TraceEnv, kp: float = 300.0) -> torch.Tensor:
    """Point the OSC at the next waypoint, led by the goal's velocity.

    The goal of one policy step is p_d = p_next + (kd / kp) v_goal, with v_goal the path's
    finite-difference velocity: the lead cancels a PD's steady lag on a moving target,
    (kd / kp) v = 2 zeta / sqrt(kp) v. Orientation: the shortest rotation to the next goal.
    """
    be = env.backend
    index = env.episode_length_buf.clamp(max=env.task.episode_length - 2)
    rows = torch.arange(env.num_envs)
    now, nxt = env.path_pos[rows, index], env.path_pos[rows, index + 1]
    lead = 2.0 / math.sqrt(kp) * (nxt - now) / env.policy_dt
    delta_pos = nxt + lead - be.ee_pos
    delta_rot = orientation_error(env.path_quat[rows, index + 1], be.ee_quat)
    return osc_command(env, delta_pos, delta_rot, kp=kp)


def rollout_metric(env, policy, episodes: int = 1, key: str = "tracking_error_mm") -> torch.Tensor:
    """Run `policy(env) -> actions` until every env has finished `episodes` episodes; returns
    the metric of the first `episodes` episodes of each env, (N * episodes,)."""
    done_count = torch.zeros(env.num_envs, dtype=torch.long)
    values = []
    with torch.no_grad():
        while (done_count < episodes).any():
            _, _, dones, extras = env.step(policy(env))
            metric = extras["log"].get(f"Metric/{key}")
            if metric is not None:
                ids = dones.nonzero().squeeze(-1)
                keep = done_count[ids] < episodes
                values.append(metric[keep])
                done_count[ids] += 1
    return torch.cat(values)


def random_policy(env) -> torch.Tensor:
    """Uniform random normalized commands."""
    return 2 * torch.rand(env.num_envs, env.num_actions, generator=env.generator) - 1
