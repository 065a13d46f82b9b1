"""Per-env domain randomization of the arm's "extrinsics": joint friction, damping, armature and a
minimum link inertia, sampled at every reset for the envs being reset.

Ranges are the original OSCAR's (`docs/oscar-original.md` section 2), by named
distribution. Sampling is log-uniform, 10^U(log10 a, log10 b), as the original, unless a range
says otherwise. Mapping to MuJoCo:

- friction -> `dof_frictionloss` (N m, dry friction). The original's PhysX joint friction is a
  coefficient; at these magnitudes (0.001-0.01) both are a small stiction.
- damping -> `dof_damping` (N m s/rad), passive and integrated implicitly.
- armature -> `dof_armature` (kg m^2), added to the mass-matrix diagonal.
- inertia_offset -> added to the principal inertia of every moving link (kg m^2), one value per env.
  The original's first-reset bug (y and z rows built from x) is not reproduced.

The out-of-distribution inertia offset follows the paper's table (0.01), not the original code
(0.001).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from oscar.robot.panda import LINK_NAMES
from oscar.sim.backend import SimBackend


@dataclass
class Range:
    """A sampling range; `low == high` is a fixed value."""

    low: float
    """Lower bound."""
    high: float
    """Upper bound, >= low."""
    log: bool = True
    """Log-uniform (both bounds must be positive) instead of uniform."""

    def __post_init__(self) -> None:
        if self.high < self.low:
            raise ValueError(f"range high {self.high} is below low {self.low}")
        if self.log and self.low <= 0:
            raise ValueError(
                f"a log-uniform range needs positive bounds, got [{self.low}, {self.high}]"
            )

    def sample(self, shape: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
        """float64 samples of the given shape."""
        u = torch.rand(shape, generator=generator, dtype=torch.float64)
        if self.log:
            lo, hi = math.log10(self.low), math.log10(self.high)
            return torch.pow(10.0, lo + (hi - lo) * u)
        return self.low + (self.high - self.low) * u

    def contains(self, values: torch.Tensor, rtol: float = 1e-9) -> bool:
        """Whether all values lie in [low, high] (up to rounding)."""
        slack = rtol * max(abs(self.low), abs(self.high), 1.0)
        return bool(((values >= self.low - slack) & (values <= self.high + slack)).all())


def fixed(value: float) -> Range:
    """A range that always samples `value`."""
    return Range(value, value, log=False)


@dataclass
class JointRandomization:
    """Named ranges of the arm's randomized joint parameters."""

    friction: Range = field(default_factory=lambda: Range(0.001, 0.01))
    """Joint dry friction (N m), per joint per env."""
    damping: Range = field(default_factory=lambda: Range(0.001, 0.1))
    """Joint damping (N m s/rad), per joint per env."""
    armature: Range = field(default_factory=lambda: Range(0.0002, 0.005))
    """Joint armature (kg m^2), per joint per env."""
    inertia_offset: Range = field(default_factory=lambda: Range(0.001, 0.01))
    """Added to every moving link's principal inertia (kg m^2), per env."""


def joint_randomization(distribution: str) -> JointRandomization:
    """The original's joint-parameter ranges for a named distribution.

    Args:
      distribution: "pretrain" (fixed nominal values), "train", "zero_shot" or "finetune" (both
        at the top of the train ranges).
    """
    if distribution == "pretrain":
        return JointRandomization(fixed(0.001), fixed(0.001), fixed(0.0002), fixed(0.001))
    if distribution == "train":
        return JointRandomization()
    if distribution in ("zero_shot", "finetune"):
        return JointRandomization(fixed(0.01), fixed(0.1), fixed(0.005), fixed(0.01))
    valid = ["pretrain", "train", "zero_shot", "finetune"]
    raise ValueError(f"unknown distribution {distribution!r}; valid: {valid}")


def apply_joint_randomization(
    backend: SimBackend,
    env_ids: torch.Tensor,
    config: JointRandomization,
    generator: torch.Generator,
) -> dict[str, torch.Tensor]:
    """Sample the joint parameters for `env_ids` and write them into the backend's models.

    Writes dof_frictionloss, dof_damping, body_inertia (each moving link's nominal principal
    inertia plus the env's offset) and dof_armature, and does not commit them: the caller calls
    `backend.commit_model(env_ids)` before the next step, reset or forward (`TaskEnv` does).

    Args:
      backend: the simulator.
      env_ids: (n,) int64 env indices.
      config: the ranges.
      generator: torch RNG, so runs are reproducible.

    Returns:
      The sampled values by name: friction, damping, armature (n, 7); inertia_offset (n,).
    """
    n = int(env_ids.numel())
    sampled = {
        "friction": config.friction.sample((n, 7), generator),
        "damping": config.damping.sample((n, 7), generator),
        "armature": config.armature.sample((n, 7), generator),
        "inertia_offset": config.inertia_offset.sample((n,), generator),
    }
    if n == 0:
        return sampled
    backend.set_dof_params("dof_frictionloss", env_ids, sampled["friction"])
    backend.set_dof_params("dof_damping", env_ids, sampled["damping"])
    inertia = backend.model_field("body_inertia")  # (N, nbody, 3) kg m^2
    links = [backend.model.body(name).id for name in LINK_NAMES[1:]]
    base = torch.as_tensor(
        backend.model.body_inertia[links], device=inertia.device
    )  # (7, 3) nominal
    offset = sampled["inertia_offset"].to(inertia.device)
    rows = env_ids.to(inertia.device)[:, None]
    inertia[rows, torch.tensor(links, device=inertia.device)[None, :]] = (
        base[None] + offset[:, None, None]
    )
    backend.set_dof_params("dof_armature", env_ids, sampled["armature"])
    return sampled
