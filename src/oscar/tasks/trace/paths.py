"""Batched goal paths for path tracing: circles, squares, straight segments with pauses, and a
long cursive stroke.

A path is a goal pose for every policy step of an episode, sampled per env at reset:
positions (n, L, 3) in m (world frame), orientations (n, L, 4) as unit quaternions (w, x, y, z),
and a per-step reward scale (n, L) (0.1 on the cursive path's lead-in and lead-out, else 1).
Precomputing the whole episode makes the per-step goal a single gather. Each path also keeps
the parameters drawn for it (`Path.params`: centre, size, plane, tilt, orientation noise), so
that an evaluation can record what each episode traced.

Numbers are the original OSCAR's (`docs/oscar-original.md` sections 2.1 and 2.4). In
this project's frames a tool pointing straight down is `TOOL_DOWN`, a half turn about world y:
the flange orientation at the task default poses (the original's half turn about x is the same
pose in its hand frame, which is yawed by a half turn against ours).

Randomization common to all paths: the centre is displaced by a uniform magnitude in
[-center_pos_noise, center_pos_noise] along a random unit direction, and the orientation is
TOOL_DOWN turned by an axis-angle of uniform magnitude in [-center_rot_noise, center_rot_noise]
about a random unit axis (world frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from oscar.controllers.rotations import quat_from_rotvec, quat_mul

TOOL_DOWN = (0.0, 0.0, 1.0, 0.0)
"""(w, x, y, z) the flange pointing down, its x axis toward the robot base."""


@dataclass
class Path:
    """Goal poses of n envs over L policy steps."""

    pos: torch.Tensor
    """(n, L, 3) m goal positions, world frame."""
    quat: torch.Tensor
    """(n, L, 4) goal orientations (w, x, y, z)."""
    reward_scale: torch.Tensor
    """(n, L) reward multiplier per step."""
    params: dict[str, torch.Tensor] = field(default_factory=dict)
    """The parameters drawn for each path, by name, (n, ...) float64 each, world frame:
    `center` (n, 3) m the displaced centre (the stroke's bounding-box centre; for segments the
    centre of the box their ends are drawn from, and their first point); `rot_noise` (n,) rad
    the angle of the goal orientation's noise about tool-down; planar paths also `normal`
    (n, 3) the unit normal of the tilted drawing plane and `tilt` (n,) rad its tilt; and the
    size of each family: a circle's `radius` (n,) m, a square's `half_size` (n,) m, the
    cursive stroke's `width` and `height` (n,) m."""


@dataclass
class CircleConfig:
    """Circles of random radius, plane and tilt (the `trace` train distribution)."""

    center: tuple[float, float, float] = (0.0, 0.0, 1.5)
    """m nominal centre, world frame (0.45 m in front of the trace robot base, 7.5 cm above)."""
    center_pos_noise: float = 0.1
    """m largest centre displacement."""
    center_rot_noise: float = 0.25
    """rad largest orientation noise."""
    radius: float = 0.25
    """m mean radius."""
    radius_noise: float = 0.1
    """m the radius is uniform in radius +- radius_noise."""
    randomize_axes: bool = True
    """Draw the circle's plane as a random permutation of the world axes (else the y-z plane)."""
    tilt_noise: float = 0.785
    """rad the circle is turned by U(-tilt_noise, tilt_noise) about its first in-plane axis."""
    steps_per_loop: int = 300
    """Policy steps per revolution (6 s at 50 Hz); it starts at the top, counter-clockwise."""


@dataclass
class SquareConfig:
    """Squares in the y-z plane (the `trace` zero-shot distribution)."""

    center: tuple[float, float, float] = (0.0, 0.1, 1.5)
    """m nominal centre."""
    center_pos_noise: float = 0.05
    """m largest centre displacement."""
    center_rot_noise: float = 0.025
    """rad largest orientation noise."""
    half_size: float = 0.2
    """m mean half side length."""
    half_size_noise: float = 0.1
    """m the half side is uniform in half_size +- half_size_noise."""
    tilt_noise: float = 0.1
    """rad tilt about the square's first in-plane axis."""
    steps_per_loop: int = 150
    """Policy steps per loop; it starts at the middle of the top side, counter-clockwise."""


