"""The scripted pusher: an OSC policy that knows the sampled path (tests, benchmarks, videos).

It is stateful (each env's leg, mode and push boost): make one `PushExpert` per env and call it
as the policy, `expert(env) -> actions`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from oscar.controllers.rotations import orientation_error, quat_from_rotvec, quat_mul
from oscar.tasks.push.env import PushEnv
from oscar.tasks.push.geometry import WEIGHT_HALF
from oscar.tasks.scripted import osc_command

MOVE, DESCEND, PUSH = 0, 1, 2
"""The pusher's modes: move above the spot behind the puck, descend there, push."""


@dataclass(frozen=True)
class PushExpertConfig:
    """The scripted pusher's gains, distances and thresholds (m, s, rad)."""

    kp: float = 300.0
    """1/s^2 the VICES command's stiffness on every axis, critically damped (`osc_fixed` keeps
    its own gains)."""
    lead: float = 0.04
    """m at most this far inside the puck, along the push direction, lies the weight's goal."""
    lead_gain: float = 0.5
    """Near a leg's end the lead is lead_gain * remaining + lead_offset (so the puck stops on
    the tile), clamped to [min_lead, lead]."""
    lead_offset: float = 0.01
    """m see `lead_gain`."""
    min_lead: float = -0.01
    """m the smallest lead (negative: the goal stays short of the puck)."""
    lookahead: float = 0.08
    """m the push direction points from the puck to this far ahead on the leg's line."""
    leg_done: float = 0.008
    """m a leg is done when the puck is less than this short of its end; a puck further from the
    end than this that barely moves counts as stuck."""
    line_setback: float = 0.03
    """m the first (sideways) leg runs this far behind the start platform's front edge."""
    goal_overshoot: float = 0.05
    """m the last leg ends a tile plus this past the last tile, on the goal platform."""
    push_clearance: float = 0.004
    """m the weight's bottom above the puck's support while descending and pushing."""
    lift_clearance: float = 0.025
    """m the weight's bottom above the puck's top while moving over it."""
    standoff: float = 0.025
    """m the gap between the weight and the puck at the spot behind the puck."""
    over_tolerance: float = 0.012
    """m xy distance to the spot behind the puck at which the weight descends."""
    low_margin: float = 0.01
    """m the weight counts as low when more than this below its moving height."""
    lift_radius: float = 0.06
    """m a low weight within the touching distance plus this of the puck (xy) lifts first."""
    descend_tolerance: float = 0.006
    """m height error at which descending turns into pushing."""
    stuck_speed: float = 0.08
    """m/s a pushed puck slower than this is stuck."""
    boost_rate: float = 0.002
    """m per step the push goes deeper while the puck is stuck."""
    boost_decay: float = 0.004
    """m per step the extra depth decays otherwise."""
    max_boost: float = 0.08
    """m the largest extra depth (the OSC's reach)."""
    lost_margin: float = 0.25
    """The puck slid off the weight's face when its lateral offset exceeds the face's half width
    plus this fraction of its radius (or it is behind the weight)."""
    push_step: float = 0.1
    """m the largest goal offset per policy step while pushing."""
    move_step: float = 0.08
    """m the largest goal offset per policy step otherwise."""
    max_yaw: float = 0.7
    """rad the largest yaw of the weight toward the push direction."""


