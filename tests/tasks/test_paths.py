"""Path generators: continuity, timing, ranges, workspace."""

import math

import pytest
import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.tasks.trace.paths import (
    CircleConfig,
    CursiveConfig,
    SquareConfig,
    StraightConfig,
    Workspace,
    cursive_stroke,
    sample_paths,
    slerp,
)


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def step_lengths(pos: torch.Tensor) -> torch.Tensor:
    return (pos[:, 1:] - pos[:, :-1]).norm(dim=-1)


def test_circle_radius_period_direction_and_continuity():
    cfg = CircleConfig()
    p = sample_paths(cfg, 64, 600, gen())
    center = p.pos[:, :300].mean(dim=1)  # one full loop: its mean is the centre
    radius = (p.pos[:, :300] - center[:, None]).norm(dim=-1)
    assert (radius.std(dim=1) < 1e-9).all()  # a circle
    r = radius[:, 0]
    assert ((r >= 0.15 - 1e-9) & (r <= 0.35 + 1e-9)).all() and r.std() > 0.03
    torch.testing.assert_close(p.pos[:, 300], p.pos[:, 0])  # period 300 steps
    expected = 2 * math.pi * r / 300  # chord per step
    torch.testing.assert_close(
        step_lengths(p.pos)[:, 0], 2 * r * math.sin(math.pi / 300), rtol=1e-9, atol=0
    )
    assert (step_lengths(p.pos) < 1.01 * expected[:, None]).all()
    # constant orientation along the path, close to tool-down
    torch.testing.assert_close(p.quat[:, 1:], p.quat[:, :-1].expand_as(p.quat[:, 1:]))
    z = quat_to_matrix(p.quat[:, 0])[..., 2]
    assert (z[:, 2] < -math.cos(0.25) + 1e-9).all()
    # different envs draw different planes
    normals = torch.linalg.cross(p.pos[:, 75] - center, p.pos[:, 0] - center, dim=-1)
    normals = normals / normals.norm(dim=-1, keepdim=True)
    assert (normals[:, None] * normals[None]).sum(-1).abs().min() < 0.5


def test_square_is_a_closed_loop_of_four_straight_sides():
    p = sample_paths(SquareConfig(), 8, 600, gen(1))
    torch.testing.assert_close(p.pos[:, 150], p.pos[:, 0])
    steps = step_lengths(p.pos[:, :150])
    full = steps.max(dim=1, keepdim=True).values
    off = (steps - full).abs() > 1e-9 * full
    assert (off.sum(1) <= 4).all()  # constant speed but for the steps that cut the 4 corners
    assert (steps > full / math.sqrt(2) - 1e-9).all()
    center = p.pos[:, :150].mean(1)
    half = (p.pos[:, :150] - center[:, None]).norm(dim=-1).max(1).values / math.sqrt(2)  # corner
    assert ((half > 0.1 - 1e-6) & (half < 0.3 + 1e-6)).all()


def test_straight_segments_have_pauses_and_stay_in_their_box():
    cfg = StraightConfig()
    p = sample_paths(cfg, 32, 400, gen(2))
    speed = step_lengths(p.pos)
    moving = speed > 1e-9
    # runs of motion and of rest alternate; rest runs are pauses of 5..15 steps (or the end)
    for env in range(4):
        runs, current, length = [], bool(moving[env, 0]), 0
        for m in moving[env].tolist():
            if m == current:
                length += 1
            else:
                runs.append((current, length))
                current, length = m, 1
        pauses = [n for still, n in runs if not still]
        motions = [n for still, n in runs if still]
        assert pauses and all(4 <= n <= 16 for n in pauses), pauses
        assert all(49 <= n <= 151 for n in motions[1:]), motions
    assert speed.max() < 0.6 * 2 / 50  # at most 0.6 m (box diagonal-ish) in 50 steps
    assert (p.quat.norm(dim=-1) - 1).abs().max() < 1e-12


