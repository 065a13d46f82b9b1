"""What every scripted policy shares: the normalized OSC command of a physical delta pose, and
the random policy.

The experts that know a task's ground truth live with their task (`oscar.tasks.trace.expert`,
`oscar.tasks.push.expert`, `oscar.tasks.pour.expert`); they emit normalized commands for the
OSC family (`osc_fixed`: 6-D, `osc`/`oscar`: 18-D VICES), so that a task's physics and metrics
can be checked with a policy that must succeed (`oscar.tasks.episodes.run_episodes`).
"""

from __future__ import annotations

from typing import Any

import torch

from oscar.controllers.osc import OSCController


def osc_command(
    env: Any,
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
            torch.full((n, 6), kp, dtype=torch.float64, device=env.device),
            torch.full((n, 6), damping_ratio, dtype=torch.float64, device=env.device),
        ]
    return ctrl.normalize_command(torch.cat(physical, dim=-1)).float()


def random_policy(env: Any) -> torch.Tensor:
    """Uniform random normalized commands, drawn from the env's generator (on the CPU) and moved
    to the env's device."""
    u = torch.rand(env.num_envs, env.num_actions, generator=env.generator)
    return (2 * u - 1).to(env.device)