@dataclass
class StraightConfig:
    """Straight segments between random poses, each followed by a pause (pretraining)."""

    center: tuple[float, float, float] = (0.0, 0.0, 1.5)
    """m nominal centre; segment ends are uniform in a box around it."""
    center_pos_noise: float = 0.1
    """m largest centre displacement."""
    center_rot_noise: float = 0.25
    """rad largest orientation noise of the centre pose."""
    extent: tuple[float, float, float] = (0.3, 0.3, 0.3)
    """m half-extents of the box the segment ends are drawn from."""
    segment_steps: tuple[int, int] = (100, 50)
    """(mean, half-range) policy steps of one segment, uniform integer."""
    pause_steps: tuple[int, int] = (10, 5)
    """(mean, half-range) policy steps of the pause after it."""
    rot_magnitude: float = 0.785
    """rad largest tilt of a segment end's orientation: the axis-angle (0, m cos a, m sin a),
    m ~ U(-rot_magnitude, rot_magnitude), a ~ U(0, pi), applied to the centre pose."""


@dataclass
class CursiveConfig:
    """A long single-stroke cursive path (the `trace` finetune distribution).

    The original traces the word "robot" from an SVG file we do not have. This is a procedural
    stand-in of the same size and timing: a looping trochoid stroke of five letter-loops whose
    heights follow r, o, b, o, t (0.5, 0.55, 1.0, 0.55, 0.85 of the height), joined smoothly,
    one loop at each letter's peak, resampled at constant speed. Drawn in the y-z plane as seen from behind the robot.
    """

    center: tuple[float, float, float] = (0.0, 0.1, 1.5)
    """m nominal centre of the stroke's bounding box."""
    center_pos_noise: float = 0.01
    """m largest centre displacement."""
    center_rot_noise: float = 0.01
    """rad largest orientation noise."""
    size: tuple[float, float] = (0.8, 0.4)
    """m width (along world y) and height (along z) of the bounding box."""
    size_noise: tuple[float, float] = (0.01, 0.01)
    """m uniform noise on width and height."""
    tilt_noise: float = 0.1
    """rad tilt of the drawing plane about its horizontal axis."""
    path_steps: int = 500
    """Policy steps to draw the stroke."""
    pre_steps: int = 50
    """Steps holding at the stroke's first point before drawing."""
    post_steps: int = 50
    """Steps after drawing, with the goal at `post_point`."""
    post_point: tuple[float, float, float] = (0.05, 0.05, 1.7)
    """m goal of the lead-out."""
    lead_reward_scale: float = 0.1
    """Reward multiplier during the lead-in and lead-out."""
    letter_heights: tuple[float, ...] = (0.5, 0.55, 1.0, 0.55, 0.85)
    """Relative heights of the letter loops."""


PathConfig = CircleConfig | SquareConfig | StraightConfig | CursiveConfig


@dataclass
class Workspace:
    """The region a tool-down Panda flange can track well; paths leaving it are resampled.

    The original samples circles and squares whose far or near parts the arm cannot reach with
    the tool pointing down (up to 0.85 m from the shoulder, or 0.1 m in front of the base, where
    joints 2, 4, 6 and 7 hit their limits); every controller then fails alike there, which says
    nothing about the controllers. We keep the original's ranges and redraw such samples.
    """

    base: tuple[float, float, float] = (-0.45, 0.0, 1.425)
    """m robot base, world frame."""
    shoulder_height: float = 0.333
    """m height of joint 2 above the base."""
    max_reach: float = 0.75
    """m largest distance of a goal from the shoulder."""
    min_radial: float = 0.25
    """m smallest horizontal distance of a goal from the base's vertical axis."""

    def contains(self, pos: torch.Tensor) -> torch.Tensor:
        """(n,) whether all points of each path (n, L, 3) lie in the workspace."""
        base = torch.tensor(self.base, dtype=pos.dtype)
        rel = pos - base
        shoulder = rel - torch.tensor([0.0, 0.0, self.shoulder_height], dtype=pos.dtype)
        reach_ok = shoulder.norm(dim=-1) <= self.max_reach
        radial_ok = rel[..., :2].norm(dim=-1) >= self.min_radial
        return (reach_ok & radial_ok).all(dim=-1)


