"""Reward terms: named functions of the env with their shapes as parameters.

A task declares its reward as a list of `RewardTerm`s (mjlab's `RewardTerm` is the model), each
a name, a function `func(env, **params) -> (N,)` and the parameters that shape it (a kernel's
scale, a force threshold), built from the task config. `reward_terms` evaluates them in their
declared order into named (N,) values, which the env logs as `Reward/<name>`; the task's formula
then combines the values with the config's weights. Unlike mjlab, the combination is not always a
weighted sum: trace multiplies its terms, push takes a maximum, pour gates on the cup's
uprightness; each task writes its formula in its env's `_rewards`, so that the arithmetic (and
the rewards, bit for bit) is exactly the task's.

The kernels shared by the tasks:

    tanh_kernel(x; s)     = 1 - tanh(s x)            in (0, 1] for x >= 0, 1 at x = 0
    axis_alignment(a, b)  = 1/2 (1 + a . b)          in [0, 1] for unit vectors, 1 when aligned
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import torch


@dataclass(frozen=True)
class RewardTerm:
    """One named reward term: its value is `func(env, **params)`, (N,) per env."""

    name: str
    """The term's name (logged as `Reward/<name>`)."""
    func: Callable[..., torch.Tensor]
    """`func(env, **params) -> (N,)` the term's value for every env."""
    params: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments that shape the term (scales, thresholds), read-only."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    def __call__(self, env: Any) -> torch.Tensor:
        """(N,) the term's value in `env`."""
        return self.func(env, **self.params)


def reward_terms(env: Any, terms: Sequence[RewardTerm]) -> dict[str, torch.Tensor]:
    """The values of `terms` in `env`, by name, in the declared order (N,) each.

    Raises:
      ValueError: two terms share a name.
    """
    values: dict[str, torch.Tensor] = {}
    for term in terms:
        if term.name in values:
            raise ValueError(f"two reward terms are named {term.name!r}")
        values[term.name] = term(env)
    return values


def tanh_kernel(x: torch.Tensor, scale: float) -> torch.Tensor:
    """1 - tanh(scale x): 1 at x = 0, falling to 0.24 at x = 1 / scale, for distances x >= 0."""
    return 1 - torch.tanh(scale * x)


def axis_alignment(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(...,) 1/2 (1 + a . b) of unit vectors a, b (..., 3): 1 aligned, 1/2 perpendicular, 0
    opposed."""
    return 0.5 * (1 + (a * b).sum(-1))
