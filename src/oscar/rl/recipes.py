"""PPO recipes: named run settings (env count and PPO), and the valid range of every PPO setting.

A recipe is a function returning a `Recipe`: the env count and the `PPOConfig` a training run
takes. `RECIPES` holds them by name (`recipe_names()`, `get_recipe(name)`, an unknown name a
`UserError` that lists the valid ones); `apply_recipe` puts one onto a preset's config (the
preset keeps its iterations, backend, dynamics settings and checkpoint interval). The command
line takes `oscar train --recipe NAME` and every PPO setting as `--ppo.<field>`
(`oscar.cli`); `benchmarks/sample_efficiency.py` compares recipes per env step and per minute.

    quick        the quick preset's env count and PPO (`oscar.rl.config.quick_preset`), as the
                 preset has them
    playground   the original's PPO with MuJoCo Playground's data reuse (its
                 PandaPickCubeCartesian): 16 steps per env, 8 epochs x 8 minibatches, lr 5e-4,
                 entropy 5e-3, discount 0.97; 256 envs (module constant `PLAYGROUND`)
    cpu          the CPU recipe the recipe sweep selected on the baselines (OSC and OSC with
                 fixed gains, trace, train distribution) from `playground`: 16 steps per env,
                 4 epochs x 4 minibatches, lr 5e-4 adaptive, entropy 5e-3, discount 0.97;
                 256 envs (module constant `CPU`; docs/results/recipe-sweep/); the `-cpu`
                 experiment specs' recipe

`check_ppo` is the one place that says which PPO settings a run may have (`PPO_VALID`: a range
or a set of choices per field); `oscar.rl.runner.check_config` calls it before anything is
built or written, and the command line calls `check_ppo_value` on each given option first. Its
errors name the field, its option and the valid range.

rsl_rl 5.5.1's PPO has no value (return) normalization (only RND's intrinsic-reward
normalizer), so no recipe can set one; observation normalization is `PPOConfig.obs_normalization`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from oscar.errors import UserError
from oscar.rl.config import PPOConfig, TrainConfig, quick_preset


@dataclass(frozen=True)
class Recipe:
    """The settings of a training run that decide how much it learns per env step."""

    num_envs: int
    """Parallel envs."""
    ppo: PPOConfig
    """PPO and network settings (its `save_interval` is not the recipe's: `apply_recipe`
    keeps the config's)."""


def quick_recipe() -> Recipe:
    """The quick preset's settings: 256 envs and the original's PPO (32 steps per env, 4 epochs
    x 4 minibatches, lr 3e-4 adaptive at KL 0.016, no entropy bonus, discount 0.99, lambda
    0.95, 256-128-64 ELU networks, initial std 1, observation normalization), read from
    `quick_preset` so that the two cannot differ."""
    cfg = quick_preset()
    return Recipe(num_envs=cfg.num_envs, ppo=cfg.ppo)


PLAYGROUND = {
    "num_steps_per_env": 16,
    "num_learning_epochs": 8,
    "num_mini_batches": 8,
    "learning_rate": 5e-4,
    "entropy_coef": 5e-3,
    "gamma": 0.97,
}
"""The PPO fields the `playground` recipe changes from the original's (`PPOConfig`'s defaults):
MuJoCo Playground's PandaPickCubeCartesian reuse of each sample (8 epochs x 8 minibatches), its
learning rate and discount, a shorter rollout (its unroll is 10) and an entropy bonus a little
under its 7.5e-3."""


def playground_recipe() -> Recipe:
    """The original's PPO with `PLAYGROUND`'s six fields changed, on 256 envs; everything else
    as the original's (the KL-adaptive schedule at 0.016, lambda 0.95, clip 0.2, value-loss
    weight 1, gradient clip 1, 256-128-64 ELU networks, initial std 1, observation
    normalization), so that it differs from `quick` in those six settings alone."""
    return Recipe(num_envs=256, ppo=PPOConfig(**PLAYGROUND))


CPU = {**PLAYGROUND, "num_learning_epochs": 4, "num_mini_batches": 4}
"""The PPO fields the `cpu` recipe sets (the other fields are `PPOConfig`'s defaults, the
original's): `PLAYGROUND`'s 16 steps per env, learning rate 5e-4, entropy 5e-3 and discount
0.97 with the original's 4 epochs x 4 minibatches. The recipe sweep's choice
(docs/results/recipe-sweep/), searched one setting at a time from `PLAYGROUND` on the
baselines' (OSC, OSC with fixed gains) train tracking error at 500k env steps and wall time:
half the epochs cost half the update for the same error on both baselines."""

CPU_NUM_ENVS = 256
"""The `cpu` recipe's env count."""


def cpu_recipe() -> Recipe:
    """The CPU recipe: the original's PPO with `CPU`'s fields changed, on `CPU_NUM_ENVS` envs."""
    return Recipe(num_envs=CPU_NUM_ENVS, ppo=PPOConfig(**CPU))


RECIPES: dict[str, Callable[[], Recipe]] = {
    "quick": quick_recipe,
    "playground": playground_recipe,
    "cpu": cpu_recipe,
}
"""Recipe name -> the function that returns it."""


def recipe_names() -> list[str]:
    """The registered recipe names."""
    return list(RECIPES)


def get_recipe(name: str) -> Recipe:
    """A fresh recipe by name (a UserError naming the valid ones for another name)."""
    if name not in RECIPES:
        raise UserError(f"unknown recipe {name!r}; valid: {recipe_names()}")
    return RECIPES[name]()


def apply_recipe(cfg: TrainConfig, recipe: Recipe) -> TrainConfig:
    """`cfg` with the recipe's env count and PPO settings (its own checkpoint interval kept)."""
    ppo = dataclasses.replace(recipe.ppo, save_interval=cfg.ppo.save_interval)
    return dataclasses.replace(cfg, num_envs=recipe.num_envs, ppo=ppo)


# -- valid settings ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Valid:
    """What values one PPO setting may take."""

    description: str
    """The valid range in words, as an error gives it ("a number > 0 and <= 1")."""
    test: Callable[[Any], bool]
    """Whether a value is valid."""


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _integer(least: int) -> Valid:
    return Valid(
        f"an integer >= {least}",
        lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= least,
    )


def _number(low: float, high: float | None = None, low_open: bool = False) -> Valid:
    """A finite number above `low` (or at it unless `low_open`), at most `high` if given."""
    text = f"a number {'>' if low_open else '>='} {low:g}" + (
        "" if high is None else f" and <= {high:g}"
    )
    return Valid(
        text,
        lambda v: (
            _is_number(v) and (v > low if low_open else v >= low) and (high is None or v <= high)
        ),
    )


def _choice(choices: tuple[Any, ...]) -> Valid:
    """One of `choices`, of their type (1 is not True)."""
    types = {type(c) for c in choices}
    return Valid(f"one of {list(choices)}", lambda v: type(v) in types and v in choices)


def _layers() -> Valid:
    return Valid(
        "one or more layer widths, each an integer >= 1",
        lambda v: (
            isinstance(v, tuple | list) and len(v) > 0 and all(_integer(1).test(w) for w in v)
        ),
    )


def _activation() -> Valid:
    """A name rsl_rl's `resolve_nn_activation` resolves (the description lists rsl_rl 5.5's)."""
    from rsl_rl.utils import resolve_nn_activation

    def known(v: Any) -> bool:
        try:
            resolve_nn_activation(v)
        except (ValueError, AttributeError):
            return False
        return isinstance(v, str)

    return Valid(
        "an activation rsl_rl knows (elu, selu, relu, crelu, lrelu, tanh, sigmoid, "
        "softplus, gelu, swish, mish, identity)",
        known,
    )


PPO_VALID: dict[str, Valid] = {
    "num_steps_per_env": _integer(1),
    "num_learning_epochs": _integer(1),
    "num_mini_batches": _integer(1),
    "learning_rate": _number(0, 1, low_open=True),
    "schedule": _choice(("adaptive", "fixed")),
    "desired_kl": _number(0, low_open=True),
    "gamma": _number(0, 1),
    "lam": _number(0, 1),
    "clip_param": _number(0, low_open=True),
    "value_loss_coef": _number(0),
    "entropy_coef": _number(0),
    "max_grad_norm": _number(0, low_open=True),
    "use_clipped_value_loss": _choice((True, False)),
    "actor_hidden_dims": _layers(),
    "critic_hidden_dims": _layers(),
    "activation": _activation(),
    "init_std": _number(0, low_open=True),
    "obs_normalization": _choice((True, False)),
    "save_interval": _integer(1),
}
"""PPOConfig field -> its valid values (every field has an entry)."""


def option_name(field: str) -> str:
    """The command-line option of a PPO field ("learning_rate" -> "--ppo.learning-rate"; the
    checkpoint interval is `--save-interval`)."""
    return "--save-interval" if field == "save_interval" else "--ppo." + field.replace("_", "-")


def check_ppo_value(field: str, value: Any) -> None:
    """A UserError naming the field, its option and its valid range if `value` is not valid."""
    if field not in PPO_VALID:
        raise UserError(f"unknown PPO setting {field!r}; valid: {list(PPO_VALID)}")
    valid = PPO_VALID[field]
    if not valid.test(value):
        raise UserError(
            f"ppo.{field} ({option_name(field)}) must be {valid.description}, got {value!r}"
        )


def check_ppo(ppo: PPOConfig, num_envs: int) -> None:
    """A UserError for the first PPO setting out of its range (`PPO_VALID`), or for more
    minibatches than a rollout of `num_envs` envs has samples."""
    for f in dataclasses.fields(ppo):
        check_ppo_value(f.name, getattr(ppo, f.name))
    samples = num_envs * ppo.num_steps_per_env
    if ppo.num_mini_batches > samples:
        raise UserError(
            f"ppo.num_mini_batches ({option_name('num_mini_batches')}) must be at "
            f"most the rollout's {samples} samples (num_envs {num_envs} x "
            f"num_steps_per_env {ppo.num_steps_per_env}), got "
            f"{ppo.num_mini_batches}"
        )


__all__ = [
    "CPU",
    "CPU_NUM_ENVS",
    "PLAYGROUND",
    "PPO_VALID",
    "RECIPES",
    "Recipe",
    "Valid",
    "apply_recipe",
    "check_ppo",
    "check_ppo_value",
    "cpu_recipe",
    "get_recipe",
    "option_name",
    "playground_recipe",
    "quick_recipe",
    "recipe_names",
]
