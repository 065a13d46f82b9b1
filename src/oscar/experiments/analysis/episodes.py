"""Per-episode numbers of a grid's evaluations: each episode's metric with the parameters drawn
for it (an eval entry's `per_episode`, `oscar.rl.evaluate`), their spread, the drawn parameter
that explains the metric best, and the metric within that parameter's strata.

- Spread: the median and the 10th / 90th percentiles of the episodes' metric (linear
  interpolation between order statistics, as `oscar.rl.evaluate.statistics`).
- Explaining: the episodes of a controller's seeds are pooled, each episode's metric taken
  relative to its seed's mean, so that a parameter explains the spread within a policy and not
  the difference between the seeds' policies. Each scalar parameter (each component of a
  vector one, `name[i]`; parameters that do not vary are skipped) is cut into `BINS` bins at
  its quantiles (a parameter with at most `BINS` distinct values is grouped by value); its
  share of the variance is the between-bin sum of squares over the total (the correlation
  ratio eta squared of the binned parameter). Spearman's rank correlation (ties ranked by
  their mean rank) is given beside it. Under no effect the share of one parameter is about
  (bins - 1) / (episodes - 1); a parameter dominates when its share is at least `DOMINANT`.
  Shares are computed on `MIN_EPISODES` pooled episodes or more.
- Strata: the dominant parameter's bins, cut on the episodes of every controller of the task
  and distribution pooled (the same strata for all), and each controller's metric within each:
  a seed's number is its mean over its episodes in the stratum, then mean +- std over seeds as
  Table I's (`oscar.experiments.analysis.stats.Stat`).
- Paired: a grid's controllers of one seed are evaluated on the same drawn episodes, so the
  reference controller is compared with each other one episode by episode (`Paired`): the
  per-seed difference of their metrics, its mean +- std over seeds, and the share of episodes
  the reference wins.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from oscar.experiments.analysis.stats import Stat

BINS = 4
"""Bins of a parameter (its quartiles)."""
DOMINANT = 0.5
"""A parameter dominates a metric when its bins explain at least this share of its variance."""
MIN_EPISODES = 32
"""Fewest pooled episodes a parameter's share is computed on (with fewer, chance alone gives
each parameter a share of (BINS - 1) / (episodes - 1), 0.1 at 32, and the largest of some
thirty parameters far more)."""


@dataclass(frozen=True)
class Episodes:
    """One evaluation's episodes (E of them)."""

    seed: int
    """The seed of the run evaluated."""
    metric: np.ndarray
    """(E,) the task metric of each episode, in the tables' unit."""
    parameters: dict[str, np.ndarray]
    """Scalar parameter name (a vector one's component as `name[i]`) -> (E,) its drawn values."""


def episodes_of(entry: Mapping[str, Any], key: str, scale: float, seed: int) -> Episodes | None:
    """An eval entry's episodes (the metric `key` times `scale`), None where the entry has no
    per-episode record (an evaluation made before it existed) or no such metric."""
    per = entry.get("per_episode")
    if not isinstance(per, Mapping):
        return None
    values = per.get("metrics", {}).get(key)
    if values is None or not len(values):
        return None
    metric = scale * np.asarray(values, dtype=float)
    return Episodes(seed, metric, scalar_columns(per.get("parameters", {}), len(metric)))


def scalar_columns(parameters: Mapping[str, Any], count: int) -> dict[str, np.ndarray]:
    """Each parameter as (E,) columns: a scalar one as it is, a vector one (E, d) as `name[i]`
    (a larger one flattened after its first axis); one with another episode count is dropped."""
    out = {}
    for name, values in parameters.items():
        a = np.asarray(values, dtype=float)
        if a.ndim == 0 or a.shape[0] != count:
            continue
        if a.ndim == 1:
            out[name] = a
        else:
            flat = a.reshape(count, -1)
            out.update({f"{name}[{i}]": flat[:, i] for i in range(flat.shape[1])})
    return out


