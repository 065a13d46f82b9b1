"""The valid values of a training run's config (`oscar.rl.config.RANGES`, the annotations'
choices): every field's default is valid, a value out of range is a UserError naming the field,
its option and the range, and `oscar.rl.runner.check_config` refuses a config with one."""

import dataclasses
import functools
import re

import pytest

from oscar.errors import UserError
from oscar.options import field_docstrings
from oscar.rl.config import (
    RANGES,
    DynamicsTrainConfig,
    PPOConfig,
    TrainConfig,
    check_ranges,
    check_value,
    config_fields,
    preset,
    valid_values,
)
from oscar.rl.runner import check_config


def test_every_field_with_a_number_has_a_range_and_every_default_and_preset_is_valid():
    defaults = {p: functools.reduce(getattr, p.split("."), TrainConfig()) for p in config_fields()}
    numbers = {
        path
        for path, value in defaults.items()
        if isinstance(value, int | float | tuple) and not isinstance(value, bool)
    }
    assert numbers - {"dynamics.max_samples", "update_threads"} <= set(RANGES)
    assert {"dynamics.max_samples", "update_threads"} <= set(RANGES)  # None by default
    assert set(RANGES) <= set(config_fields())
    for name in ("quick", "paper"):
        for phase in ("pretrain", "train"):
            check_config(preset(name, task="pour", phase=phase))
    for cls in (TrainConfig, PPOConfig, DynamicsTrainConfig):  # the options' help
        assert all(field_docstrings(cls)[f.name] for f in dataclasses.fields(cls))


@pytest.mark.parametrize(
    ("field", "good", "bad", "says"),
    [
        ("ppo.gamma", 1.0, 1.0001, "a number >= 0 and <= 1"),
        ("ppo.lam", 0.0, -0.1, "a number >= 0 and <= 1"),
        ("ppo.learning_rate", 1e-6, 0.0, "a number > 0 and <= 1"),
        ("ppo.entropy_coef", 0.0, -1e-3, "a number >= 0"),
        ("ppo.init_std", 1e-3, float("nan"), "a number > 0"),
        ("ppo.num_learning_epochs", 1, 0, "an integer >= 1"),
        ("ppo.num_steps_per_env", 16, 16.0, "an integer >= 1"),
        ("ppo.schedule", "fixed", "cosine", "one of ['adaptive', 'fixed']"),
        ("ppo.obs_normalization", False, 1, "one of [True, False]"),
        ("ppo.actor_hidden_dims", (8,), (), "one or more layer widths, each an integer >= 1"),
        ("ppo.activation", "tanh", "sine", RANGES["ppo.activation"].description),
        ("num_envs", 1, True, "an integer >= 1"),
        ("torch_threads", 0, -1, "an integer >= 0 (0: all cores)"),
        ("update_threads", None, -1, "an integer >= 0 (0: every CPU) or None (torch_threads)"),
        ("dynamics.max_samples", None, 0, "an integer >= 1 or None (all)"),
        ("dynamics.final_lr_fraction", 1.0, 1.5, "a number >= 0 and <= 1"),
        ("dynamics.residual", "none", "half", "one of ['multiplicative', 'additive', 'none']"),
        ("phase", "finetune", "test", "one of ['pretrain', 'train', 'finetune']"),
    ],
)
def test_a_value_out_of_range_names_the_field_its_option_and_the_range(field, good, bad, says):
    check_value(field, good)
    with pytest.raises(UserError, match=re.escape(f"{field} (--x) must be {says}, got {bad!r}")):
        check_value(field, bad, "--x")
    path, _, name = field.rpartition(".")
    section = {"": TrainConfig(), "ppo": PPOConfig(), "dynamics": DynamicsTrainConfig()}[path]
    bad_section = dataclasses.replace(section, **{name: bad})
    cfg = bad_section if not path else dataclasses.replace(TrainConfig(), **{path: bad_section})
    with pytest.raises(UserError, match=re.escape(f"{field} must be {says}")):
        check_config(cfg)


def test_more_minibatches_than_samples_and_names_that_are_no_field():
    cfg = TrainConfig(num_envs=2, ppo=PPOConfig(num_steps_per_env=4, num_mini_batches=9))
    with pytest.raises(UserError, match=r"at most the rollout's 8 samples \(num_envs 2 x"):
        check_ranges(cfg, {"ppo.num_mini_batches": "--ppo.num-mini-batches"})
    with pytest.raises(KeyError, match="'ppo.gama' is not a TrainConfig field"):
        valid_values("ppo.gama")
    assert valid_values("task") is None  # a name: the task registry checks it
