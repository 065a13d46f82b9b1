"""The report from fixture result files with known numbers: Table I's means, stds, best and
Delta, the finetune's env steps to 90 %, Table II, the model accuracy, the headline figures,
and failed cells."""

import math
from pathlib import Path

import pytest

from oscar.experiments.analysis.report import build_report, write_report
from oscar.experiments.analysis.stats import (
    delta_over_best,
    mean_curve,
    ratio_to_best,
    steps_to_fraction,
)
from oscar.experiments.scheduler.cells import expand
from oscar.experiments.scheduler.griddir import GridDir, prepare
from oscar.experiments.specs import AccuracySpec, EvalSpec, ExperimentSpec, FinetuneSpec, Size
from oscar.files import write_json

SEEDS = (1, 2, 3)
ZERO_SHOT = {  # task -> controller -> per-seed eval means (in eval.json's units)
    "trace": {
        "osc": [30.0, 32.0, 34.0],
        "joint_position": [24.0, 25.0, 26.0],
        "oscar": [20.0, 21.0, 22.0],
    },
    "pour": {
        "osc": [0.01, 0.02, 0.03],
        "joint_position": [0.05, 0.05, 0.05],
        "oscar": [0.70, 0.80],
    },
}
KEYS = {"trace": "tracking_error_mm", "pour": "fill_fraction"}


def _spec(**kw) -> ExperimentSpec:
    base = dict(
        name="fixture",
        description="A fixture grid.",
        version=1,
        tasks=("trace", "pour"),
        controllers=("osc", "joint_position", "oscar"),
        seeds=SEEDS,
        pretrain=Size(4, 2),
        train={"trace": Size(4, 2), "pour": Size(4, 2)},
        eval=EvalSpec(),
        finetune=FinetuneSpec(iterations=5),
        accuracy=AccuracySpec(),
    )
    return ExperimentSpec(**{**base, **kw})


def _result(grid: GridDir, cid: str, **data) -> None:
    write_json(grid.result_path(cid), {"cell": cid, **data})


def _eval(key: str, mean: float, ret: float = 0.0) -> dict:
    return {
        "eval": {
            key: {"mean": mean, "std": 0.0},
            "return": {"mean": ret, "std": 0.0},
            "episodes": 4,
        }
    }


@pytest.fixture
def comparison(tmp_path):
    spec = _spec()
    grid = prepare(spec, tmp_path / "grid")
    for task, rows in ZERO_SHOT.items():
        for ctrl, values in rows.items():
            for seed, v in zip(SEEDS, values, strict=False):
                _result(grid, f"{task}/{ctrl}/s{seed}/eval-zero_shot", **_eval(KEYS[task], v))
    finetune_curve = [
        {
            "iteration": i,
            "env_steps": 4096 * (i + 1),
            "Metric/tracking_error_mm": v,
            "mean_return": 10.0 * i,
        }
        for i, v in enumerate([100, 60, 30, 22, 20])
    ]
    for seed in SEEDS:
        _result(
            grid,
            f"trace/oscar/s{seed}/finetune",
            curve=finetune_curve,
            iterations=5,
            timing={"iteration_s": 2.0 + seed, "wall_s": 60.0},
        )
        _result(
            grid,
            f"trace/oscar/s{seed}/accuracy-zero_shot",
            accuracy={"H_rel_err": 0.1 * seed, "gravity_err_nm": 1.0, "torque_nmse": 0.5},
        )
    write_json(
        grid.state_path("trace/osc/s3/finetune"),
        {
            "status": "failed",
            "error": "boom (exit code 1)",
            "log": "cells/trace/osc/s3/finetune/log.txt",
        },
    )
    data = grid.read_grid()
    data["sessions"] = [{"wall_s": 600.0, "executor": "local", "workers": 2}, {"wall_s": 300.0}]
    write_json(grid.root / "grid.json", data)
    return spec, grid


