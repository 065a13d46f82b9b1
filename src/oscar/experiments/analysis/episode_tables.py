"""The report's per-episode sections, as markdown lines, from the evaluations that recorded
their episodes (`oscar.experiments.analysis.episodes` says how each number is computed):

- the spread of each cell's episodes (median, 10th and 90th percentile), per seed and pooled;
- per controller, the drawn parameter that explains its metric best (variance share of its
  quartile bins, Spearman's rho), and the runner-up;
- where one parameter dominates a controller's metric, Table I's mean within that parameter's
  strata for every controller, the best in each stratum, and what that means for the
  comparison;
- the reference controller against each other one on the same episodes (paired, seed by seed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oscar.experiments.analysis.episodes import (
    BINS,
    DOMINANT,
    MIN_EPISODES,
    Paired,
    Strata,
    explain,
    paired,
    pooled_parameter,
    spread,
    stratum_stats,
)
from oscar.experiments.analysis.results import PHASES, Results, variant_label
from oscar.experiments.analysis.stats import Stat, best_variant, bold_best, ratio_to_best
from oscar.tasks.registry import task_metric


def episode_phases(res: Results) -> list[str]:
    """The phases whose evaluations the per-episode sections cover."""
    spec = res.spec
    out = [p for p in ("zero_shot", "train") if p in spec.eval.distributions]
    return out + (["finetune"] if spec.finetune else [])


def _range(values: Sequence[float] | np.ndarray) -> str:
    med, p10, p90 = spread(values)
    return f"{med:.1f} ({p10:.1f}–{p90:.1f})"


def spread_table(res: Results, phase: str) -> list[str]:
    """Each controller's episodes on a phase: median (p10–p90), pooled over seeds and per
    seed."""
    spec = res.spec
    seeds = list(spec.seeds)
    rows = []
    for t in spec.tasks:
        for v in spec.controllers:
            records = res.episodes(t, v, phase)
            if not records:
                continue
            by_seed = {r.seed: r for r in records}
            pooled = [x for r in records for x in r.metric]
            cells = [_range(by_seed[s].metric) if s in by_seed else "–" for s in seeds]
            rows.append(
                "| "
                + " | ".join([t, variant_label(v), str(len(pooled)), _range(pooled), *cells])
                + " |"
            )
    if not rows:
        return ["No evaluation here recorded its episodes (eval.json's `per_episode`)."]
    head = ["task", "controller", "episodes", "all seeds", *[f"seed {s}" for s in seeds]]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows]


def explain_table(res: Results, phase: str) -> tuple[list[str], dict[str, list[str]]]:
    """Per controller, the parameter that explains its metric best on a phase, and the
    runner-up; markdown lines and the dominating parameters: task -> parameters that explain
    at least `DOMINANT` of some controller's variance."""
    spec = res.spec
    rows, dominant = [], {}
    for t in spec.tasks:
        for v in spec.controllers:
            fits = explain(res.episodes(t, v, phase))
            if not fits:
                continue
            best = fits[0]
            nxt = f"`{fits[1].parameter}` ({fits[1].share:.2f})" if len(fits) > 1 else "–"
            rho = "n/a" if best.rho != best.rho else f"{best.rho:+.2f}"
            mark = " (dominates)" if best.share >= DOMINANT else ""
            rows.append(
                f"| {t} | {variant_label(v)} | {best.episodes} | `{best.parameter}`{mark} | "
                f"{best.share:.2f} | {rho} | {nxt} |"
            )
            if best.share >= DOMINANT and best.parameter not in dominant.get(t, []):
                dominant.setdefault(t, []).append(best.parameter)
    if not rows:
        return ["No evaluation on this distribution recorded its episodes."], {}
    head = [
        "task",
        "controller",
        "episodes",
        "parameter",
        "variance share",
        "Spearman ρ",
        "next (share)",
    ]
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *rows], dominant


