"""PPO recipes: named run settings (env count and PPO).

A recipe is a function returning a `Recipe`: the env count and the `PPOConfig` a training run
takes. `RECIPES` holds them by name (`recipe_names()`, `get_recipe(name)`, an unknown name a
`UserError` that lists the valid ones); `apply_recipe` puts one onto a preset's config (the
preset keeps its iterations, backend, dynamics settings and checkpoint interval). The command
line takes `oscar train --recipe NAME` and every PPO setting as `--ppo.<field>`
(`oscar.cli`); `benchmarks/sample_efficiency.py` compares recipes per env step and per minute.

    original     the original's PPO (`PPOConfig`'s defaults: 32 steps per env, 4 epochs x 4
                 minibatches, lr 3e-4 adaptive, no entropy bonus, discount 0.99) on 256 envs:
                 the quick preset's task phase before it took the `cpu` recipe, and its
                 pretraining phase still; the committed -cpu grids' and released policies'
                 PPO (named `quick` until then: `RENAMED`)
    playground   the original's PPO with MuJoCo Playground's data reuse (its
                 PandaPickCubeCartesian): 16 steps per env, 8 epochs x 8 minibatches, lr 5e-4,
                 entropy 5e-3, discount 0.97; 256 envs (module constant `PLAYGROUND`)
    cpu          the CPU recipe the recipe sweep selected on the baselines (OSC and OSC with
                 fixed gains, trace, train distribution) from `playground`: 16 steps per env,
                 4 epochs x 4 minibatches, lr 5e-4 adaptive, entropy 5e-3, discount 0.97;
                 256 envs (module constant `CPU`; docs/results/recipe-sweep/); the quick
                 preset's task phase (`oscar.rl.config.quick_preset`) and the `-cpu-v2`
                 experiment specs' recipe

The recipes' settings `PLAYGROUND`, `CPU` and `CPU_NUM_ENVS` are defined in `oscar.rl.config`
(the quick preset's task phase reads `CPU` there) and exported here. The valid values of every
setting are `oscar.rl.config.RANGES`, checked by
`oscar.rl.runner.check_config` before anything is built or written.

rsl_rl 5.5.1's PPO has no value (return) normalization (only RND's intrinsic-reward
normalizer), so no recipe can set one; observation normalization is `PPOConfig.obs_normalization`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from oscar.errors import UserError
from oscar.rl.config import CPU, CPU_NUM_ENVS, PLAYGROUND, PPOConfig, TrainConfig


@dataclass(frozen=True)
class Recipe:
    """The settings of a training run that decide how much it learns per env step."""

    num_envs: int
    """Parallel envs."""
    ppo: PPOConfig
    """PPO and network settings (its `save_interval` is not the recipe's: `apply_recipe`
    keeps the config's)."""


ORIGINAL_NUM_ENVS = 256
"""The `original` recipe's env count (the quick preset's)."""


def original_recipe() -> Recipe:
    """The original's PPO on `ORIGINAL_NUM_ENVS` envs: 32 steps per env, 4 epochs x 4
    minibatches, lr 3e-4 adaptive at KL 0.016, no entropy bonus, discount 0.99, lambda 0.95,
    256-128-64 ELU networks, initial std 1, observation normalization (`PPOConfig`'s
    defaults). The quick preset's pretraining PPO, and its task phase's before the `cpu`
    recipe."""
    return Recipe(num_envs=ORIGINAL_NUM_ENVS, ppo=PPOConfig())


def playground_recipe() -> Recipe:
    """The original's PPO with `PLAYGROUND`'s six fields changed, on 256 envs; everything else
    as the original's (the KL-adaptive schedule at 0.016, lambda 0.95, clip 0.2, value-loss
    weight 1, gradient clip 1, 256-128-64 ELU networks, initial std 1, observation
    normalization), so that it differs from `original` in those six settings alone."""
    return Recipe(num_envs=256, ppo=PPOConfig(**PLAYGROUND))


def cpu_recipe() -> Recipe:
    """The CPU recipe: the original's PPO with `CPU`'s fields changed, on `CPU_NUM_ENVS` envs."""
    return Recipe(num_envs=CPU_NUM_ENVS, ppo=PPOConfig(**CPU))


RECIPES: dict[str, Callable[[], Recipe]] = {
    "original": original_recipe,
    "playground": playground_recipe,
    "cpu": cpu_recipe,
}
"""Recipe name -> the function that returns it."""

RENAMED: dict[str, str] = {"quick": "original"}
"""A recipe name of committed results that is no longer registered -> the recipe it named.
`quick` was the quick preset's settings while they were the original's PPO (the recipe sweep's
and `benchmarks/sample_efficiency.py`'s committed JSON files name it); the preset now has the
`cpu` recipe's, so the name is retired rather than given a second meaning."""


def recipe_names() -> list[str]:
    """The registered recipe names."""
    return list(RECIPES)


def recipe_label(name: str) -> str:
    """A recipe name as committed results recorded it, in today's name ("quick" ->
    "original", `RENAMED`; a registered or unknown name as it is)."""
    return RENAMED.get(name, name)


def get_recipe(name: str) -> Recipe:
    """A fresh recipe by name (a UserError naming the valid ones for another name, and the new
    name of a renamed one)."""
    if name in RENAMED:
        raise UserError(
            f"recipe {name!r} is now {RENAMED[name]!r} (the original's PPO; the quick preset "
            f"now has the cpu recipe's); valid: {recipe_names()}"
        )
    if name not in RECIPES:
        raise UserError(f"unknown recipe {name!r}; valid: {recipe_names()}")
    return RECIPES[name]()


def apply_recipe(cfg: TrainConfig, recipe: Recipe) -> TrainConfig:
    """`cfg` with the recipe's env count and PPO settings (its own checkpoint interval kept)."""
    ppo = dataclasses.replace(recipe.ppo, save_interval=cfg.ppo.save_interval)
    return dataclasses.replace(cfg, num_envs=recipe.num_envs, ppo=ppo)


__all__ = [
    "CPU",
    "CPU_NUM_ENVS",
    "ORIGINAL_NUM_ENVS",
    "PLAYGROUND",
    "RECIPES",
    "RENAMED",
    "Recipe",
    "apply_recipe",
    "cpu_recipe",
    "get_recipe",
    "original_recipe",
    "playground_recipe",
    "recipe_label",
    "recipe_names",
]