def test_cursive_stroke_is_long_continuous_and_timed():
    cfg = CursiveConfig()
    p = sample_paths(cfg, 4, 600, gen(3))
    steps = step_lengths(p.pos)
    drawing = steps[:, cfg.pre_steps : cfg.pre_steps + cfg.path_steps - 1]
    assert drawing.max() < 1.2 * drawing.mean()  # constant speed, no jumps
    assert drawing.sum(1).min() > 2.0  # a long stroke: metres of path
    assert steps[:, : cfg.pre_steps - 1].max() < 1e-12  # lead-in holds
    jump = cfg.pre_steps + cfg.path_steps - 1
    assert steps[:, jump].min() > 0.1  # then the goal jumps to the lead-out point
    torch.testing.assert_close(
        p.pos[:, -1], torch.tensor(cfg.post_point, dtype=torch.float64).expand(4, 3)
    )
    assert (p.reward_scale[:, : cfg.pre_steps] == 0.1).all() and (
        p.reward_scale[:, jump + 1 :] == 0.1
    ).all()
    stroke = cursive_stroke(cfg.letter_heights, 500)
    x = stroke[:, 0]
    assert (x[1:] < x[:-1]).sum() > 20  # it loops back on itself (cursive loops)


def test_workspace_redraws_unreachable_paths():
    ws = Workspace()
    raw = sample_paths(CircleConfig(), 500, 600, gen(4))
    assert not ws.contains(raw.pos).all()  # the original's ranges leave the workspace
    kept = sample_paths(CircleConfig(), 500, 600, gen(4), workspace=ws)
    assert ws.contains(kept.pos).all()
    with pytest.raises(ValueError, match="rarely fits"):
        sample_paths(CircleConfig(), 4, 600, gen(), workspace=Workspace(max_reach=0.1))


def test_slerp_endpoints_and_unit_norm():
    q0 = torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64)
    q1 = torch.tensor([[math.cos(0.5), math.sin(0.5), 0, 0]], dtype=torch.float64)
    torch.testing.assert_close(slerp(q0, q1, torch.tensor([0.0], dtype=torch.float64)), q0)
    torch.testing.assert_close(slerp(q0, q1, torch.tensor([1.0], dtype=torch.float64)), q1)
    mid = slerp(q0, q1, torch.tensor([0.5], dtype=torch.float64))
    torch.testing.assert_close(
        mid, torch.tensor([[math.cos(0.25), math.sin(0.25), 0, 0]], dtype=torch.float64)
    )
    with pytest.raises(TypeError, match="valid"):
        sample_paths(object(), 1, 10, gen())  # type: ignore[arg-type]


def test_pretraining_workspace_reaches_the_tasks_heights_tilts_and_speeds():
    """The `workspace` pretraining paths reach what `train`'s do not: push's flange heights at
    the table (about 1.05-1.16 m, recorded from its scripted expert), tilts past 1.2 rad
    (pour tips its pitcher over) and faster segments; `train` stays the original's."""
    from oscar.tasks.pretrain import pretrain_config

    def stats(distribution: str) -> tuple[float, float, float, float]:
        cfg = pretrain_config(distribution)
        p = sample_paths(cfg.path, 256, cfg.episode_length, gen(4))
        z = p.pos[..., 2]
        # tilt of the goal's z axis from the path's first (centre) pose's, rad
        rot = quat_to_matrix(p.quat)
        cos = (rot[..., :, 2] * rot[:, :1, :, 2]).sum(-1).clamp(-1, 1)
        return (
            float(z.min()),
            float(z.max()),
            float(cos.acos().max()),
            float(step_lengths(p.pos).max()),
        )

    train_lo, train_hi, train_tilt, train_speed = stats("train")
    lo, hi, tilt, speed = stats("workspace")
    assert train_lo > 1.1 and train_tilt < 1.6  # the original's box and tilts
    assert lo < 1.1 and hi > 1.8 and lo > 1.0  # table height (push), not through the table
    assert tilt > 1.2 > train_tilt - 0.3
    assert speed > 1.5 * train_speed
    with pytest.raises(ValueError, match="valid: \\['train', 'workspace', 'arm'\\]"):
        pretrain_config("wide")