def test_table_i_means_stds_best_and_delta(comparison):
    spec, grid = comparison
    text, heads = build_report(grid.root, figures=False)
    table = text.split("## Table I")[1].split("Sources:")[0]
    assert "| OSC | 32.0 ± 2.0 | 26.1 ± 5.3 | 2.0 ± 1.0 | 0.6 ± 0.2 |" in table
    assert "| Joint Position | 25.0 ± 1.0 | 24.4 ± 34.2 | 5.0 ± 0.0 | 1.9 ± 2.7 |" in table
    # OSCAR is best on both (bold); pour has 2 of 3 seeds: std of [70, 80] with n - 1
    assert "| OSCAR | **21.0 ± 1.0** | 20.0 ± 2.3 | **75.0 ± 7.1 (2/3)** | 73.8 ± 9.2 |" in table
    # Delta: trace (25 - 21) / 25, pour (75 - 5) / 5; the paper's own +18 % and +3784 %
    assert "| Δ over the best baseline | +16.0 % | +18.0 % | +1400.0 % | +3784.2 % |" in table
    assert (
        heads["trace_zero_shot_oscar"] == 21.0 and heads["trace_zero_shot_joint_position"] == 25.0
    )
    assert heads["pour_zero_shot_oscar"] == 75.0
    assert heads["trace_oscar_vs_best_baseline_zero_shot"] == pytest.approx(21 / 25, abs=1e-3)
    assert heads["pour_oscar_vs_best_baseline_zero_shot"] == pytest.approx(5 / 75, abs=1e-3)
    assert (
        "`runs/trace/oscar/s1/train`, `runs/trace/oscar/s2/train`, `runs/trace/oscar/s3/train`"
        in text
    )


def test_finetune_accuracy_failed_cells_and_headlines(comparison):
    spec, grid = comparison
    path, heads = write_report(grid.root)
    text = path.read_text()
    finetune = text.split("after finetuning")[1].split("Sources:")[0]
    # final level 20 mm; 90 % of it is 20 / 0.9 = 22.2 mm, first reached at 16384 steps
    assert "| OSCAR | – | 16 k |" in finetune
    assert "| trace | OSCAR | – | – | – | 0.200 ± 0.100 | 1.00 ± 0.00 | 0.500 ± 0.000 |" in text
    assert (
        "`trace/osc/s3/finetune`: boom (exit code 1) (log: `cells/trace/osc/s3/finetune/log.txt`)"
        in text
    )
    assert "| finetune | trace | OSCAR | 3 | 4 |" in text  # median s per iteration of 3, 4, 5
    assert (grid.root / "figures" / "learning_curves_finetune.png").is_file()
    total = len(expand(spec))
    done = 3 * 3 + 2 * 3 + 2 + 3 + 3
    assert heads["cells_total"] == total and heads["cells_done"] == done
    assert heads["cells_failed"] == 1 and heads["grid_wall_minutes"] == 15.0
    tail = text.rstrip().split("\n")[-len(heads) - 1 : -1]
    assert tail == [f"{k} = {v}" for k, v in heads.items()]  # the headlines end the report
    assert list(heads)[:5] == [
        "cells_total",
        "cells_done",
        "cells_failed",
        "cells_not_converged",
        "grid_wall_minutes",
    ]
    assert heads["cells_not_converged"] == 3  # the finetunes' 5 points: too short to tell


def test_the_finetune_distribution_before_and_after_finetuning_are_separate_tables(tmp_path):
    """A spec that also evaluates its trained runs on the finetune distribution shows them as
    their own table, before the finetuned runs' table; neither reads the other's cells."""
    spec = _spec(
        tasks=("trace",),
        train={"trace": Size(4, 2)},
        eval=EvalSpec(distributions=("train", "zero_shot", "finetune")),
    )
    grid = prepare(spec, tmp_path / "grid")
    before = {"osc": [40.0, 44.0, 42.0], "oscar": [50.0, 52.0, 54.0]}
    after = {"osc": [47.0, 49.0, 51.0], "oscar": [45.0, 45.0, 45.0]}
    for ctrl in before:
        for seed, b, a in zip(SEEDS, before[ctrl], after[ctrl], strict=True):
            _result(grid, f"trace/{ctrl}/s{seed}/eval-finetune", **_eval(KEYS["trace"], b, 1.0))
            _result(grid, f"trace/{ctrl}/s{seed}/finetune-eval", **_eval(KEYS["trace"], a, 2.0))
    text, _ = build_report(grid.root, figures=False)
    start = text.split("## The task metric on the finetune distribution, before finetuning")[1]
    start = start.split("Sources:")[0]
    end = text.split("## The task metric on the finetune distribution, after finetuning")[1]
    end = end.split("Sources:")[0]
    assert text.index("before finetuning") < text.index("after finetuning")
    assert "| OSC | **42.0 ± 2.0** |" in start and "| OSCAR | 52.0 ± 2.0 |" in start
    assert "| OSC | 49.0 ± 2.0 | – |" in end and "| OSCAR | **45.0 ± 0.0** | – |" in end
    returns = text.split("## Episode return")[1].split("##")[0]
    assert "finetune distribution, before finetuning ↑" in returns
    assert "| trace | OSC | – | – | 1.0 ± 0.0 | 2.0 ± 0.0 |" in returns


