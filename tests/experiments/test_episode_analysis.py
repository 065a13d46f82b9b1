"""The report's per-episode analysis and convergence flags on synthetic grids whose truth is
known: a metric driven by one drawn parameter (the report must name it and give its strata
exactly), a metric driven by none, curves that are flat or still falling, and the headline
figures of a three-task grid."""

import math

import numpy as np
import pytest

from oscar.experiments.analysis.convergence import THRESHOLD, convergence, flatness
from oscar.experiments.analysis.episodes import (
    DOMINANT,
    Episodes,
    Strata,
    explain,
    paired,
    spearman,
    variance_share,
)
from oscar.experiments.analysis.report import build_report
from oscar.experiments.scheduler.cells import expand
from oscar.experiments.scheduler.griddir import GridDir, prepare
from oscar.experiments.specs import EvalSpec, ExperimentSpec, Size
from oscar.files import write_json

SEEDS = (1, 2, 3)
E = 32
RADII = (0.03, 0.04, 0.05, 0.06)


def _spec(**kw) -> ExperimentSpec:
    base = dict(
        name="episodes",
        description="A fixture grid.",
        version=1,
        tasks=("pour",),
        controllers=("joint_position", "osc", "oscar"),
        seeds=SEEDS,
        pretrain=Size(4, 2),
        train={"pour": Size(4, 2)},
        eval=EvalSpec(distributions=("zero_shot",)),
        finetune=None,
        accuracy=None,
    )
    return ExperimentSpec(**{**base, **kw})


def _eval_result(grid: GridDir, cid: str, fill: np.ndarray, params: dict) -> None:
    per = {
        "env": [i % 4 for i in range(len(fill))],
        "metrics": {"return": [0.0] * len(fill), "fill_fraction": fill.tolist()},
        "parameters": {k: np.asarray(v).tolist() for k, v in params.items()},
    }
    summary = {
        "fill_fraction": {"mean": float(fill.mean()), "std": float(fill.std(ddof=1))},
        "return": {"mean": 0.0, "std": 0.0},
        "episodes": len(fill),
        "per_episode": per,
    }
    write_json(grid.result_path(cid), {"cell": cid, "eval": summary})