def spread(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """(median, p10, p90) of the values."""
    med, p10, p90 = np.percentile(np.asarray(values, dtype=float), [50, 10, 90])
    return float(med), float(p10), float(p90)


@dataclass(frozen=True)
class Strata:
    """A parameter's bins: by value (`values`) or between inner quantile edges (`edges`)."""

    parameter: str
    """The parameter's name."""
    values: tuple[float, ...] = ()
    """The distinct values, each its own stratum (a parameter with at most `BINS` values)."""
    edges: tuple[float, ...] = ()
    """The inner edges: stratum k holds edges[k - 1] <= x < edges[k]."""

    @classmethod
    def of(cls, parameter: str, x: np.ndarray, bins: int = BINS) -> Strata:
        """The strata of a parameter's pooled values."""
        distinct = np.unique(x)
        if len(distinct) <= bins:
            return cls(parameter, values=tuple(float(v) for v in distinct))
        inner = np.quantile(x, np.linspace(0, 1, bins + 1)[1:-1])
        return cls(parameter, edges=tuple(float(e) for e in np.unique(inner)))

    @property
    def count(self) -> int:
        return len(self.values) if self.values else len(self.edges) + 1

    def assign(self, x: np.ndarray) -> np.ndarray:
        """(E,) the stratum index of each value."""
        if self.values:
            return np.abs(x[:, None] - np.asarray(self.values)[None, :]).argmin(axis=1)
        return np.searchsorted(np.asarray(self.edges), x, side="right")

    def label(self, k: int) -> str:
        """Stratum k in words ("= 1", "< 0.02", "0.02–0.05", ">= 0.05")."""
        if self.values:
            return f"= {self.values[k]:.4g}"
        if k == 0:
            return f"< {self.edges[0]:.4g}"
        if k == len(self.edges):
            return f">= {self.edges[-1]:.4g}"
        return f"{self.edges[k - 1]:.4g}–{self.edges[k]:.4g}"


def variance_share(x: np.ndarray, y: np.ndarray, bins: int = BINS) -> float:
    """The share of y's variance that x's strata explain (between-strata sum of squares over
    the total; 0 where y does not vary)."""
    y = np.asarray(y, dtype=float)
    total = float(((y - y.mean()) ** 2).sum())
    if total <= 0:
        return 0.0
    labels = Strata.of("x", np.asarray(x, dtype=float), bins).assign(np.asarray(x, dtype=float))
    between = sum(
        int((labels == k).sum()) * (float(y[labels == k].mean()) - float(y.mean())) ** 2
        for k in np.unique(labels)
    )
    return between / total


def ranks(a: np.ndarray) -> np.ndarray:
    """(n,) ranks 0..n-1 of the values, ties given their mean rank."""
    values, inverse, counts = np.unique(a, return_inverse=True, return_counts=True)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return (start + (counts - 1) / 2.0)[inverse]


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (nan where either does not vary)."""
    rx, ry = ranks(np.asarray(x, dtype=float)), ranks(np.asarray(y, dtype=float))
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


@dataclass(frozen=True)
class Fit:
    """How much one parameter explains of a controller's metric."""

    parameter: str
    share: float
    """Variance share of its bins (`variance_share`), of the seed-centred metric."""
    rho: float
    """Spearman's rank correlation with the seed-centred metric."""
    episodes: int
    """Pooled episodes it was computed on."""


def centred(records: Sequence[Episodes]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The pooled metric, each episode relative to its seed's mean, and the parameters every
    record has, pooled in the same order."""
    names = set.intersection(*(set(r.parameters) for r in records)) if records else set()
    metric = np.concatenate([r.metric - r.metric.mean() for r in records]) if records else []
    params = {n: np.concatenate([r.parameters[n] for r in records]) for n in sorted(names)}
    return np.asarray(metric, dtype=float), params


def explain(records: Sequence[Episodes], bins: int = BINS) -> list[Fit]:
    """Every varying parameter's fit to the metric, the best (largest share) first; empty with
    fewer than `MIN_EPISODES` episodes."""
    y, params = centred(records)
    if len(y) < MIN_EPISODES:
        return []
    fits = [
        Fit(name, variance_share(x, y, bins), spearman(x, y), len(y))
        for name, x in params.items()
        if np.unique(x).size > 1
    ]
    return sorted(fits, key=lambda f: -f.share)


def pooled_parameter(records: Sequence[Episodes], parameter: str) -> np.ndarray:
    """A parameter's values over the records that have it."""
    parts = [r.parameters[parameter] for r in records if parameter in r.parameters]
    return np.concatenate(parts) if parts else np.array([])


def stratum_stats(records: Sequence[Episodes], strata: Strata) -> list[Stat | None]:
    """Per stratum, the metric over seeds: each seed's mean over its episodes in the stratum."""
    per_seed: list[list[float]] = [[] for _ in range(strata.count)]
    for r in records:
        if strata.parameter not in r.parameters:
            continue
        labels = strata.assign(r.parameters[strata.parameter])
        for k in range(strata.count):
            if (labels == k).any():
                per_seed[k].append(float(r.metric[labels == k].mean()))
    return [Stat.of(v) for v in per_seed]


def same_episodes(a: Episodes, b: Episodes) -> bool:
    """Whether two evaluations ran the same episodes: the same count and every parameter drawn
    alike (a grid's controllers of one seed are evaluated on one draw, `oscar.rl.evaluate`)."""
    if len(a.metric) != len(b.metric) or set(a.parameters) != set(b.parameters):
        return False
    return all(
        np.array_equal(a.parameters[k], b.parameters[k], equal_nan=True) for k in a.parameters
    )


@dataclass(frozen=True)
class Paired:
    """A reference controller against another on the episodes both ran, seed by seed.

    With d_e = m_ref,e - m_other,e for each paired episode e of seed s (the metric in the
    tables' unit), the seed's difference is D_s = mean_e d_e, which is also the difference of
    the two evaluations' means. The difference is beyond the seeds' spread when
    |mean_s D_s| > std_s D_s (sample std, n - 1) over two or more seeds."""

    seeds: tuple[int, ...]
    """The seeds both evaluated on the same episodes."""
    differences: np.ndarray
    """(S,) D_s, the reference's metric minus the other's, per seed."""
    wins: int
    """Paired episodes on which the reference is strictly better."""
    episodes: int
    """Paired episodes in all."""

    @property
    def stat(self) -> Stat:
        """Mean +- std over seeds of D_s."""
        stat = Stat.of(list(self.differences))
        assert stat is not None  # `paired` builds none without a seed
        return stat

    @property
    def beyond_spread(self) -> bool | None:
        """|mean D| > std D over the seeds; None with one seed (no spread to compare with)."""
        if len(self.seeds) < 2:
            return None
        return abs(self.stat.mean) > self.stat.std


def paired(
    reference: Sequence[Episodes], other: Sequence[Episodes], higher_is_better: bool
) -> Paired | None:
    """The reference against the other on the seeds where both ran the same episodes (None
    where there are none)."""
    theirs = {r.seed: r for r in other}
    seeds, diffs, wins, count = [], [], 0, 0
    for r in sorted(reference, key=lambda e: e.seed):
        o = theirs.get(r.seed)
        if o is None or not same_episodes(r, o):
            continue
        d = r.metric - o.metric
        seeds.append(r.seed)
        diffs.append(float(d.mean()))
        wins += int((d > 0).sum() if higher_is_better else (d < 0).sum())
        count += len(d)
    if not seeds:
        return None
    return Paired(tuple(seeds), np.asarray(diffs), wins, count)