def test_table_ii_train_return_and_zero_shot_degradation(tmp_path):
    spec = _spec(
        tasks=("pour",),
        train={"pour": Size(4, 2)},
        finetune=None,
        layout="ablation",
        controllers=("oscar", "oscar_additive", "oscar_base_scratch"),
    )
    grid = prepare(spec, tmp_path / "ablation")
    returns = {
        "oscar": ([840, 844, 848], [780, 782, 784]),
        "oscar_additive": ([810, 813, 816], [700, 704, 708]),
        "oscar_base_scratch": ([760, 760, 760], [665, 665, 665]),
    }
    for ctrl, (train, zero) in returns.items():
        for seed, tr, zs in zip(SEEDS, train, zero, strict=True):
            _result(grid, f"pour/{ctrl}/s{seed}/eval-train", **_eval("fill_fraction", 0.5, tr))
            _result(grid, f"pour/{ctrl}/s{seed}/eval-zero_shot", **_eval("fill_fraction", 0.4, zs))
    text, _ = build_report(grid.root, figures=False)
    table = text.split("## Table II")[1]
    assert "| OSCAR | **844 ± 4** | **-62 ± 2** | 844 ± 19 | -62 |" in table
    assert "| Additive residual | 813 ± 3 | -109 ± 1 | 813 ± 24 | -109 |" in table
    assert "| No residual + no pretrain | 760 ± 0 | -95 ± 0 | 760 ± 20 | -95 |" in table
    # (844 - 813) / 813 and (-62 - -95) / 95, beside the paper's -0.1 % and +34.7 %
    assert "| Δ over the best baseline | +3.8 % | +34.7 % | -0.1 % | +34.7 % |" in table


def test_statistics_helpers():
    assert delta_over_best(20.0, 25.0, higher_is_better=False) == pytest.approx(0.2)
    assert delta_over_best(73.8, 1.9, higher_is_better=True) == pytest.approx(37.842, abs=1e-3)
    assert ratio_to_best(20.0, 25.0, higher_is_better=False) == pytest.approx(0.8)
    assert ratio_to_best(50.0, 25.0, higher_is_better=True) == pytest.approx(0.5)
    assert math.isinf(ratio_to_best(0.0, 5.0, higher_is_better=True))
    steps = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    assert steps_to_fraction(steps, [0, 10, 50, 80, 91, 95, 99, 100, 100, 100], True) == 5
    assert steps_to_fraction(steps, [9] * 10, False) == 1
    assert steps_to_fraction([], [], True) is None
    x, mean, std = mean_curve([([0, 1, 2, 3], [0.0, 1.0, 2.0, 3.0]), ([0, 2], [2.0, 4.0])])
    assert list(x) == [0, 1, 2]  # up to where every seed has data, the others interpolated
    assert list(mean) == [1.0, 2.0, 3.0] and std[0] == pytest.approx(math.sqrt(2))


def test_report_of_a_grid_directory_that_is_not_one(tmp_path):
    with pytest.raises(ValueError, match="is not a grid directory"):
        build_report(tmp_path)
    assert not (tmp_path / "report.md").exists()


def _task_grid(tmp_path: Path, name: str, task: str, controllers: tuple, **kw):
    """A one-task fixture grid in tmp_path/name (train size 4 x 2)."""
    spec = _spec(name=name, tasks=(task,), train={task: Size(4, 2)}, controllers=controllers, **kw)
    return prepare(spec, tmp_path / name)


