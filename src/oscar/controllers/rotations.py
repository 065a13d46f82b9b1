"""Batched quaternion and rotation-vector math for the task-space controllers.

Quaternions are (w, x, y, z) as MuJoCo writes them, shape (..., 4), unit norm. Rotation vectors
("axis-angle") are axis * angle, shape (..., 3), angle in rad. Every function broadcasts over
leading dimensions and keeps the input dtype and device.
"""

from __future__ import annotations

import torch

_SMALL = 1e-6  # rad: below this angle the series forms are used (error ~angle^4, far below eps)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) conjugate (the inverse of a unit quaternion)."""
    return torch.cat((q[..., :1], -q[..., 1:]), dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(..., 4) Hamilton product a * b: rotating by b first, then by a."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - (av * bv).sum(dim=-1, keepdim=True)
    v = aw * bv + bw * av + torch.linalg.cross(av, bv, dim=-1)
    return torch.cat((w, v), dim=-1)


def quat_from_rotvec(r: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternion of the rotation vector r (..., 3).

    q = (cos(theta/2), sin(theta/2) r / theta) with theta = |r|; for theta -> 0 the factor
    sin(theta/2)/theta is its series 1/2 - theta^2/48.
    """
    theta = torch.linalg.vector_norm(r, dim=-1, keepdim=True)
    small = theta < _SMALL
    safe = torch.where(small, torch.ones_like(theta), theta)
    factor = torch.where(small, 0.5 - theta**2 / 48.0, torch.sin(0.5 * safe) / safe)
    return torch.cat((torch.cos(0.5 * theta), factor * r), dim=-1)


def rotvec_from_quat(q: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vector of the unit quaternion q (..., 4), angle in [0, pi].

    The shortest path: q and -q are the same rotation, and the one with w >= 0 is used, so the
    angle 2 atan2(|v|, w) never exceeds pi. r = v * 2 atan2(|v|, w) / |v|, with the series
    2/w (1 - |v|^2 / (3 w^2)) for |v| -> 0.
    """
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., :1], q[..., 1:]
    s = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    small = s < 0.5 * _SMALL
    safe_s = torch.where(small, torch.ones_like(s), s)
    safe_w = torch.where(small, w, torch.ones_like(w))  # w ~ 1 wherever s is small
    factor = torch.where(
        small, 2.0 / safe_w * (1.0 - s**2 / (3.0 * safe_w**2)), 2.0 * torch.atan2(s, w) / safe_s
    )
    return factor * v


def orientation_error(goal: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """(..., 3) rad world-frame rotation vector e that takes `current` to `goal`.

    e = log(R_goal R_current^T) as a vector: the shortest-path axis-angle of the quaternion
    goal * current^-1, so |e| is the true angle between the two orientations (in [0, pi]),
    unlike the sin(theta)-sized cross-product form 1/2 sum_i (r_c,i x r_d,i), which saturates
    at 90 deg and shrinks beyond it. For small angles both agree.
    """
    return rotvec_from_quat(quat_mul(goal, quat_conj(current)))


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrix of the unit quaternion q (..., 4)."""
    w, x, y, z = q.unbind(dim=-1)
    rows = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def quat_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(...,) rad angle between two orientations, in [0, pi]."""
    return torch.linalg.vector_norm(orientation_error(a, b), dim=-1)
