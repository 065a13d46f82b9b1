"""benchmarks/recipe_sweep.py: a run's settings are the base recipe's with the given fields
changed, values parsed as JSON and checked against their ranges before any work, and the
headline figures are the runs' own numbers."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

from oscar.errors import UserError
from oscar.rl.recipes import get_recipe

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module")
def sweep():
    sys.path.insert(0, str(BENCHMARKS))  # it imports sample_efficiency as a sibling
    try:
        spec = importlib.util.spec_from_file_location(
            "recipe_sweep", BENCHMARKS / "recipe_sweep.py"
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.path.remove(str(BENCHMARKS))


def test_settings_parse_as_json_and_change_only_their_fields(sweep):
    changes = dict(
        sweep.parse_setting(s)
        for s in (
            "learning_rate=1e-3",
            "schedule=fixed",
            "actor_hidden_dims=[128,64]",
            "obs_normalization=false",
            "num_envs=512",
        )
    )
    assert changes == {
        "learning_rate": 1e-3,
        "schedule": "fixed",
        "actor_hidden_dims": (128, 64),
        "obs_normalization": False,
        "num_envs": 512,
    }
    base, recipe = get_recipe("playground"), sweep.changed_recipe("playground", changes)
    assert recipe.num_envs == 512 and recipe.ppo.actor_hidden_dims == (128, 64)
    assert (recipe.ppo.learning_rate, recipe.ppo.schedule, recipe.ppo.obs_normalization) == (
        1e-3,
        "fixed",
        False,
    )
    untouched = ("num_steps_per_env", "num_learning_epochs", "gamma", "critic_hidden_dims")
    assert all(getattr(recipe.ppo, f) == getattr(base.ppo, f) for f in untouched)


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("learning_rate=0", r"ppo.learning_rate \(--ppo.learning-rate\) must be a number > 0"),
        ("gamma", r"--set takes FIELD=VALUE, got 'gamma'"),
        ("num_envs=0", r"num_envs must be an integer >= 1, got 0"),
        ("schedule=cosine", r"ppo.schedule .* must be one of \['adaptive', 'fixed'\]"),
        ("nope=1", r"unknown PPO setting 'nope'"),
    ],
)
def test_bad_settings_name_the_field_and_range(sweep, setting, message):
    with pytest.raises(UserError, match=message):
        sweep.parse_setting(setting)


def test_too_many_minibatches_for_the_changed_rollout_stop_before_work(sweep):
    with pytest.raises(UserError, match=r"at most the rollout's 256 samples \(num_envs 16"):
        sweep.changed_recipe("playground", {"num_envs": 16, "num_mini_batches": 257})


def _run(sweep, recipe, seed, at_500k, minutes_to, steps_to, steps_90, last_step=5e5):
    settings = sweep.settings_of(get_recipe(recipe))
    return {
        "name": f"a sweep name {seed}",
        "num_envs": settings.pop("num_envs"),
        "ppo": {**settings, "save_interval": 10**9},
        "controller": "osc",
        "seed": seed,
        "budgets": [{"budget": 500_000, "env_steps": 500_000, "mean": at_500k, "minutes": 1.0}],
        "minutes_to_threshold": minutes_to,
        "steps_to_threshold": steps_to,
        "steps_to_90pct": steps_90,
        "log": {"env_steps": [1e5, last_step]},
    }


def test_headlines_are_the_means_and_ratio_of_the_runs_with_each_recipes_settings(sweep):
    runs = [
        _run(sweep, "cpu", 1, 8.0, 1.5, 4e5, 3e5),
        _run(sweep, "cpu", 2, 10.0, math.nan, math.nan, 4.8e5),
        _run(sweep, "original", 1, 30.0, 6.0, 1.6e6, 1e6, last_step=2e6),
    ]
    runs[-1]["budgets"].append({"budget": 2_000_000, "env_steps": 2_000_000, "mean": 8.0})
    shorter = _run(sweep, "original", 1, 30.0, math.nan, math.nan, 4e5)  # the longer run counts
    runs.insert(0, shorter)
    other = _run(sweep, "cpu", 3, 100.0, 1.0, 1e5, 1e5)
    other["ppo"]["gamma"] = 0.5  # not the cpu recipe's settings: not among its runs
    runs.append(other)
    heads = sweep.headlines(runs, "trace", "osc", "cpu", "original")
    assert heads["trace_osc_train_mm_at_500k"][0] == 9.0
    assert heads["trace_osc_minutes_to_10mm_vs_original"][0] == 0.25
    value, note = heads["trace_osc_steps_to_90pct"]
    assert value == 3.9e5 and "lower bound for seeds [2]" in note  # 4.8e5 is in the last 10 %
    no_original = sweep.headlines(runs[:2], "trace", "osc", "cpu", "original")
    assert math.isnan(no_original["trace_osc_minutes_to_10mm_vs_original"][0])


def test_the_committed_sweep_reads_with_quick_runs_labelled_original(sweep, capsys):
    """The committed runs' JSON files say `"base": "quick"`, the recipe now named `original`:
    the table labels them so, and the original recipe's settings find them (seed 1's minutes to
    10 mm as the committed README has them)."""
    out = BENCHMARKS.parent / "docs" / "results" / "recipe-sweep"
    runs = sweep.load_runs(out)
    quick = [r for r in runs if r["base"] == "quick"]
    assert quick and all(r["ppo"]["num_steps_per_env"] == 32 for r in quick)
    lines = sweep.table([r for r in runs if r["name"] == "quick"], [500_000], 10.0)
    assert all(line.split()[3] == "original" for line in lines[1:])
    mine = sweep.runs_of(runs, "original", "osc")
    assert [r["seed"] for r in mine] == [1, 2, 3] and all(r["base"] == "quick" for r in mine)
    note = sweep.headlines(runs, "trace", "osc", "cpu", "original")[
        "trace_osc_minutes_to_10mm_vs_original"
    ][1]
    assert "original 3.17 min (1.467e+06 steps)" in note  # the README's "quick 3.17 min (...)"