def sample_paths(
    config: PathConfig,
    num: int,
    length: int,
    generator: torch.Generator,
    workspace: Workspace | None = None,
    max_rounds: int = 100,
) -> Path:
    """Sample `num` paths of `length` policy steps.

    Args:
      config: which path family, with its ranges.
      num: number of envs n.
      length: policy steps L of the episode.
      generator: torch RNG (CPU).
      workspace: if given, paths leaving it are redrawn (all their parameters).
      max_rounds: give up (ValueError) if some path is still outside after this many redraws.

    Returns:
      The paths, float64 on the CPU.
    """
    path = _sample(config, num, length, generator)
    if workspace is None:
        return path
    for _ in range(max_rounds):
        bad = (~workspace.contains(path.pos)).nonzero().squeeze(-1)
        if bad.numel() == 0:
            return path
        redraw = _sample(config, bad.numel(), length, generator)
        path.pos[bad], path.quat[bad], path.reward_scale[bad] = (
            redraw.pos,
            redraw.quat,
            redraw.reward_scale,
        )
        for name, value in redraw.params.items():
            path.params[name][bad] = value
    raise ValueError(
        f"{type(config).__name__} rarely fits the workspace {workspace}: widen it or shrink the paths"
    )


def _sample(config: PathConfig, num: int, length: int, generator: torch.Generator) -> Path:
    if length < 1 or num < 0:
        raise ValueError(f"need length >= 1 and num >= 0, got length={length}, num={num}")
    samplers = {
        CircleConfig: _circle,
        SquareConfig: _square,
        StraightConfig: _straight,
        CursiveConfig: _cursive,
    }
    sampler = samplers.get(type(config))
    if sampler is None:
        valid = [c.__name__ for c in samplers]
        raise TypeError(f"unknown path config {type(config).__name__}; valid: {valid}")
    return sampler(config, num, length, generator)


