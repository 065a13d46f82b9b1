"""The scripted pour: an OSC policy that knows the cup, and its variants (hold, pour beside)."""

from __future__ import annotations

import math

import torch

from oscar.controllers.rotations import (
    orientation_error,
    quat_from_rotvec,
    quat_mul,
    quat_to_matrix,
)
from oscar.tasks.pour.env import PourEnv
from oscar.tasks.scripted import osc_command


def _smoothstep(s: torch.Tensor) -> torch.Tensor:
    s = s.clamp(0.0, 1.0)
    return s * s * (3 - 2 * s)


def pour_reference(
    env: PourEnv,
    step: torch.Tensor,
    offset: tuple[float, float] | torch.Tensor = (0.0, 0.0),
    clearance: float = 0.07,
    pre_tilt: float = 0.35,
    tilt: float = 1.9,
    move_steps: int = 45,
    tilt_steps: int = 55,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The expert's reference pitcher pose at episode step `step` (N,): site position (N, 3) m
    and orientation (N, 4).

    Move (steps 0 to `move_steps`, smoothly): the mouth goes from where it starts to
    `clearance` above the cup's rim over the cup's centre plus `offset` (x, y), the orientation
    from the start's to the default pose's tilted by `pre_tilt` rad about world +y (mouth down;
    the mouth stays above horizontal, so nothing pours yet). Lowering the pitcher at a fixed
    orientation would drive joint 6 into its upper limit (the default pose has it 0.41 rad
    below); the pre-tilt lowers it. Pour (the next `tilt_steps`): tilt on to `tilt` rad about
    the fixed mouth. Then hold.
    """
    t = env.task
    n = env.num_envs
    cup_pos, _ = env.cup_pose()
    target = cup_pos.clone()
    target[:, :2] += torch.as_tensor(offset, dtype=torch.float64).to(env.device)
    target[:, 2] += env.cup_height + clearance
    half = torch.tensor([0.0, 0.0, t.pitcher_height / 2], dtype=torch.float64, device=env.device)
    start_mouth = env.pitcher_start_pos + quat_to_matrix(env.pitcher_start_quat) @ half
    s_move = _smoothstep(step.double() / move_steps)[:, None]
    s_tilt = _smoothstep((step.double() - move_steps) / tilt_steps)[:, None]
    home = env.pitcher_home_quat.expand(n, 4)
    to_home = orientation_error(home, env.pitcher_start_quat)
    base = quat_mul(quat_from_rotvec(s_move * to_home), env.pitcher_start_quat)
    angle = pre_tilt * s_move + (tilt - pre_tilt) * s_tilt
    y_axis = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64, device=env.device)
    quat = quat_mul(quat_from_rotvec(angle * y_axis), base)
    mouth = start_mouth + s_move * (target - start_mouth)
    return mouth - quat_to_matrix(quat) @ half, quat


def pour_expert(
    env: PourEnv,
    offset: tuple[float, float] | torch.Tensor = (0.0, 0.0),
    kp: float = 300.0,
    **reference: float,
) -> torch.Tensor:
    """Scripted pour for the OSC family: follow `pour_reference` (over the cup, then tilt),
    led by the reference's velocity as `trace_expert` does. `offset` (x, y) m, or (N, 2), moves
    the pour point off the cup's centre (`miss_offset`: a miss)."""
    step = env.episode_length_buf
    pos0, quat0 = pour_reference(env, step, offset, **reference)
    pos1, quat1 = pour_reference(env, step + 1, offset, **reference)
    lead = 2.0 / math.sqrt(kp) / env.policy_dt
    goal_pos = pos1 + lead * (pos1 - pos0)
    goal_quat = quat_mul(quat_from_rotvec(lead * orientation_error(quat1, quat0)), quat1)
    be = env.backend
    return osc_command(env, goal_pos - be.ee_pos, orientation_error(goal_quat, be.ee_quat), kp=kp)


def miss_offset(env: PourEnv, distance: float = 0.2) -> torch.Tensor:
    """(N, 2) m pour-point offsets `distance` beside each cup, toward the table's centre line
    (y), so that the balls land on the table."""
    cup_pos, _ = env.cup_pose()
    side = torch.where(cup_pos[:, 1] > 0, -1.0, 1.0).double()
    return torch.stack((torch.zeros_like(side), distance * side), dim=-1)


def hold_expert(env: PourEnv, kp: float = 300.0) -> torch.Tensor:
    """Hold the pitcher at the episode's start pose (OSC family)."""
    be = env.backend
    return osc_command(
        env,
        env.pitcher_start_pos - be.ee_pos,
        orientation_error(env.pitcher_start_quat, be.ee_quat),
        kp=kp,
    )


def offset_expert(env: PourEnv) -> torch.Tensor:
    """The scripted pour aimed 0.2 m beside each cup (`miss_offset`): every ball should miss."""
    return pour_expert(env, offset=miss_offset(env))
