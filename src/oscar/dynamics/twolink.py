"""A planar two-link arm in a vertical plane with textbook closed-form dynamics (ground truth).

Links of mass m_i, length l_i, centre of mass at lc_i from joint i and inertia I_i about it;
q1 is measured from the horizontal, q2 relative to link 1, gravity G along -y (Spong et al.,
"Robot Modeling and Control", sec. 7.4):

    H11 = m1 lc1^2 + I1 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) + I2
    H12 = m2 (lc2^2 + l1 lc2 cos q2) + I2,   H22 = m2 lc2^2 + I2
    c1  = -m2 l1 lc2 sin q2 (2 qd1 qd2 + qd2^2),   c2 = m2 l1 lc2 sin q2 qd1^2
    g1  = (m1 lc1 + m2 l1) G cos q1 + m2 lc2 G cos(q1 + q2),   g2 = m2 lc2 G cos(q1 + q2)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass
class TwoLinkArm:
    """Parameters (SI units); defaults: two uniform 1 kg, 1 m rods."""

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    lc1: float = 0.5
    lc2: float = 0.5
    I1: float = 1.0 / 12.0
    I2: float = 1.0 / 12.0
    G: float = 9.81

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 2) rad -> (B, 2, 2) kg m^2."""
        c2 = torch.cos(q[:, 1])
        h11 = self.m1 * self.lc1**2 + self.I1 + self.I2
        h11 = h11 + self.m2 * (self.l1**2 + self.lc2**2 + 2.0 * self.l1 * self.lc2 * c2)
        h12 = self.m2 * (self.lc2**2 + self.l1 * self.lc2 * c2) + self.I2
        h22 = torch.full_like(c2, self.m2 * self.lc2**2 + self.I2)
        return torch.stack((torch.stack((h11, h12), -1), torch.stack((h12, h22), -1)), -2)

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """(B, 2) N m Coriolis and centrifugal torques."""
        h = self.m2 * self.l1 * self.lc2 * torch.sin(q[:, 1])
        return torch.stack(
            (-h * (2.0 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2), h * qd[:, 0] ** 2), -1
        )

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 2) N m gravity torques."""
        c12 = torch.cos(q[:, 0] + q[:, 1])
        g1 = (self.m1 * self.lc1 + self.m2 * self.l1) * self.G * torch.cos(q[:, 0])
        g2 = self.m2 * self.lc2 * self.G * c12
        return torch.stack((g1 + g2, g2), -1)

    def inverse(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """tau = H qdd + c + g, (B, 2) N m."""
        Hqdd = (self.mass_matrix(q) @ qdd.unsqueeze(-1)).squeeze(-1)
        return Hqdd + self.coriolis(q, qd) + self.gravity(q)

    def sample(
        self,
        n: int,
        generator: torch.Generator | None = None,
        qd_max: float = 2.0,
        qdd_max: float = 4.0,
        dtype: torch.dtype = torch.float32,
    ) -> dict[str, torch.Tensor]:
        """n random states: q uniform on the circle, qd and qdd uniform in +-max; with tau."""

        def uniform(scale: float) -> torch.Tensor:
            u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
            return (2.0 * u - 1.0) * scale

        q, qd, qdd = uniform(math.pi), uniform(qd_max), uniform(qdd_max)
        batch = {"q": q, "qd": qd, "qdd": qdd, "tau": self.inverse(q, qd, qdd)}
        return {k: v.to(dtype) for k, v in batch.items()}