def strata_table(res: Results, phase: str, task: str, parameter: str) -> list[str]:
    """Table I's mean within a parameter's strata, every controller of the task; the best in
    each stratum and a reading of the comparison."""
    spec = res.spec
    m = task_metric(task)
    records = {v: res.episodes(task, v, phase) for v in spec.controllers}
    pooled = [pooled_parameter(r, parameter) for r in records.values() if r]
    x = np.concatenate(pooled) if pooled else np.array([])
    if not x.size:
        return []
    strata = Strata.of(parameter, x)
    per_controller = [strata.assign(p) for p in pooled]
    stats = {v: stratum_stats(r, strata) for v, r in records.items() if r}
    head = [
        "controller",
        "all episodes",
        *[
            f"`{parameter}` {strata.label(k)} ({_episodes_each(per_controller, k)})"
            for k in range(strata.count)
        ],
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    best = [
        bold_best({v: s[k] for v, s in stats.items()}, m.higher_is_better)
        for k in range(strata.count)
    ]
    for v, per in stats.items():
        overall = res.metric(task, v, phase)[0]
        row = [variant_label(v), overall.text(1, len(spec.seeds)) if overall else "–"]
        for k, s in enumerate(per):
            cell = s.text(1, len(spec.seeds)) if s else "–"
            row.append(f"**{cell}**" if s and best[k] == v else cell)
        lines.append("| " + " | ".join(row) + " |")
    return lines + ["", *_strata_reading(res, task, phase, strata, stats)]


def _episodes_each(labels: list[np.ndarray], k: int) -> str:
    """How many episodes each controller has in stratum `k` (its seeds pooled): one count where
    they agree (the controllers of a seed share their draws), else the range."""
    counts = sorted({int((lab == k).sum()) for lab in labels})
    n = str(counts[0]) if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
    return f"{n} ep. each"


def _strata_reading(
    res: Results, task: str, phase: str, strata: Strata, stats: dict[str, list[Stat | None]]
) -> list[str]:
    spec = res.spec
    m = task_metric(task)
    overall = {v: res.metric(task, v, phase)[0] for v in stats}
    winner = best_variant(overall, m.higher_is_better)
    per_stratum = [
        best_variant({v: s[k] for v, s in stats.items()}, m.higher_is_better)
        for k in range(strata.count)
    ]
    out = [
        "Best in each stratum: "
        + "; ".join(
            f"{strata.label(k)}: {variant_label(b) if b else '–'}"
            for k, b in enumerate(per_stratum)
        )
        + "."
    ]
    if winner is not None and all(b == winner for b in per_stratum if b):
        out.append(
            f"{variant_label(winner)}, best over all episodes, is best in every stratum: the "
            f"mix of `{strata.parameter}` the distribution draws does not decide the ordering's "
            "winner."
        )
    elif winner is not None:
        out.append(
            f"The best controller depends on `{strata.parameter}`: the mean over all episodes "
            f"({variant_label(winner)} best) ranks the controllers by the mix of strata the "
            "distribution draws."
        )
    ref = spec.reference
    if ref in stats:
        ratios = []
        for k in range(strata.count):
            others = {v: s[k] for v, s in stats.items() if v != ref}
            b = best_variant(others, m.higher_is_better)
            r = stats[ref][k]
            best = others[b] if b is not None else None
            if best is not None and r is not None:
                ratio = ratio_to_best(r.mean, best.mean, m.higher_is_better)
                ratios.append(f"{strata.label(k)}: {ratio:.2f} (against {variant_label(b)})")
        if ratios:
            out.append(
                f"{variant_label(ref)} over the best other controller per stratum (below 1: "
                f"{variant_label(ref)} better): " + "; ".join(ratios) + "."
            )
    return out


def _pair(res: Results, task: str, phase: str, other: str) -> Paired | None:
    """The grid's reference controller against `other` on a phase's shared episodes."""
    return paired(
        res.episodes(task, res.spec.reference, phase),
        res.episodes(task, other, phase),
        task_metric(task).higher_is_better,
    )


def paired_table(res: Results, phase: str) -> list[str]:
    """The reference controller against each other one on the episodes both ran, per task: the
    per-seed difference of the metric (`oscar.experiments.analysis.episodes.Paired`), its mean
    ± std over seeds, the episodes the reference wins, and whether the difference is beyond the
    seeds' spread."""
    spec = res.spec
    ref = variant_label(spec.reference)
    rows = []
    for t in spec.tasks:
        m = task_metric(t)
        for v in spec.controllers:
            p = _pair(res, t, phase, v) if v != spec.reference else None
            if p is None:
                continue
            per = ", ".join(f"{d:+.1f}" for d in p.differences)
            beyond = {None: "one seed", True: "yes", False: "no"}[p.beyond_spread]
            rows.append(
                f"| {t} ({'↑' if m.higher_is_better else '↓'}) | {variant_label(v)} | "
                f"{len(p.seeds)} | {p.stat.mean:+.1f} ± {p.stat.std:.1f} | {per} | "
                f"{p.wins}/{p.episodes} ({100 * p.wins / p.episodes:.0f} %) | {beyond} |"
            )
    if not rows:
        return []
    head = [
        "task",
        "controller",
        "seeds",
        f"{ref} − controller (mean ± std over seeds)",
        "per seed",
        f"episodes {ref} better",
        "beyond the seeds' spread",
    ]
    return [
        f"{ref} against each controller on the same episodes: per seed, the mean over its "
        f"episodes of {ref}'s metric minus the controller's (the tables' unit; where lower is "
        f"better, ↓, a negative difference is {ref}'s advantage); beyond the seeds' spread "
        "when |mean| > std over seeds.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *rows,
    ]


def paired_verdict(res: Results, task: str, phase: str, other: str) -> str | None:
    """One sentence on the reference against `other` on the same episodes of a phase (None
    where they ran none alike)."""
    p = _pair(res, task, phase, other)
    if p is None:
        return None
    ref = variant_label(res.spec.reference)
    spread_word = {
        None: "one seed, no spread to compare with",
        True: "beyond the seeds' spread",
        False: "within the seeds' spread",
    }[p.beyond_spread]
    return (
        f"On the same {p.episodes} episodes ({len(p.seeds)} seed(s)), {ref} − "
        f"{variant_label(other)} = {p.stat.mean:+.1f} ± {p.stat.std:.1f} per seed "
        f"({spread_word}); {ref} is better on {p.wins} of {p.episodes} episodes."
    )


def episode_sections(res: Results) -> list[str]:
    """The per-episode sections of the report (markdown lines)."""
    lines = [
        "",
        "## Per episode: the spread, and the drawn parameter that explains it",
        "",
        "Each cell's evaluation episodes: median (10th–90th percentile) of the task metric, "
        "pooled over seeds and per seed. The parameter that explains a controller's metric "
        "best: the episodes of its seeds pooled, each relative to its seed's mean; each drawn "
        f"parameter (a vector's components apart) cut into {BINS} quantile bins (by value "
        f"where it takes at most {BINS}), its variance share the between-bin sum of squares "
        "over the total (eta squared; about (bins - 1) / (episodes - 1) where it has no "
        f"effect), Spearman's rank correlation beside it; it dominates at a share of "
        f"{DOMINANT} or more, and then the task metric is also given within its strata "
        "(a seed's mean over its episodes in the stratum; mean ± std over seeds; the strata "
        "cut on every controller's episodes, their counts those of all controllers). Shares "
        f"need {MIN_EPISODES} pooled episodes or more.",
    ]
    phases = episode_phases(res)
    if not any(
        res.episodes(t, v, p) for t in res.spec.tasks for v in res.spec.controllers for p in phases
    ):
        return lines + [
            "",
            "No evaluation of this grid recorded its episodes (eval.json's `per_episode`; "
            "evaluations made before it have only their summaries).",
        ]
    for phase in phases:
        lines += ["", f"### {PHASES[phase][0].upper()}{PHASES[phase][1:]}", ""]
        lines += spread_table(res, phase)
        pairs = paired_table(res, phase)
        if pairs:
            lines += ["", *pairs]
        table, dominant = explain_table(res, phase)
        if table[0].startswith("|"):
            lines += ["", *table]
        for task, params in dominant.items():
            for p in params:
                lines += ["", f"Within the strata of `{p}` ({task}):", ""]
                lines += strata_table(res, phase, task, p)
    return lines