class PushExpert:
    """A scripted OSC pusher that knows the sampled path.

    It pushes the puck along four straight legs: sideways on the start platform onto the start
    column's line, forward along the column to the bend row's tile, sideways along the bend
    row, forward over the last row onto the goal platform. For each leg it lifts the weight,
    moves behind the puck (relative to the leg's direction), lowers it to just above the path
    (its bottom `push_clearance` over the puck's support) and pushes:

    - steering: the push direction u points from the puck to a point `lookahead` ahead on the
      leg's line, so a puck that drifts sideways is steered back; the weight is yawed so that
      its face is normal to u (a flat face pushes along its normal whatever the offset);
    - force: the weight's goal is `lead` inside the puck along u (less near the leg's end, so
      that the puck stops on the tile); a puck that barely moves is pushed deeper (up to
      `max_boost` more, the OSC's reach), the pusher's answer to heavy, high-friction pucks;
    - a puck that slid off the weight's face is approached again.

    The tool points straight down (the default pose's tool is tilted 18 deg about y). The
    numbers are a `PushExpertConfig`.
    """

    def __init__(self, env: PushEnv, config: PushExpertConfig | None = None):
        self.config = config or PushExpertConfig()
        n, dev = env.num_envs, env.device
        self.leg = torch.zeros(n, dtype=torch.long, device=dev)
        """(N,) the leg each env pushes along (0 to 3)."""
        self.mode = torch.full((n,), MOVE, dtype=torch.long, device=dev)
        """(N,) MOVE, DESCEND or PUSH."""
        self.side = torch.zeros(n, dtype=torch.float64, device=dev)
        """(N,) +-1 the first leg's direction in y."""
        self.boost = torch.zeros(n, dtype=torch.float64, device=dev)
        """(N,) m extra push depth of a stuck puck."""
        self._prev = env.backend.body_pos("puck").clone()
        # tool pointing straight down, faces along x and y: 180 deg about y (the default pose's
        # orientation is this, tilted by 18 deg about y)
        self.quat = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64, device=dev)

    def legs(self, env: PushEnv) -> tuple[torch.Tensor, torch.Tensor]:
        """Each env's legs: end points (N, 4, 3) and unit directions (N, 4, 3), world frame."""
        t, c = env.task, self.config
        n, rows = env.num_envs, torch.arange(env.num_envs, device=env.device)
        first, last = env.tile_pos[:, 0], env.tile_pos[:, -1]
        # the bend row's first cell ends the first column run, its last one the bend
        corner_index = (env.cells[:, :, 1] == env.cells[:, :1, 1]).sum(dim=1) - 1
        corner = env.tile_pos[rows, corner_index]
        turn = env.tile_pos[rows, corner_index + t.bend_size]
        x_dir = env.path_dir.expand(n, 3)
        y_dir = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64, device=env.device)
        # on the start platform, behind its edge, in line with the start column
        line = first - (0.5 * t.path_width + c.line_setback) * x_dir
        line_dir = self.side[:, None] * y_dir
        bend_dir = torch.sign(turn[:, 1] - corner[:, 1])[:, None] * y_dir
        goal = last + (t.path_width + c.goal_overshoot) * x_dir
        ends = torch.stack((line, corner, turn, goal), dim=1)
        dirs = torch.stack((line_dir, x_dir, bend_dir, x_dir), dim=1)
        return ends, dirs

    def __call__(self, env: PushEnv) -> torch.Tensor:
        """(N, A) the normalized OSC command of this step: `pose_delta`'s delta pose with the
        config's stiffness, critically damped (`oscar.tasks.scripted.osc_command`, which clips
        to the policy's bounds)."""
        return osc_command(env, *self.pose_delta(env), kp=self.config.kp)

    def pose_delta(self, env: PushEnv) -> tuple[torch.Tensor, torch.Tensor]:
        """This step's physical delta pose, before any clipping: (N, 3) m position delta and
        (N, 3) rad axis-angle rotation delta, world frame. Advances the pusher's state (call it
        once per step, as `__call__` does)."""
        be, c = env.backend, self.config
        n, rows = env.num_envs, torch.arange(env.num_envs, device=env.device)
        fresh = env.episode_length_buf == 0
        self.leg[fresh], self.mode[fresh], self.boost[fresh] = 0, MOVE, 0.0
        line_y = env.tile_pos[:, 0, 1]
        self.side[fresh] = torch.sign(line_y - be.body_pos("puck")[:, 1])[fresh]
        ends, dirs = self.legs(env)
        puck, ee = be.body_pos("puck"), be.ee_pos
        self._prev[fresh] = puck[fresh]
        speed = (puck - self._prev).norm(dim=-1) / env.policy_dt
        self._prev = puck.clone()
        r, h = env.puck_radius, env.puck_half_height
        contact = r + WEIGHT_HALF[0]  # weight centre to puck centre when touching
        # a leg is done when the puck has reached its end; a degenerate sideways leg too
        for _ in range(2):
            end, e = ends[rows, self.leg], dirs[rows, self.leg]
            remaining = ((end - puck) * e).sum(-1)
            done = (remaining < c.leg_done) | (e.norm(dim=-1) < 0.5)
            done &= self.leg < 3
            self.leg += done.long()
            self.mode[done] = MOVE
        end, e = ends[rows, self.leg], dirs[rows, self.leg]
        remaining = ((end - puck) * e).sum(-1)
        # aim at a point `lookahead` ahead on the leg's line
        on_line = end - remaining[:, None] * e
        aim = on_line + c.lookahead * e - puck
        aim[:, 2] = 0.0
        u = aim / aim.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        surface = puck[:, 2] - h
        z_push = surface + WEIGHT_HALF[2] + c.push_clearance
        z_high = surface + WEIGHT_HALF[2] + 2 * h + c.lift_clearance
        behind = puck - (contact + c.standoff)[:, None] * u
        goal = ee.clone()
        # move: up, then over the spot behind the puck
        rel = ee - behind
        xy_far = rel[:, :2].norm(dim=-1) > c.over_tolerance
        low = ee[:, 2] < z_high - c.low_margin
        move = self.mode == MOVE
        lift = move & xy_far & low & ((ee - puck)[:, :2].norm(dim=-1) < contact + c.lift_radius)
        goal[:, 2] = torch.where(move, z_high, goal[:, 2])
        go = move & ~lift
        goal[go, :2] = behind[go, :2]
        self.mode[move & ~xy_far] = DESCEND
        # descend behind the puck
        descend = self.mode == DESCEND
        goal[descend, :2] = behind[descend, :2]
        goal[descend, 2] = z_push[descend]
        self.mode[descend & ((ee[:, 2] - z_push).abs() < c.descend_tolerance)] = PUSH
        # push: the weight's goal inside the puck by `lead`, less near the leg's end
        push = self.mode == PUSH
        # a puck that does not move is pushed harder, up to the controller's reach
        stuck = push & (speed < c.stuck_speed) & (remaining > c.leg_done)
        self.boost = torch.where(
            stuck, self.boost + c.boost_rate, self.boost - c.boost_decay
        ).clamp(0.0, c.max_boost)
        lead = (c.lead_gain * remaining + c.lead_offset).clamp(c.min_lead, c.lead) + self.boost
        target = puck - (contact - lead)[:, None] * u
        goal[push, :2] = target[push, :2]
        goal[push, 2] = z_push[push]
        # a puck that slid off the weight's face: approach again
        side = (puck - ee)[:, :2]
        lateral = (side[:, 0] * u[:, 1] - side[:, 1] * u[:, 0]).abs()
        off_face = lateral > WEIGHT_HALF[0] + c.lost_margin * r
        lost = push & (off_face | ((side * u[:, :2]).sum(-1) < 0))
        self.mode[lost] = MOVE
        fallen = env.fell()
        goal[fallen] = ee[fallen]
        delta = goal - ee
        norm = delta.norm(dim=-1, keepdim=True)
        reach = torch.where(push, c.push_step, c.move_step)[:, None]
        delta = delta * (reach / torch.maximum(norm, reach))
        # turn the weight so that its face pushes along u: the face's normal is the contact's
        yaw = torch.atan2(e[:, 0] * u[:, 1] - e[:, 1] * u[:, 0], (e[:, :2] * u[:, :2]).sum(-1))
        yaw = yaw.clamp(-c.max_yaw, c.max_yaw)
        turn = torch.zeros(n, 3, dtype=torch.float64, device=env.device)
        turn[:, 2] = yaw
        goal_quat = quat_mul(quat_from_rotvec(turn), self.quat.expand(n, 4))
        return delta, orientation_error(goal_quat, be.ee_quat)
