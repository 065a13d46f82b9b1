"""Quaternion and orientation-error math against MuJoCo, closed forms and finite differences."""

import math

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers.rotations import (
    orientation_error,
    quat_angle,
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_to_matrix,
    rotvec_from_quat,
)


def random_quats(n: int, seed: int = 0) -> torch.Tensor:
    q = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return q / q.norm(dim=-1, keepdim=True)


def unit(v) -> torch.Tensor:
    v = torch.as_tensor(v, dtype=torch.float64)
    return v / v.norm()


def skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.tolist()
    return torch.tensor([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=torch.float64)


def test_quat_mul_and_matrix_match_mujoco():
    a, b = random_quats(8, 1), random_quats(8, 2)
    ab = quat_mul(a, b)
    for i in range(8):
        expect = np.zeros(4)
        mujoco.mju_mulQuat(expect, a[i].numpy(), b[i].numpy())
        np.testing.assert_allclose(ab[i].numpy(), expect, atol=1e-14)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, a[i].numpy())
        np.testing.assert_allclose(quat_to_matrix(a[i]).numpy(), mat.reshape(3, 3), atol=1e-14)
    # the product of rotations is the product of their matrices
    torch.testing.assert_close(quat_to_matrix(ab), quat_to_matrix(a) @ quat_to_matrix(b))
    torch.testing.assert_close(
        quat_mul(a, quat_conj(a)), torch.tensor([1.0, 0, 0, 0]).expand(8, 4).double()
    )


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, 1.7, 3.0, math.pi - 1e-6])
def test_rotvec_roundtrip_and_mujoco_axis_angle(angle):
    axis = unit([0.3, -0.5, 0.8])
    r = axis * angle
    q = quat_from_rotvec(r)
    expect = np.zeros(4)
    mujoco.mju_axisAngle2Quat(expect, axis.numpy(), angle)
    np.testing.assert_allclose(q.numpy(), expect, atol=1e-15)
    torch.testing.assert_close(rotvec_from_quat(q), r, atol=1e-12, rtol=0)
    torch.testing.assert_close(rotvec_from_quat(-q), r, atol=1e-12, rtol=0)  # same rotation


def test_rotvec_from_quat_matches_mujoco_quat2vel():
    q = random_quats(64, 3)
    r = rotvec_from_quat(q)
    for i in range(64):
        expect = np.zeros(3)
        mujoco.mju_quat2Vel(expect, q[i].numpy(), 1.0)  # shortest-path axis * angle
        np.testing.assert_allclose(r[i].numpy(), expect, atol=1e-12)
    assert (r.norm(dim=-1) <= math.pi + 1e-12).all()


@pytest.mark.parametrize("angle_deg", [5.0, 60.0, 100.0, 135.0, 170.0, 179.0])
def test_orientation_error_is_the_full_angle_past_90_degrees(angle_deg):
    """goal = exp(e) current in the world frame: the error is e itself, |e| = the angle, not
    sin(angle) as the cross-product form gives (which would shrink past 90 deg)."""
    current = random_quats(4, 5)
    axis = unit([0.2, 0.9, -0.4])
    e = axis * math.radians(angle_deg)
    goal = quat_mul(quat_from_rotvec(e).expand(4, 4), current)
    err = orientation_error(goal, current)
    torch.testing.assert_close(err, e.expand(4, 3), atol=1e-12, rtol=0)
    # R_goal R_current^T = exp([e]x): check against the matrices, independent of quaternions
    rel = quat_to_matrix(goal) @ quat_to_matrix(current).transpose(-1, -2)
    torch.testing.assert_close(rel, torch.linalg.matrix_exp(skew(e)).expand(4, 3, 3))
    cross_form = 0.5 * torch.linalg.cross(
        quat_to_matrix(current).transpose(-1, -2), quat_to_matrix(goal).transpose(-1, -2), dim=-1
    ).sum(dim=-2)
    torch.testing.assert_close(
        cross_form.norm(dim=-1), torch.full((4,), math.sin(e.norm())).double()
    )


def test_orientation_error_takes_the_short_way_past_180_degrees():
    current = random_quats(3, 6)
    axis = unit([1.0, 1.0, 0.0])
    goal = quat_mul(quat_from_rotvec(axis * math.radians(200.0)).expand(3, 4), current)
    err = orientation_error(goal, current)
    torch.testing.assert_close(err, (-axis * math.radians(160.0)).expand(3, 3), atol=1e-12, rtol=0)
    torch.testing.assert_close(
        quat_angle(goal, current), torch.full((3,), math.radians(160.0)).double()
    )


def test_orientation_error_near_180_degrees_is_continuous():
    """Just below and just above 180 deg, the error flips to the other side of the same axis
    with magnitude ~pi: no blow-up, no collapse to zero."""
    current = random_quats(1, 7)
    axis = unit([0.1, -0.2, 0.97])
    for angle in (math.pi - 1e-7, math.pi + 1e-7):
        goal = quat_mul(quat_from_rotvec(axis * angle)[None], current)
        err = orientation_error(goal, current)[0]
        assert abs(err.norm().item() - math.pi) < 2e-7
        assert abs(abs(float(err @ axis)) - err.norm().item()) < 1e-9


@pytest.mark.parametrize("angle", [0.0, 0.4, 2.0, 3.0])
def test_orientation_error_derivative_is_the_inverse_right_jacobian(angle):
    """Rotating the current orientation by a small world-frame delta d changes the error by
    -J_r^-1(e) d, with the closed-form inverse right Jacobian of SO(3)
    J_r^-1(e) = I + [e]x / 2 + (1/t^2 - (1 + cos t) / (2 t sin t)) [e]x^2, t = |e|."""
    current = random_quats(1, 8)
    e = unit([0.6, -0.3, 0.5]) * angle
    goal = quat_mul(quat_from_rotvec(e)[None], current)
    h = 1e-6
    fd = torch.zeros(3, 3, dtype=torch.float64)
    for j in range(3):
        d = torch.zeros(3, dtype=torch.float64)
        d[j] = h
        plus = orientation_error(goal, quat_mul(quat_from_rotvec(d)[None], current))[0]
        minus = orientation_error(goal, quat_mul(quat_from_rotvec(-d)[None], current))[0]
        fd[:, j] = (plus - minus) / (2 * h)
    k = skew(e)
    t = e.norm().item()
    coef = 0.0 if t < 1e-9 else 1 / t**2 - (1 + math.cos(t)) / (2 * t * math.sin(t))
    jr_inv = torch.eye(3, dtype=torch.float64) + 0.5 * k + coef * (k @ k)
    torch.testing.assert_close(fd, -jr_inv, atol=1e-7, rtol=0)
