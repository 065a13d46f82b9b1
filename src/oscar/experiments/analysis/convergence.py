"""Whether a run has stopped learning: the slope of its curve over the last fifth of the run.

A curve (env steps, value) is fitted by least squares over its points in the last `TAIL` of its
env steps; its change there, the slope times the width of that stretch, is set against the
curve's spread over the whole run, its 5th to 95th percentile range (which one noisy iteration
does not set). The curve is still moving when that relative change is larger than `THRESHOLD`
and the slope is more than `T_MIN` standard errors from zero (the errors of the fit's residuals:
a noisy curve without a trend is not flagged for its noise); otherwise it is flat (a curve that
never moves is). With fewer than `MIN_POINTS` points in the stretch it cannot be told (None).
For a curve that approaches its level as exp(-steps / tau), the change over the last fifth is
5 % of the range at a run of about 2.8 tau, past its 90 % point (2.3 tau).

A run cell (train, finetune) is converged when both its task-metric curve and its return curve
are flat: a controller that scores 0 on the task metric throughout may still be improving its
return. The curves are the run's records as its result keeps them (`oscar.experiments.
scheduler.collect.curve`): the training policy's episodes, exploration noise included.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

TAIL = 0.2
"""The stretch of the run the slope is fitted over: its last fifth of env steps."""
THRESHOLD = 0.05
"""Largest change over that stretch, as a share of the curve's 5-95 % range, of a flat curve."""
T_MIN = 2.0
"""Standard errors of its slope a moving curve's slope is at least away from zero."""
MIN_POINTS = 5
"""Fewest points in the stretch a slope is fitted on."""


@dataclass(frozen=True)
class Flatness:
    """A curve's slope over the last fifth of its run."""

    slope_per_m: float
    """The fitted slope, in the curve's unit per million env steps (nan where not fitted)."""
    change: float
    """Slope times the stretch's width over the curve's 5-95 % range (signed; 0 for a curve
    that never moves; nan where not fitted)."""
    t: float
    """The slope over its standard error (inf for a trend without noise; nan where not
    fitted)."""
    flat: bool | None
    """|change| <= THRESHOLD or |t| <= T_MIN; None with too few points."""

    @property
    def within_noise(self) -> bool:
        """Flat only for its noise: a change beyond THRESHOLD that the slope's errors cover."""
        return bool(self.flat) and abs(self.change) > THRESHOLD


def flatness(steps: Sequence[float], values: Sequence[float]) -> Flatness:
    """The flatness of a curve (module docstring)."""
    x, y = np.asarray(steps, dtype=float), np.asarray(values, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    nan = float("nan")
    if len(x) < MIN_POINTS:
        return Flatness(nan, nan, nan, None)
    start = x[-1] - TAIL * (x[-1] - x[0])
    xt, yt = x[x >= start], y[x >= start]
    if len(xt) < MIN_POINTS:
        return Flatness(nan, nan, nan, None)
    slope, intercept = (float(c) for c in np.polyfit(xt, yt, 1))
    resid = yt - (slope * xt + intercept)
    sxx = float(((xt - xt.mean()) ** 2).sum())
    se = float(np.sqrt((resid**2).sum() / (len(xt) - 2) / sxx)) if sxx > 0 else 0.0
    t = slope / se if se > 0 else (0.0 if slope == 0 else float("inf") * np.sign(slope))
    width = float(xt[-1] - xt[0])
    p5, p95 = np.percentile(y, [5, 95])
    spread = float(p95 - p5)
    change = 0.0 if spread <= 1e-12 * max(1.0, abs(float(p95))) else slope * width / spread
    return Flatness(slope * 1e6, change, float(t), abs(change) <= THRESHOLD or abs(t) <= T_MIN)


@dataclass(frozen=True)
class Convergence:
    """A run cell's convergence flag."""

    metric: Flatness
    """Its task-metric curve's."""
    ret: Flatness
    """Its return curve's."""

    @property
    def within_noise(self) -> bool:
        """Converged, but one of its curves only within its noise (`Flatness.within_noise`)."""
        return self.converged is True and (self.metric.within_noise or self.ret.within_noise)

    @property
    def converged(self) -> bool | None:
        """Both flat (True), either not (False), or not to be told (None)."""
        if self.metric.flat is False or self.ret.flat is False:
            return False
        if self.metric.flat is None or self.ret.flat is None:
            return None
        return True


def convergence(result: Mapping[str, Any], metric_key: str, scale: float = 1.0) -> Convergence:
    """A run cell's convergence from its result's curve (the task metric's record key
    `metric_key`, times `scale`, and `mean_return`)."""
    curve = result.get("curve", [])

    def of(key: str, factor: float) -> Flatness:
        pts = [(p["env_steps"], factor * p[key]) for p in curve if key in p and "env_steps" in p]
        return flatness(*zip(*pts, strict=True)) if pts else flatness([], [])

    return Convergence(of(metric_key, scale), of("mean_return", 1.0))