def test_summary_puts_each_grids_task_in_its_own_column(tmp_path):
    """Two one-task grids side by side: each column from its grid, a controller one grid did
    not run shows "–", the best and Δ per column, and the headline ratio per task."""
    from oscar.experiments.analysis.summary import summary

    trace = _task_grid(tmp_path, "t", "trace", ("osc", "oscar", "osc_nominal"))
    pour = _task_grid(tmp_path, "p", "pour", ("joint_position", "osc", "oscar"))
    for seed, (osc, oscar, nominal) in zip(
        SEEDS, [(30, 20, 40), (32, 21, 42), (34, 22, 44)], strict=True
    ):
        for ctrl, v in (("osc", osc), ("oscar", oscar), ("osc_nominal", nominal)):
            _result(trace, f"trace/{ctrl}/s{seed}/eval-zero_shot", **_eval(KEYS["trace"], v))
    for seed in SEEDS:
        for ctrl, v in (("joint_position", 0.05), ("osc", 0.10), ("oscar", 0.04)):
            _result(pour, f"pour/{ctrl}/s{seed}/eval-zero_shot", **_eval(KEYS["pour"], v))
    text, heads = summary([tmp_path / "t", tmp_path / "p"])
    table = text.split("## zero-shot")[1].split("## the train")[0]
    assert "| OSC | 32.0 ± 2.0 | 26.1 ± 5.3 | **10.0 ± 0.0** | 0.6 ± 0.2 |" in table
    assert "| Joint Position | – | 24.4 ± 34.2 | 5.0 ± 0.0 | 1.9 ± 2.7 |" in table
    assert "| OSCAR | **21.0 ± 1.0** | 20.0 ± 2.3 | 4.0 ± 0.0 | 73.8 ± 9.2 |" in table
    assert "| OSC (nominal model) | 42.0 ± 2.0 | – | – | – |" in table
    assert "| Δ over the best baseline | +34.4 % | +18.0 % | -60.0 % |" in table
    assert heads == {
        "trace_oscar_vs_best_baseline_zero_shot": round(21 / 32, 3),
        "pour_oscar_vs_best_baseline_zero_shot": 2.5,
    }


def test_summary_adds_a_second_grids_extra_rows_of_a_task_without_replacing_any(tmp_path):
    """Two comparison grids of one task (push, the later one with an exact-gravity row): each
    row comes from the first grid given that ran its controller, so the second adds its extra
    row and its OSC, run in both, does not replace the first's; the header names the rows."""
    from oscar.experiments.analysis.summary import summary

    first = _task_grid(tmp_path, "a", "push", ("osc", "oscar"))
    # a grid of extra rows has no OSCAR
    extra = _task_grid(tmp_path, "b", "push", ("osc", "osc_exact_gravity"), reference="osc")
    for seed in SEEDS:
        for grid, ctrl, v in (
            (first, "osc", 0.10),
            (first, "oscar", 0.30),
            (extra, "osc", 0.90),
            (extra, "osc_exact_gravity", 0.20),
        ):
            _result(grid, f"push/{ctrl}/s{seed}/eval-zero_shot", **_eval("completed", v))
    text, heads = summary([tmp_path / "a", tmp_path / "b"])
    table = text.split("## zero-shot")[1].split("## the train")[0]
    assert "| OSC | 10.0 ± 0.0 | 46.5 ± 5.3 |" in table  # the first grid's, not 90
    assert "| OSC (exact gravity) | 20.0 ± 0.0 | – |" in table
    assert "| OSCAR | **30.0 ± 0.0** | 76.0 ± 14.2 |" in table
    assert "- push, the rows osc_exact_gravity: `" in text
    assert heads == {"push_oscar_vs_best_baseline_zero_shot": round(20 / 30, 3)}


def test_return_table_ranks_controllers_where_the_task_metric_is_zero(tmp_path):
    """Push with nothing completed: the metric ties at 0, the returns (mean ± std over seeds,
    best in bold) still rank the controllers."""
    from oscar.experiments.analysis.results import Results
    from oscar.experiments.analysis.tables import return_table

    spec = _spec(
        name="r",
        tasks=("push",),
        train={"push": Size(4, 2)},
        finetune=None,
        controllers=("osc", "oscar"),
    )
    grid = prepare(spec, tmp_path / "r")
    for seed, (osc, oscar) in zip(SEEDS, [(20, 30), (22, 34), (24, 38)], strict=True):
        for ctrl, ret in (("osc", osc), ("oscar", oscar)):
            for dist in ("train", "zero_shot"):
                _result(
                    grid,
                    f"push/{ctrl}/s{seed}/eval-{dist}",
                    **_eval("completed", 0.0, ret - (dist == "zero_shot")),
                )
    rows = return_table(Results(grid.root))
    assert rows[2] == "| push | OSC | 22.0 ± 2.0 | 21.0 ± 2.0 |"
    assert rows[3] == "| push | OSCAR | **34.0 ± 4.0** | **33.0 ± 4.0** |"
    # every controller at 0 % completed: Table I sets none in bold
    text, heads = build_report(grid.root, figures=False)
    table = text.split("## Table I")[1].split("Sources:")[0]
    assert "| OSC | 0.0 ± 0.0 | 46.5 ± 5.3 |" in table and "**" not in table
    assert heads["push_oscar_vs_best_baseline_zero_shot"] == 1.0
