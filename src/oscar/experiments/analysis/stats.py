"""Numbers over seeds, the paper's comparisons, and curves.

A seed's number is its evaluation's mean over episodes; `Stat` gives the mean over seeds and
their sample standard deviation (n - 1; 0 for one seed). "Δ over the best baseline" is the
paper's: (reference - best) / |best| where higher is better, (best - reference) / |best| where
lower is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Stat:
    """A number over seeds."""

    mean: float
    std: float
    n: int

    @classmethod
    def of(cls, values: Sequence[float]) -> Stat | None:
        values = [v for v in values if v is not None and math.isfinite(v)]
        if not values:
            return None
        a = np.asarray(values, dtype=float)
        return cls(float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0, int(a.size))

    def text(self, digits: int = 1, seeds: int | None = None) -> str:
        out = f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"
        return out + (f" ({self.n}/{seeds})" if seeds is not None and self.n < seeds else "")


def delta_over_best(reference: float, best: float, higher_is_better: bool) -> float:
    """The paper's "Delta over the best baseline" as a fraction (0.18 = +18 %)."""
    if best == 0:
        return math.inf if reference != best else 0.0
    return ((reference - best) if higher_is_better else (best - reference)) / abs(best)


def delta_of_means(means: Mapping[str, float], reference: str, higher_is_better: bool) -> float:
    """`delta_over_best` of the reference's value over the best of the others' (nan without
    the reference or another)."""
    others = [v for k, v in means.items() if k != reference]
    if reference not in means or not others:
        return float("nan")
    best = (max if higher_is_better else min)(others)
    return delta_over_best(means[reference], best, higher_is_better)


def ratio_to_best(reference: float, best: float, higher_is_better: bool) -> float:
    """The reference's metric over the best baseline's, below 1 when the reference is better."""
    num, den = (best, reference) if higher_is_better else (reference, best)
    if den == 0:
        return math.inf if num > 0 else 1.0
    return num / den


def best_variant(stats: Mapping[str, Stat | None], higher_is_better: bool) -> str | None:
    """The variant with the best mean (None if no stat)."""
    have = {k: s.mean for k, s in stats.items() if s is not None}
    if not have:
        return None
    return (max if higher_is_better else min)(have, key=have.__getitem__)


def bold_best(stats: Mapping[str, Stat | None], higher_is_better: bool) -> str | None:
    """The variant to set in bold: the best mean if no other variant ties it (None if tied,
    as when no controller scores at all)."""
    b = best_variant(stats, higher_is_better)
    if b is None:
        return None
    ties = [k for k, st in stats.items() if st is not None and st.mean == stats[b].mean]  # type: ignore[union-attr]
    return b if len(ties) == 1 else None


def reference_ratio(
    stats: Mapping[str, Stat | None], reference: str, higher_is_better: bool
) -> float:
    """`ratio_to_best` of the reference's mean over the best other variant's (nan if either is
    missing)."""
    ref = stats.get(reference)
    others = {v: s for v, s in stats.items() if v != reference}
    b = best_variant(others, higher_is_better)
    if ref is None or b is None:
        return float("nan")
    return ratio_to_best(ref.mean, others[b].mean, higher_is_better)  # type: ignore[union-attr]


def steps_to_fraction(
    steps: Sequence[float], values: Sequence[float], higher_is_better: bool, fraction: float = 0.9
) -> float | None:
    """The first env step at which a curve reaches `fraction` of its final level: value >=
    fraction * final where higher is better, value <= final / fraction where lower is; the
    final level is the mean of the last tenth of the curve (at least one point)."""
    if not len(values):
        return None
    v = np.asarray(values, dtype=float)
    final = float(v[-max(1, len(v) // 10) :].mean())
    reached = v >= fraction * final if higher_is_better else v <= final / fraction
    idx = np.flatnonzero(reached)
    return float(steps[int(idx[0])]) if idx.size else None


Curve = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(x, mean, std) of a curve over seeds."""


def mean_curve(curves: Sequence[tuple[Sequence[float], Sequence[float]]]) -> Curve:
    """(x, mean, std) of curves (x, y) over seeds, on the first curve's x up to where every
    curve has data (the others interpolated)."""
    curves = [(np.asarray(x, float), np.asarray(y, float)) for x, y in curves if len(x)]
    if not curves:
        return np.array([]), np.array([]), np.array([])
    x = curves[0][0]
    x = x[x <= min(c[0][-1] for c in curves)]
    ys = np.stack([np.interp(x, cx, cy) for cx, cy in curves])
    return x, ys.mean(0), ys.std(0, ddof=1) if len(ys) > 1 else np.zeros_like(x)