def _params(rng: np.random.Generator) -> dict:
    """The cup's radius cycles through RADII (8 episodes each); everything else is noise."""
    return {
        "cup_radius": np.tile(RADII, E // len(RADII)),
        "cup_height": rng.uniform(0.04, 0.08, E),
        "cup_xy": rng.uniform(-0.1, 0.1, (E, 2)),
        "ball_density": rng.uniform(500, 1500, E),
        "friction": rng.uniform(0, 0.3, (E, 7)),
    }


@pytest.fixture
def driven(tmp_path):
    """OSC fills 10 % of the small cups and 90 % of the large ones; OSCAR 60 % of every cup;
    joint position a random fill of 0-5 % that no parameter drives."""
    grid = prepare(_spec(), tmp_path / "grid")
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        params = _params(rng)
        small = params["cup_radius"] < 0.045
        fills = {
            "osc": np.where(small, 0.1, 0.9),
            "oscar": np.full(E, 0.6),
            "joint_position": rng.uniform(0.0, 0.05, E),
        }
        for ctrl, fill in fills.items():
            _eval_result(grid, f"pour/{ctrl}/s{seed}/eval-zero_shot", fill, params)
    return grid


def test_the_report_names_the_driving_parameter_and_its_strata(driven):
    text, _ = build_report(driven.root, figures=False)
    section = text.split("## Per episode")[1].split("## Reading")[0]
    # the spread: half the episodes at 10 %, half at 90 %, in every seed
    assert "| pour | OSC | 96 | 50.0 (10.0–90.0) | 50.0 (10.0–90.0) | 50.0 (10.0–90.0) |" in section
    assert "| pour | OSCAR | 96 | 60.0 (60.0–60.0) |" in section
    # OSC's metric is the cup radius's alone: its bins explain all of it, ranks agree
    assert "| pour | OSC | 96 | `cup_radius` (dominates) | 1.00 | +0.89 |" in section
    noise = next(
        ln for ln in section.splitlines() if ln.startswith("| pour | Joint Position | 96 | `")
    )
    assert "dominates" not in noise and float(noise.split("|")[5]) < DOMINANT
    # Table I's mean within the radius's strata (one per value), the best in bold
    strata = section.split("Within the strata of `cup_radius` (pour):")[1]
    assert (
        "| OSC | 50.0 ± 0.0 | 10.0 ± 0.0 | 10.0 ± 0.0 | **90.0 ± 0.0** | **90.0 ± 0.0** |" in strata
    )
    assert (
        "| OSCAR | 60.0 ± 0.0 | **60.0 ± 0.0** | **60.0 ± 0.0** | 60.0 ± 0.0 | 60.0 ± 0.0 |"
        in strata
    )
    assert "`cup_radius` = 0.03 (24 ep. each)" in strata  # 8 episodes x 3 seeds per controller
    assert "The best controller depends on `cup_radius`" in strata
    # OSCAR against the best other per stratum: 10 / 60 on the small cups, 90 / 60 on the large
    assert "= 0.03: 0.17 (against OSC); = 0.04: 0.17 (against OSC); = 0.05: 1.50" in strata


def test_oscar_is_paired_with_each_controller_on_the_same_episodes(driven):
    text, _ = build_report(driven.root, figures=False)
    section = text.split("## Per episode")[1].split("## Reading")[0]
    # OSCAR's 60 % against OSC's 10 / 90 % on half the cups each: +10 points every seed, ahead
    # on the 16 small cups of each seed's 32
    assert (
        "| pour (↑) | OSC | 3 | +10.0 ± 0.0 | +10.0, +10.0, +10.0 | 48/96 (50 %) | yes |" in section
    )
    jp = next(ln for ln in section.splitlines() if ln.startswith("| pour (↑) | Joint Position |"))
    assert "| 96/96 (100 %) | yes |" in jp
    reading = text.split("## Reading")[1].split("##")[0]
    assert (
        "On the same 96 episodes (3 seed(s)), OSCAR − OSC = +10.0 ± 0.0 per seed (beyond the "
        "seeds' spread); OSCAR is better on 48 of 96 episodes." in reading
    )


def test_pairs_skip_seeds_whose_episodes_differ_and_spread_is_told_from_a_difference():
    x = {"a": np.arange(4.0)}

    def rec(seed, metric, params=x):
        return Episodes(seed, np.asarray(metric, dtype=float), params)

    ref = [rec(1, [1, 2, 3, 4]), rec(2, [0, 0, 0, 0]), rec(3, [5, 5, 5, 5])]
    other = [rec(1, [0, 2, 3, 3]), rec(2, [1, 1, 1, 1]), rec(3, [3, 3, 3, 3])]
    p = paired(ref, other, higher_is_better=True)
    # per seed: (1 + 0 + 0 + 1) / 4 = 0.5, -1, +2; ref strictly better on 2 + 0 + 4 episodes
    assert p.seeds == (1, 2, 3) and np.allclose(p.differences, [0.5, -1.0, 2.0])
    assert (p.wins, p.episodes) == (6, 12)
    assert p.stat.mean == pytest.approx(0.5) and p.stat.std == pytest.approx(1.5)
    assert p.beyond_spread is False  # |0.5| < 1.5
    assert paired(ref, other, higher_is_better=False).wins == 4  # seed 2; ties win for neither
    # a seed drawn otherwise (another parameter value) is no pair: seeds 1 and 3 remain
    moved = [other[0], rec(2, [1, 1, 1, 1], {"a": np.arange(4.0) + 1}), other[2]]
    p = paired(ref, moved, higher_is_better=True)
    assert p.seeds == (1, 3) and p.beyond_spread is True  # 0.5 and 2: mean 1.25 > std 1.06
    assert paired(ref[:1], other[:1], True).beyond_spread is None  # one seed: no spread
    assert paired(ref, [rec(4, [0, 0, 0, 0])], True) is None


def test_variance_share_and_rank_correlation_on_closed_forms():
    x = np.repeat([1.0, 2.0, 3.0, 4.0], 10)
    assert variance_share(x, 3.0 * x) == pytest.approx(1.0)  # y a function of the bins
    assert variance_share(x, np.tile([0.0, 1.0], 20)) == pytest.approx(0.0)  # balanced in each
    assert variance_share(x, np.zeros(40)) == 0.0
    assert spearman(x, x**3) == pytest.approx(1.0) and spearman(x, -x) == pytest.approx(-1.0)
    assert math.isnan(spearman(x, np.ones(40)))
    # a continuous parameter is cut at its quartiles: four strata of ten
    c = np.linspace(0.0, 1.0, 40)
    s = Strata.of("c", c)
    assert s.count == 4 and np.bincount(s.assign(c)).tolist() == [10, 10, 10, 10]
    assert s.label(0).startswith("< ") and s.label(3).startswith(">= ")
    # an offset between seeds is not the parameter's doing: each seed is centred first
    rng = np.random.default_rng(0)
    recs = [
        Episodes(k, 100.0 * k + rng.normal(0, 1, 40), {"p": rng.uniform(0, 1, 40)})
        for k in range(3)
    ]
    fits = explain(recs)
    assert fits[0].parameter == "p" and fits[0].share < 0.2


def _curve(steps, values, returns=None):
    returns = values if returns is None else returns
    return {
        "curve": [
            {"env_steps": float(s), "Metric/tracking_error_mm": float(v), "mean_return": float(r)}
            for s, v, r in zip(steps, values, returns, strict=True)
        ]
    }


def test_a_flat_curve_and_one_still_falling_are_told_apart():
    steps = np.linspace(4096, 1e6, 200)
    tau = steps[-1] / 5  # the run lasts five time constants: flat at its end
    settled = 20 + 300 * np.exp(-steps / tau)
    falling = 20 + 300 * np.exp(-steps / (steps[-1] / 1.5))  # 1.5 of them: still falling
    noisy = 20 + np.random.default_rng(1).normal(0, 2, steps.size)
    f = flatness(steps, settled)
    assert f.flat is True and abs(f.change) <= THRESHOLD
    g = flatness(steps, falling)
    assert g.flat is False and g.change < -THRESHOLD and g.slope_per_m < 0
    # noise without a trend is not flagged for it; a trend through the same noise is
    still = flatness(steps, noisy)
    assert abs(still.change) > THRESHOLD and abs(still.t) <= 2 and still.flat is True
    assert still.within_noise and not f.within_noise
    assert flatness(steps, falling + (noisy - 20)).flat is False
    assert flatness(steps, np.full(steps.size, 7.0)).change == 0.0  # never moves: flat
    assert flatness(steps[:3], settled[:3]).flat is None  # too short to tell
    # a cell is converged only when its metric and its return are both flat
    assert convergence(_curve(steps, settled), "Metric/tracking_error_mm").converged is True
    rising = 1 - np.exp(-steps / (steps[-1] / 1.5))
    cell = convergence(_curve(steps, settled, rising), "Metric/tracking_error_mm")
    assert cell.metric.flat is True and cell.ret.flat is False and cell.converged is False


def test_headlines_of_a_three_task_grid(tmp_path):
    spec = _spec(
        tasks=("trace", "pour", "push"),
        controllers=("osc", "oscar"),
        train={t: Size(4, 2) for t in ("trace", "pour", "push")},
        eval=EvalSpec(distributions=("zero_shot",)),
    )
    grid = prepare(spec, tmp_path / "grid")
    zero_shot = {
        "trace": ("tracking_error_mm", {"osc": 30.0, "oscar": 20.0}),
        "pour": ("fill_fraction", {"osc": 0.2, "oscar": 0.5}),
        "push": ("completed", {"osc": 0.4, "oscar": 0.1}),
    }
    steps = np.linspace(4096, 1e6, 100)
    flat, falling = 20 + 0 * steps, 300 - 2e-4 * steps
    for t, (key, means) in zero_shot.items():
        for ctrl, mean in means.items():
            for seed in SEEDS:
                cid = f"{t}/{ctrl}/s{seed}/eval-zero_shot"
                write_json(
                    grid.result_path(cid),
                    {
                        "cell": cid,
                        "eval": {
                            key: {"mean": mean, "std": 0.0},
                            "return": {"mean": 0.0, "std": 0.0},
                        },
                    },
                )
        for seed in SEEDS:  # trace's OSC seed 3 still falling, the other train cells flat
            for ctrl in ("osc", "oscar"):
                values = falling if (t, ctrl, seed) == ("trace", "osc", 3) else flat
                cid = f"{t}/{ctrl}/s{seed}/train"
                c = _curve(steps, values)
                for p in c["curve"]:
                    p[f"Metric/{key}"] = p.pop("Metric/tracking_error_mm")
                write_json(grid.result_path(cid), {"cell": cid, **c})
    write_json(grid.state_path("push/osc/s1/eval-zero_shot"), {"status": "failed", "error": "x"})
    grid.result_path("push/osc/s1/eval-zero_shot").unlink()
    text, heads = build_report(grid.root, figures=False)
    assert heads["cells_total"] == len(expand(spec)) == 3 + 3 * 2 * 3 * 2  # pretrain, train, eval
    assert heads["cells_done"] == 35 and heads["cells_failed"] == 1
    assert heads["cells_not_converged"] == 1
    assert heads["trace_oscar_vs_best_baseline_zero_shot"] == pytest.approx(20 / 30, abs=1e-3)
    assert heads["pour_oscar_vs_best_baseline_zero_shot"] == pytest.approx(0.2 / 0.5, abs=1e-3)
    assert heads["push_oscar_vs_best_baseline_zero_shot"] == pytest.approx(0.4 / 0.1, abs=1e-3)
    conv = text.split("## Convergence")[1].split("##")[0]
    assert "| trace | OSC | train | +0.0 % / +0.0 %: flat | +0.0 % / +0.0 %: flat |" in conv
    assert "**not converged**" in conv.split("| trace | OSC | train |")[1].split("\n")[0]
    assert "| pour | OSCAR | train | +0.0 % / +0.0 %: flat |" in conv