# -- random pieces -------------------------------------------------------------------------
def _uniform(shape: tuple[int, ...], low: float, high: float, gen: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(shape, generator=gen, dtype=torch.float64)


def _unit_vectors(n: int, gen: torch.Generator) -> torch.Tensor:
    v = torch.randn(n, 3, generator=gen, dtype=torch.float64)
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _noisy_center(center, pos_noise: float, rot_noise: float, n: int, gen: torch.Generator):
    """(n, 3) m displaced centres, (n, 4) noisy tool-down orientations and the parameters
    drawn: `center` and `rot_noise` (n,) rad, the noise rotation's angle."""
    c = torch.tensor(center, dtype=torch.float64)
    c = c + _uniform((n, 1), -pos_noise, pos_noise, gen) * _unit_vectors(n, gen)
    rotvec = _uniform((n, 1), -rot_noise, rot_noise, gen) * _unit_vectors(n, gen)
    down = torch.tensor(TOOL_DOWN, dtype=torch.float64).expand(n, 4)
    params = {"center": c.clone(), "rot_noise": rotvec.norm(dim=-1)}
    return c, quat_mul(quat_from_rotvec(rotvec), down), params


def _axis_rotation(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """(n, 3, 3) rotation matrices about unit axes (n, 3) by angles (n,) (Rodrigues)."""
    k = torch.zeros(axis.shape[0], 3, 3, dtype=axis.dtype)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(1, 2)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=axis.dtype) + s * k + (1 - c) * (k @ k)


def _plane_axes(n: int, randomize: bool, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, 3) first and second in-plane unit axes: world y-z, or a random axis permutation."""
    eye = torch.eye(3, dtype=torch.float64)
    if not randomize:
        return eye[1].expand(n, 3).clone(), eye[2].expand(n, 3).clone()
    perm = torch.argsort(torch.rand(n, 3, generator=gen), dim=1)
    return eye[perm[:, 0]], eye[perm[:, 1]]


def _planar(points: torch.Tensor, a1, a2, tilt, center) -> torch.Tensor:
    """Map (n, L, 2) plane coordinates onto tilted planes: (n, L, 3) m world positions."""
    world = points[..., :1] * a1[:, None] + points[..., 1:] * a2[:, None]
    rot = _axis_rotation(a1, tilt)
    return torch.einsum("nij,nlj->nli", rot, world) + center[:, None]


def _plane_params(
    a1: torch.Tensor, a2: torch.Tensor, tilt: torch.Tensor
) -> dict[str, torch.Tensor]:
    """The drawn plane of `_planar`: its unit `normal` (n, 3) after the tilt, and `tilt` (n,)."""
    normal = torch.einsum("nij,nj->ni", _axis_rotation(a1, tilt), torch.linalg.cross(a1, a2))
    return {"normal": normal, "tilt": tilt.clone()}


def _constant(quat: torch.Tensor, length: int) -> torch.Tensor:
    return quat[:, None].expand(-1, length, 4).contiguous()


# -- families ------------------------------------------------------------------------------
def _circle(cfg: CircleConfig, n: int, length: int, gen: torch.Generator) -> Path:
    center, quat, params = _noisy_center(
        cfg.center, cfg.center_pos_noise, cfg.center_rot_noise, n, gen
    )
    radius = _uniform((n,), cfg.radius - cfg.radius_noise, cfg.radius + cfg.radius_noise, gen)
    a1, a2 = _plane_axes(n, cfg.randomize_axes, gen)
    tilt = _uniform((n,), -cfg.tilt_noise, cfg.tilt_noise, gen)
    phase = (
        math.pi / 2 + 2 * math.pi * torch.arange(length, dtype=torch.float64) / cfg.steps_per_loop
    )
    xy = torch.stack((torch.cos(phase), torch.sin(phase)), dim=-1)  # (L, 2)
    pos = _planar(radius[:, None, None] * xy, a1, a2, tilt, center)
    params |= {"radius": radius, **_plane_params(a1, a2, tilt)}
    return Path(pos, _constant(quat, length), torch.ones(n, length, dtype=torch.float64), params)


def _square_outline(t: torch.Tensor) -> torch.Tensor:
    """(L, 2) points of the unit square [-1, 1]^2 at loop fraction t, from the top middle,
    counter-clockwise, at constant speed (perimeter 8)."""
    s = (t % 1.0) * 8.0  # distance along the outline from (0, 1)
    x = torch.empty_like(s)
    y = torch.empty_like(s)
    legs = (  # (start distance, start point, direction)
        (0.0, (0.0, 1.0), (-1.0, 0.0)),
        (1.0, (-1.0, 1.0), (0.0, -1.0)),
        (3.0, (-1.0, -1.0), (1.0, 0.0)),
        (5.0, (1.0, -1.0), (0.0, 1.0)),
        (7.0, (1.0, 1.0), (-1.0, 0.0)),
    )
    for k, (start, (px, py), (dx, dy)) in enumerate(legs):
        end = legs[k + 1][0] if k + 1 < len(legs) else 8.0
        mask = (s >= start) & (s < end)
        x[mask] = px + dx * (s[mask] - start)
        y[mask] = py + dy * (s[mask] - start)
    return torch.stack((x, y), dim=-1)


def _square(cfg: SquareConfig, n: int, length: int, gen: torch.Generator) -> Path:
    center, quat, params = _noisy_center(
        cfg.center, cfg.center_pos_noise, cfg.center_rot_noise, n, gen
    )
    half = _uniform(
        (n,), cfg.half_size - cfg.half_size_noise, cfg.half_size + cfg.half_size_noise, gen
    )
    a1, a2 = _plane_axes(n, False, gen)
    tilt = _uniform((n,), -cfg.tilt_noise, cfg.tilt_noise, gen)
    t = torch.arange(length, dtype=torch.float64) / cfg.steps_per_loop
    pos = _planar(half[:, None, None] * _square_outline(t), a1, a2, tilt, center)
    params |= {"half_size": half, **_plane_params(a1, a2, tilt)}
    return Path(pos, _constant(quat, length), torch.ones(n, length, dtype=torch.float64), params)


def slerp(q0: torch.Tensor, q1: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation of unit quaternions (..., 4) at fractions alpha (...), shortest
    path (q1 is flipped onto q0's hemisphere)."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    a = alpha.unsqueeze(-1)
    near = sin < 1e-6
    w0 = torch.where(near, 1 - a, torch.sin((1 - a) * theta) / sin.clamp_min(1e-12))
    w1 = torch.where(near, a, torch.sin(a * theta) / sin.clamp_min(1e-12))
    out = w0 * q0 + w1 * q1
    return out / out.norm(dim=-1, keepdim=True)


def _straight(cfg: StraightConfig, n: int, length: int, gen: torch.Generator) -> Path:
    center, center_quat, params = _noisy_center(
        cfg.center, cfg.center_pos_noise, cfg.center_rot_noise, n, gen
    )
    seg_mean, seg_half = cfg.segment_steps
    pause_mean, pause_half = cfg.pause_steps
    if seg_mean - seg_half < 1 or pause_mean - pause_half < 0:
        raise ValueError(f"segment steps must stay >= 1 and pauses >= 0, got {cfg}")
    count = length // (seg_mean - seg_half) + 2  # enough segments to fill the episode
    dur = torch.randint(seg_mean - seg_half, seg_mean + seg_half + 1, (n, count), generator=gen)
    pause = torch.randint(
        pause_mean - pause_half, pause_mean + pause_half + 1, (n, count), generator=gen
    )
    extent = torch.tensor(cfg.extent, dtype=torch.float64)
    ends = center[:, None] + extent * _uniform((n, count, 3), -1.0, 1.0, gen)
    m = _uniform((n, count), -cfg.rot_magnitude, cfg.rot_magnitude, gen)
    a = _uniform((n, count), 0.0, math.pi, gen)
    rotvec = torch.stack((torch.zeros_like(m), m * torch.cos(a), m * torch.sin(a)), dim=-1)
    end_quat = quat_mul(quat_from_rotvec(rotvec), center_quat[:, None].expand(n, count, 4))
    starts = torch.cat((center[:, None], ends[:, :-1]), dim=1)
    start_quat = torch.cat((center_quat[:, None], end_quat[:, :-1]), dim=1)
    seg_end = torch.cumsum(dur + pause, dim=1)  # (n, count) first step after each segment
    steps = torch.arange(length)
    index = torch.searchsorted(seg_end, steps.expand(n, length).contiguous(), right=True)
    seg_start = torch.cat((torch.zeros(n, 1, dtype=seg_end.dtype), seg_end[:, :-1]), dim=1)
    local = steps - torch.gather(seg_start, 1, index)
    alpha = (local / torch.gather(dur, 1, index)).clamp(max=1.0).double()  # 1 during the pause

    def pick(x: torch.Tensor) -> torch.Tensor:
        return torch.gather(x, 1, index[..., None].expand(-1, -1, x.shape[-1]))

    pos = pick(starts) + alpha[..., None] * (pick(ends) - pick(starts))
    quat = slerp(pick(start_quat), pick(end_quat), alpha)
    return Path(pos, quat, torch.ones(n, length, dtype=torch.float64), params)


def cursive_stroke(heights: tuple[float, ...], samples: int, aspect: float = 2.0) -> torch.Tensor:
    """(samples, 2) a unit-box cursive stroke: x right in [-0.5, 0.5], y up in [-0.5, 0.5], at
    constant speed once x is stretched by `aspect` (the drawing's width / height). Each letter
    is one loop of a prolate trochoid; heights blend smoothly."""
    fine = 20 * samples
    u = torch.linspace(0.0, len(heights), fine, dtype=torch.float64)  # letter coordinate
    h = torch.tensor(heights, dtype=torch.float64)
    # the height follows the letters: node k at loop peak u = k + 1/2, cosine-blended between
    node = (u - 0.5).clamp(0.0, len(heights) - 1.0)
    k = node.floor().long().clamp(max=len(heights) - 2) if len(heights) > 1 else node.long()
    frac = node - k
    blend = 0.5 - 0.5 * torch.cos(math.pi * frac)
    height = h[k] + (h[(k + 1).clamp(max=len(heights) - 1)] - h[k]) * blend
    x = u + 0.32 * torch.sin(2 * math.pi * u)  # a loop at each peak: dx/du < 0 near it
    y = height * 0.5 * (1 - torch.cos(2 * math.pi * u))
    pts = torch.stack((x, y), dim=-1)
    low, high = pts.min(0).values, pts.max(0).values
    pts = ((pts - low) / (high - low) - 0.5) * torch.tensor([aspect, 1.0], dtype=torch.float64)
    seg = (pts[1:] - pts[:-1]).norm(dim=-1)
    arc = torch.cat((torch.zeros(1, dtype=torch.float64), torch.cumsum(seg, 0)))
    target = torch.linspace(0.0, float(arc[-1]), samples, dtype=torch.float64)
    j = torch.searchsorted(arc, target).clamp(1, fine - 1)
    w = ((target - arc[j - 1]) / (arc[j] - arc[j - 1]).clamp_min(1e-12))[:, None]
    out = pts[j - 1] + w * (pts[j] - pts[j - 1])
    return out / torch.tensor([aspect, 1.0], dtype=torch.float64)


def _cursive(cfg: CursiveConfig, n: int, length: int, gen: torch.Generator) -> Path:
    center, quat, params = _noisy_center(
        cfg.center, cfg.center_pos_noise, cfg.center_rot_noise, n, gen
    )
    width = _uniform((n,), cfg.size[0] - cfg.size_noise[0], cfg.size[0] + cfg.size_noise[0], gen)
    height = _uniform((n,), cfg.size[1] - cfg.size_noise[1], cfg.size[1] + cfg.size_noise[1], gen)
    a1, a2 = _plane_axes(n, False, gen)
    tilt = _uniform((n,), -cfg.tilt_noise, cfg.tilt_noise, gen)
    stroke = cursive_stroke(cfg.letter_heights, cfg.path_steps, cfg.size[0] / cfg.size[1])
    # lead-in at the first point, the stroke, lead-out point; then hold the lead-out to the end
    lead_in = stroke[:1].expand(cfg.pre_steps, 2)
    plane = torch.cat((lead_in, stroke), dim=0)
    size = torch.stack((width, height), dim=-1)[:, None]  # (n, 1, 2)
    drawn = _planar(plane[None] * size, a1, a2, tilt, center)  # (n, pre + P, 3)
    total = max(length, drawn.shape[1])
    pos = torch.empty(n, total, 3, dtype=torch.float64)
    pos[:, : drawn.shape[1]] = drawn
    pos[:, drawn.shape[1] :] = torch.tensor(cfg.post_point, dtype=torch.float64)
    quat_path = _constant(quat, total)
    quat_path[:, drawn.shape[1] :] = torch.tensor(TOOL_DOWN, dtype=torch.float64)
    scale = torch.ones(n, total, dtype=torch.float64)
    scale[:, : cfg.pre_steps] = cfg.lead_reward_scale
    scale[:, cfg.pre_steps + cfg.path_steps :] = cfg.lead_reward_scale
    params |= {"width": width, "height": height, **_plane_params(a1, a2, tilt)}
    return Path(pos[:, :length], quat_path[:, :length].contiguous(), scale[:, :length], params)
