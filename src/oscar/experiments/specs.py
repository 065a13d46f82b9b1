"""Experiment specs: the named grids of the paper's procedure, typed and versioned.

A spec says which tasks, controllers and seeds a grid runs, how large each phase is, and how it
is evaluated; `oscar.experiments.scheduler` expands it into cells (one `oscar` command each) with
their dependencies:

    pretrain   per seed, if a controller starts from a pretrained base  (oscar pretrain)
    train      per task x controller x seed; OSCAR waits for its seed's pretraining
    eval       per trained run and distribution (the deterministic policy)
    finetune   per trained run, few envs on the `finetune` distribution, and its eval
    accuracy   per run whose controller reads a model (OSCAR's learned one, osc_nominal's
               nominal one) and distribution: the model against MuJoCo on the policy's states

Controllers are named variants (`oscar.experiments.variants.VARIANTS`): the registered
controllers, and OSCAR's Table II ablations as the same controller with another model variant.
Every controller of a spec gets the same PPO settings (the spec's recipe, or the preset's) and
the same budget, as in the paper.

Specs are built by factory functions registered in `SPECS` (`spec_names()`, `get_spec(name)`);
a spec can also be read from a JSON file of the same fields (`load_spec`). Unknown names and
fields raise a `SpecError` that lists the valid ones. `version` is bumped whenever a registered
spec's sizes or contents change, so that a grid directory made by another version is refused
rather than mixed.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from oscar.dataclass_dicts import from_dict
from oscar.experiments.variants import (
    ABLATIONS,
    EXACT_GRAVITY_ROWS,
    PAPER_CONTROLLERS,
    VARIANTS,
    SpecError,
    Variant,
    reads_baseline_gravity,
    variant,
)


# -- the parts of a spec ----------------------------------------------------------------------
@dataclass(frozen=True)
class Size:
    """The size of one training phase."""

    num_envs: int
    """Parallel envs."""
    iterations: int
    """PPO iterations in total (each `num_steps_per_env` steps per env: the spec's recipe's, else
    the preset's, in training (quick 16, paper 32); the preset's 32 in pretraining; 1024 in
    finetuning)."""


@dataclass(frozen=True)
class EvalSpec:
    """How trained runs are evaluated: the deterministic policy (the clipped action mean), as
    `oscar eval` does, for whole episodes."""

    distributions: tuple[str, ...] = ("train", "zero_shot")
    """Distributions each trained run is evaluated on (Table I: zero_shot)."""
    episodes: int = 40
    """Episodes per distribution (the original: 40)."""
    num_envs: int = 4
    """Parallel envs (the original: 4)."""


@dataclass(frozen=True)
class FinetuneSpec:
    """The finetune phase: each trained run continues on a shifted distribution with few envs
    (the original's finetune PPO, horizon 1024), then is evaluated there."""

    iterations: int
    """Finetune iterations (each 1024 steps per env)."""
    distribution: str = "finetune"
    """The distribution finetuned on and evaluated on."""
    num_envs: int = 4
    """Parallel envs (the original: 4)."""
    episodes: int = 40
    """Evaluation episodes of the finetuned run."""


@dataclass(frozen=True)
class AccuracySpec:
    """The model-accuracy cells: the controller's model (learned or nominal) against MuJoCo's
    true M, g and the applied torques, on the states the deterministic policy visits."""

    distributions: tuple[str, ...] = ("train", "zero_shot")
    """Distributions it is measured on."""
    steps: int = 300
    """Policy steps per env."""
    num_envs: int = 4
    """Parallel envs."""


@dataclass(frozen=True)
class ExperimentSpec:
    """A grid: tasks x controllers x seeds, with the size of each phase and its evaluation."""

    name: str
    """The spec's name (its registry key)."""
    description: str
    """What the grid answers and how it was sized."""
    version: int
    """Bumped whenever the spec's contents change: a grid directory of another version is
    refused."""
    tasks: tuple[str, ...]
    """Tasks (`oscar.tasks.task_names()`, without pretrain)."""
    controllers: tuple[str, ...]
    """Controller variants (`VARIANTS`), in the tables' row order."""
    seeds: tuple[int, ...]
    """Seeds; every (task, controller) runs each of them."""
    train: Mapping[str, Size]
    """Task -> size of its training runs."""
    pretrain: Size | None = None
    """Size of each seed's pretraining run (needed if a controller is `pretrained`)."""
    pretrain_distribution: str | None = None
    """The `--distribution` of each seed's pretraining run (`oscar.tasks.distributions
    ("pretrain")`: "arm" is the base of the whole arm); None: the preset's."""
    eval: EvalSpec = field(default_factory=EvalSpec)
    """Evaluation of the trained runs."""
    finetune: FinetuneSpec | None = None
    """The finetune phase (None: none)."""
    accuracy: AccuracySpec | None = field(default_factory=AccuracySpec)
    """The model-accuracy cells (None: none)."""
    preset: Literal["quick", "paper"] = "quick"
    """The `--preset` of every run (PPO settings: quick the `cpu` recipe's in training and the
    original's in pretraining, paper the original's; the sizes above override its sizes)."""
    layout: Literal["comparison", "ablation"] = "comparison"
    """comparison: Table I's layout (a column per task); ablation: also Table II's."""
    reference: str = "oscar"
    """The controller the headline compares with the best of the others."""
    cpus_per_cell: int = 1
    """Cores each cell gets (its torch and MuJoCo threads); the local executor runs
    cores // cpus_per_cell cells at once unless told otherwise."""
    baseline_gravity: Literal["links", "exact"] = "links"
    """The gravity the torque baselines compensate where their variant names none
    (`Variant.gravity`): "links", the arm's own links as the paper gives its baselines, or
    "exact", MuJoCo's (`oscar.controllers.GravityModel`); passed as `oscar train
    --baseline-gravity`. A saved spec without the field (a grid made before it) reads "exact",
    what its cells ran with (`LEGACY_VALUES`)."""
    recipe: str | None = None
    """The `--recipe` of every train run (`oscar.rl.recipes`: its PPO settings; the train
    sizes' num_envs are passed too and replace its env count); None: the preset's PPO. The
    pretraining keeps the preset's. A saved quick-preset spec without the field (a grid made
    before it, when the quick preset trained on the original's PPO) reads "original"
    (`legacy_values`)."""
    provisional: bool = False
    """The train and finetune sizes are placeholders, not yet the budget measured for the
    grid's question (the report's header says so)."""

    def variants(self) -> dict[str, Variant]:
        """The spec's controllers by name."""
        return {name: VARIANTS[name] for name in self.controllers}

    def gravity(self, name: str) -> str | None:
        """The `--baseline-gravity` of a variant's train runs: its own, else the spec's, for a
        torque baseline (`reads_baseline_gravity`); None for the other controllers."""
        v = variant(name)
        if not reads_baseline_gravity(v.controller):
            return None
        return v.gravity or self.baseline_gravity


# -- validation and (de)serialization ---------------------------------------------------------
def validate(spec: ExperimentSpec) -> ExperimentSpec:
    """Check every name and size of a spec; returns it. Raises `SpecError` with the first
    problem, naming the valid choices."""
    from oscar.controllers import controller_names
    from oscar.controllers.base import GRAVITY_MODELS
    from oscar.rl.recipes import recipe_names
    from oscar.tasks import distributions, task_names

    tasks = [t for t in task_names() if t != "pretrain"]
    _unique("tasks", spec.tasks)
    _unique("controllers", spec.controllers)
    _unique("seeds", spec.seeds)
    if not spec.tasks or not spec.controllers or not spec.seeds:
        raise SpecError(f"spec {spec.name!r} needs at least one task, controller and seed")
    for task in spec.tasks:
        if task not in tasks:
            raise SpecError(f"unknown task {task!r}; valid: {tasks}")
    gravities = list(GRAVITY_MODELS)
    if spec.baseline_gravity not in gravities:
        raise SpecError(f"unknown baseline_gravity {spec.baseline_gravity!r}; valid: {gravities}")
    for name in spec.controllers:
        v = variant(name)
        if v.controller not in controller_names():
            raise SpecError(
                f"variant {name!r} names controller {v.controller!r}; valid: {controller_names()}"
            )
        if v.gravity is not None and (
            v.gravity not in gravities or not reads_baseline_gravity(v.controller)
        ):
            raise SpecError(
                f"variant {name!r}: gravity {v.gravity!r} needs a torque baseline "
                f"(joint_torque, osc_fixed, osc) and one of {gravities}"
            )
    if spec.recipe is not None and spec.recipe not in recipe_names():
        raise SpecError(f"unknown recipe {spec.recipe!r}; valid: {recipe_names()} or none")
    if spec.reference not in spec.controllers:
        raise SpecError(
            f"reference {spec.reference!r} is not one of the spec's controllers "
            f"{list(spec.controllers)}"
        )
    missing = [t for t in spec.tasks if t not in spec.train]
    extra = [t for t in spec.train if t not in spec.tasks]
    if missing or extra:
        raise SpecError(
            f"train sizes must be given for exactly the spec's tasks {list(spec.tasks)}"
            f" (missing {missing}, extra {extra})"
        )
    sizes = {f"train.{t}": s for t, s in spec.train.items()}
    if spec.pretrain is not None:
        sizes["pretrain"] = spec.pretrain
    for where, size in sizes.items():
        if size.num_envs < 1 or size.iterations < 1:
            raise SpecError(f"{where}: num_envs and iterations must be >= 1, got {size}")
    if spec.pretrain is None and any(VARIANTS[c].pretrained for c in spec.controllers):
        raise SpecError("a pretrained controller needs the spec's pretrain size")
    if spec.pretrain_distribution is not None:
        valid = list(distributions("pretrain"))
        if spec.pretrain_distribution not in valid:
            raise SpecError(
                f"unknown pretrain_distribution {spec.pretrain_distribution!r}; valid: {valid}"
            )
    for task in spec.tasks:
        valid = list(distributions(task))
        wanted = list(spec.eval.distributions)
        if spec.finetune is not None:
            wanted.append(spec.finetune.distribution)
        if spec.accuracy is not None:
            wanted += list(spec.accuracy.distributions)
        for dist in wanted:
            if dist not in valid:
                raise SpecError(f"unknown distribution {dist!r} of task {task!r}; valid: {valid}")
    if spec.eval.episodes < 1 or spec.eval.num_envs < 1:
        raise SpecError("eval.episodes and eval.num_envs must be >= 1")
    if (
        spec.finetune is not None
        and min(spec.finetune.iterations, spec.finetune.num_envs, spec.finetune.episodes) < 1
    ):
        raise SpecError("finetune.iterations, num_envs and episodes must be >= 1")
    if spec.accuracy is not None and min(spec.accuracy.steps, spec.accuracy.num_envs) < 1:
        raise SpecError("accuracy.steps and accuracy.num_envs must be >= 1")
    if spec.cpus_per_cell < 1:
        raise SpecError(f"cpus_per_cell must be >= 1, got {spec.cpus_per_cell}")
    if spec.preset not in ("quick", "paper") or spec.layout not in ("comparison", "ablation"):
        raise SpecError(
            f"preset must be quick or paper and layout comparison or ablation, got "
            f"{spec.preset!r}, {spec.layout!r}"
        )
    return spec


def _unique(what: str, values: tuple) -> None:
    if len(set(values)) != len(values):
        raise SpecError(f"{what} must not repeat, got {list(values)}")


def spec_to_dict(spec: ExperimentSpec) -> dict[str, Any]:
    """A JSON-able dict of a spec (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(spec)))


LEGACY_VALUES: dict[str, Any] = {"baseline_gravity": "exact"}
"""`ExperimentSpec` fields whose value in a spec saved before the field existed (a grid's
grid.json) is not today's default: what that grid's cells ran with."""

LEGACY_QUICK_RECIPE = "original"
"""The `recipe` of a saved quick-preset spec without the field: its train runs had the quick
preset's PPO of then, the original's (`oscar.rl.recipes.original_recipe`); the preset now
trains on the `cpu` recipe. (A paper-preset spec's PPO was and is the original's: None.)"""


def legacy_values(data: Mapping[str, Any]) -> dict[str, Any]:
    """The values of the fields a saved spec lacks that its grid's cells ran with
    (`LEGACY_VALUES`, and the recipe of a quick-preset spec, `LEGACY_QUICK_RECIPE`)."""
    out = dict(LEGACY_VALUES)
    if data.get("preset", "quick") == "quick":
        out["recipe"] = LEGACY_QUICK_RECIPE
    return out


def spec_from_dict(
    data: Mapping[str, Any], check: bool = True, saved: bool = False
) -> ExperimentSpec:
    """Inverse of `spec_to_dict`, validated (`check`: also its names and sizes, which imports
    the task registry); unknown fields are a `SpecError` naming the valid ones, not silently
    dropped. `saved`: the spec a grid directory saved, whose missing fields take their
    `legacy_values` value where they have one (else their default, as for any spec)."""
    if not isinstance(data, Mapping):
        raise SpecError(f"a spec must be a JSON object, got {type(data).__name__}")
    if saved:
        data = {**legacy_values(data), **data}
    spec = from_dict(ExperimentSpec, data, "spec", SpecError)
    return validate(spec) if check else spec


def spec_diff(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> list[str]:
    """The dotted field names where two spec dicts differ."""
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, Mapping) and isinstance(vb, Mapping):
            out += spec_diff(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append(prefix + key)
    return out


# -- the registered specs ---------------------------------------------------------------------
_CPU_SIZING = """

Sized for a CPU machine: pretraining at the demo's size (128 envs x 80 iterations), 80 (trace)
or 150 (pour, push) training iterations at 128 envs on the original's PPO (the `original`
recipe, 32 steps per env), far from the paper's 4000-8000 at 2048 envs; the grid compares the
controllers at equal, small budgets (how long its cells take: docs/results/notes.md, "Sizes of
the -cpu experiment specs")."""


def _doc(factory: Callable[[], ExperimentSpec]) -> str:
    return inspect.cleandoc(factory.__doc__ or "")


def smoke() -> ExperimentSpec:
    """Two controllers (OSCAR and osc_nominal), two seeds, 3 iterations at 8 envs on trace, one
    evaluation episode with one env: every kind of cell and dependency in a few minutes on 2
    cores; for tests and for trying it out (its numbers mean nothing)."""
    return ExperimentSpec(
        name="smoke",
        description=_doc(smoke),
        version=1,
        tasks=("trace",),
        controllers=("oscar", "osc_nominal"),
        seeds=(1, 2),
        pretrain=Size(8, 3),
        train={"trace": Size(8, 3)},
        eval=EvalSpec(episodes=1, num_envs=1),
        finetune=FinetuneSpec(iterations=1, num_envs=1, episodes=1),
        accuracy=AccuracySpec(steps=20, num_envs=1),
    )


TABLE_I_CONTROLLERS = PAPER_CONTROLLERS + ("osc_nominal",)
"""Table I's seven controllers and osc_nominal."""


def trace_cpu() -> ExperimentSpec:
    """Path tracing, the seven controllers and osc_nominal, 3 seeds: pretraining per seed,
    training, evaluation on the train and zero-shot distributions, finetuning and its
    evaluation; sized for a CPU machine."""
    return ExperimentSpec(
        name="trace-cpu",
        description=_doc(trace_cpu) + _CPU_SIZING,
        version=2,
        tasks=("trace",),
        controllers=TABLE_I_CONTROLLERS,
        seeds=(1, 2, 3),
        pretrain=Size(128, 80),
        train={"trace": Size(128, 80)},
        eval=EvalSpec(episodes=8, num_envs=4),
        finetune=FinetuneSpec(iterations=8, episodes=8),
        accuracy=AccuracySpec(steps=300, num_envs=4),
        baseline_gravity="exact",  # its committed cells ran before "links" existed
        recipe=LEGACY_QUICK_RECIPE,  # and on the quick preset's PPO of then, the original's
    )


def pour_cpu() -> ExperimentSpec:
    """Cup pouring, where the paper's zero-shot margin is largest (its Table I,
    `oscar.experiments.analysis.paper`): OSCAR against OSC, joint position (the paper's next
    best on pour) and osc_nominal, 3 seeds, at trace-cpu's sizes but 150 training
    iterations."""
    return dataclasses.replace(
        trace_cpu(),
        name="pour-cpu",
        description=_doc(pour_cpu) + _CPU_SIZING,
        tasks=("pour",),
        controllers=("joint_position", "osc", "osc_nominal", "oscar"),
        train={"pour": Size(128, 150)},
        accuracy=AccuracySpec(steps=150, num_envs=4),
    )


def push_cpu() -> ExperimentSpec:
    """Puck pushing (the paper's Table I: OSCAR ahead of OSC zero-shot): OSCAR against OSC, IK
    (the paper's next best on push after OSC) and osc_nominal, 3 seeds, at trace-cpu's sizes
    but 150 training iterations."""
    return dataclasses.replace(
        trace_cpu(),
        name="push-cpu",
        description=_doc(push_cpu) + _CPU_SIZING,
        tasks=("push",),
        controllers=("ik", "osc", "osc_nominal", "oscar"),
        train={"push": Size(128, 150)},
    )


def ablation_trace_cpu() -> ExperimentSpec:
    """OSCAR's six Table II variants on path tracing (and osc_nominal for reference), 3 seeds,
    at trace-cpu's sizes, without the finetune phase."""
    return _ablation(
        trace_cpu(), "ablation-trace-cpu", _doc(ablation_trace_cpu) + _CPU_SIZING, version=2
    )


def _ablation(base: ExperimentSpec, name: str, description: str, version: int) -> ExperimentSpec:
    """Table II's six variants and osc_nominal (for reference) at `base`'s sizes, without the
    finetune phase, in Table II's layout."""
    return dataclasses.replace(
        base,
        name=name,
        description=description,
        version=version,
        controllers=ABLATIONS + ("osc_nominal",),
        finetune=None,
        layout="ablation",
    )


def paper() -> ExperimentSpec:
    """The paper's grid at the original's sizes, for a GPU or a cluster: the three tasks, the
    seven controllers (the torque baselines with the paper's gravity) and osc_nominal, 3 seeds;
    pretraining 4000 iterations at 2048 envs, training 4000 (trace) or 8000 (pour, push)
    iterations at 2048 envs, finetuning 1000 iterations with 4 envs, evaluation of 40 episodes
    with 4 envs."""
    return ExperimentSpec(
        name="paper",
        description=_doc(paper),
        version=2,
        tasks=("trace", "pour", "push"),
        controllers=TABLE_I_CONTROLLERS,
        seeds=(1, 2, 3),
        pretrain=Size(2048, 4000),
        train={"trace": Size(2048, 4000), "pour": Size(2048, 8000), "push": Size(2048, 8000)},
        eval=EvalSpec(episodes=40, num_envs=4),
        finetune=FinetuneSpec(iterations=1000, episodes=40),
        accuracy=AccuracySpec(steps=600, num_envs=16),
        preset="paper",
    )


def ablation_pour_paper() -> ExperimentSpec:
    """The paper's Table II: OSCAR's six variants on cup pouring at the original's sizes (and
    osc_nominal for reference), 3 seeds, without the finetune phase."""
    base = paper()
    return dataclasses.replace(
        base,
        name="ablation-pour-paper",
        description=_doc(ablation_pour_paper),
        version=1,
        tasks=("pour",),
        controllers=ABLATIONS + ("osc_nominal",),
        train={"pour": Size(2048, 8000)},
        finetune=None,
        layout="ablation",
    )


TRAIN_ENV_STEPS = {"trace": 1_500_000, "pour": 1_500_000, "push": 7_000_000}
"""Task -> env steps of each train run of the -cpu-v2 specs: OSC's env steps to 90 % of its
final train level on the `cpu` recipe, rounded up (trace: 1.44-1.50 M over seeds 1-2 of 2 M-step
runs, docs/results/recipe-sweep/, "OSC to 2 M env steps"; pour: 1.45-1.49 M over the two seeds of
three that pour in 3 M-step runs, the same README's "Confirmation on pour"; push: 6.86 M, the
mean over 3 seeds of 10 M-step runs of the training log's completed fraction, a level that stays
below 0.04, the same README's "Confirmation on push"); provisional for the tasks in
`PROVISIONAL_TASKS`, whose runs have not been measured."""
PROVISIONAL_TASKS: frozenset[str] = frozenset()
"""Tasks whose -cpu-v2 budgets are placeholders: their specs say `provisional`."""
FINETUNE_ITERATIONS = 24
"""Finetune iterations (each 1024 steps per env, 4 envs) of the -cpu-v2 specs: where OSC's
trace finetune curves have flattened (docs/results/recipe-sweep/, "Finetune on 4 envs")."""
PRETRAIN_ARM = Size(256, 300)
"""Each seed's pretraining in the -cpu-v2 specs: the base of the whole arm (the `arm`
distribution), as `models/pretrain_arm` was trained."""
V2_RECIPE = "cpu"
"""The recipe the -cpu-v2 specs train with (`oscar.rl.recipes`)."""
FINETUNE_LONG_ITERATIONS = 96
"""Finetune iterations of the `-finetune` specs: four times `FINETUNE_ITERATIONS` (393k env
steps on 4 envs, a tenth of the original's 1000 iterations), since in trace-cpu-v2 some
controllers' finetune curves (OSCAR's on two seeds of three) were still moving at 24."""
FINETUNE_LONG_CONTROLLERS = ("joint_position", "osc_fixed", "osc", "oscar", "osc_nominal")
"""The controllers of pour-cpu-v2's longer finetune: those the convergence issue asks for on pour
(OSCAR, OSC, osc_nominal, OSC with fixed gains and the old grid's best other baseline), without
the exact-gravity rows."""


def recipe_size(recipe: str, env_steps: int) -> Size:
    """A train run's size on a recipe: the recipe's env count and the iterations that make at
    least `env_steps` env steps (each the recipe's `num_steps_per_env` steps per env)."""
    from oscar.rl.recipes import get_recipe

    r = get_recipe(recipe)
    per_iteration = r.num_envs * r.ppo.num_steps_per_env
    return Size(r.num_envs, -(-env_steps // per_iteration))


_V2 = """

The comparison at convergence (issue 28): trained on the `cpu` recipe, the torque baselines
with the paper's gravity (the arm's links alone) and, as extra rows, MuJoCo's exact gravity;
32 evaluation episodes per cell and distribution, each recording its drawn parameters;
finetuning as the paper has it, with 4 envs, the trained runs also evaluated on the finetune
distribution before it (what finetuning starts from); each seed's base pretrained on the whole arm
(`PRETRAIN_ARM`). The train budgets are OSC's env steps to 90 % of its final train level on the
recipe (`TRAIN_ENV_STEPS`); where not yet measured (`PROVISIONAL_TASKS`) the spec says
`provisional`."""


def trace_cpu_v2() -> ExperimentSpec:
    """Path tracing at convergence: the seven controllers, osc_nominal and the torque baselines
    with exact gravity, 3 seeds (5 do not fit the grid's 3 hours on two cores); pretraining per
    seed on the whole arm, training on the `cpu` recipe, evaluation on the train and zero-shot
    distributions, finetuning and its evaluation."""
    return ExperimentSpec(
        name="trace-cpu-v2",
        description=_doc(trace_cpu_v2) + _V2,
        version=2,
        tasks=("trace",),
        controllers=TABLE_I_CONTROLLERS + EXACT_GRAVITY_ROWS,
        seeds=(1, 2, 3),
        pretrain=PRETRAIN_ARM,
        pretrain_distribution="arm",
        train={"trace": recipe_size(V2_RECIPE, TRAIN_ENV_STEPS["trace"])},
        eval=EvalSpec(distributions=("train", "zero_shot", "finetune"), episodes=32, num_envs=8),
        finetune=FinetuneSpec(iterations=FINETUNE_ITERATIONS, num_envs=4, episodes=32),
        accuracy=AccuracySpec(steps=300, num_envs=4),
        recipe=V2_RECIPE,
        provisional="trace" in PROVISIONAL_TASKS,
    )


def pour_cpu_v2() -> ExperimentSpec:
    """Cup pouring at convergence: OSCAR against OSC, OSC with fixed gains, joint position (the
    best other baseline of pour-cpu), osc_nominal and the OSC baselines with exact gravity, 3
    seeds, as trace-cpu-v2 otherwise."""
    return dataclasses.replace(
        trace_cpu_v2(),
        name="pour-cpu-v2",
        description=_doc(pour_cpu_v2) + _V2,
        tasks=("pour",),
        controllers=(
            "joint_position",
            "osc_fixed",
            "osc",
            "oscar",
            "osc_nominal",
            "osc_fixed_exact_gravity",
            "osc_exact_gravity",
        ),
        seeds=(1, 2, 3),
        train={"pour": recipe_size(V2_RECIPE, TRAIN_ENV_STEPS["pour"])},
        provisional="pour" in PROVISIONAL_TASKS,
        accuracy=AccuracySpec(steps=150, num_envs=4),
    )


def push_cpu_v2() -> ExperimentSpec:
    """Puck pushing at convergence: OSCAR against OSC, OSC with fixed gains, IK (the best other
    baseline of push-cpu) and osc_nominal, 3 seeds, as trace-cpu-v2 otherwise. Without the
    exact-gravity rows: at push's 7 M env steps per train cell, two more rows would take the grid
    past its 7 hours on two cores."""
    return dataclasses.replace(
        trace_cpu_v2(),
        name="push-cpu-v2",
        description=_doc(push_cpu_v2) + _V2,
        tasks=("push",),
        controllers=("ik", "osc_fixed", "osc", "oscar", "osc_nominal"),
        seeds=(1, 2, 3),
        train={"push": recipe_size(V2_RECIPE, TRAIN_ENV_STEPS["push"])},
        provisional="push" in PROVISIONAL_TASKS,
    )


def push_cpu_v2_exact_gravity() -> ExperimentSpec:
    """push-cpu-v2's extra rows, the ones it left out for time: fixed-gain OSC and OSC with
    MuJoCo's exact gravity (the weight included), 3 seeds, at push-cpu-v2's sizes (no
    pretraining: neither reads a model). `oscar experiment summary --grids ... PUSH_V2 THIS`
    adds them to Table I's push column, every other row staying push-cpu-v2's. It has no
    OSCAR, so its own report's reference is exact-gravity OSC."""
    return dataclasses.replace(
        push_cpu_v2(),
        name="push-cpu-v2-exact-gravity",
        description=_doc(push_cpu_v2_exact_gravity) + _V2,
        version=1,
        controllers=("osc_fixed_exact_gravity", "osc_exact_gravity"),
        reference="osc_exact_gravity",
    )


def push_cpu_v2_payload_masked() -> ExperimentSpec:
    """OSCAR on push learning without the samples in which the weight touched the static world
    (`oscar_payload_masked`), beside push-cpu-v2's OSCAR and osc_nominal, 3 seeds, at
    push-cpu-v2's sizes: does leaving out the steps in which the surface's push is in the
    applied torque keep the learned gravity near MuJoCo's (push-cpu-v2's OSCAR learns one 8-24
    times as far from it as the nominal model's), and what does it do to the task? Its
    pretraining, `oscar` and `osc_nominal` cells are push-cpu-v2's commands: `--reuse` of a
    push-cpu-v2 grid copies them."""
    return dataclasses.replace(
        push_cpu_v2(),
        name="push-cpu-v2-payload-masked",
        description=_doc(push_cpu_v2_payload_masked) + _V2,
        version=1,
        controllers=("osc_nominal", "oscar", "oscar_payload_masked"),
        reference="oscar_payload_masked",
    )


def pour_cpu_v2_finetune() -> ExperimentSpec:
    """pour-cpu-v2's finetune phase four times as long (`FINETUNE_LONG_ITERATIONS`), for the
    controllers the convergence issue asks for on pour (`FINETUNE_LONG_CONTROLLERS`), 3 seeds;
    every other cell is pour-cpu-v2's. Run it with `--reuse` of a pour-cpu-v2 grid that still
    has its run directories: the pretraining, training, evaluation and accuracy cells are
    copied from it (the same commands), and only the finetune cells and their evaluations run
    (their commands differ in `--iterations`)."""
    base = pour_cpu_v2()
    assert base.finetune is not None
    return dataclasses.replace(
        base,
        name="pour-cpu-v2-finetune",
        description=_doc(pour_cpu_v2_finetune) + _V2,
        version=1,
        controllers=FINETUNE_LONG_CONTROLLERS,
        finetune=dataclasses.replace(base.finetune, iterations=FINETUNE_LONG_ITERATIONS),
    )


def ablation_pour_cpu_v2() -> ExperimentSpec:
    """OSCAR's six Table II variants on cup pouring, the paper's ablation task (and osc_nominal
    for reference), 3 seeds, at pour-cpu-v2's sizes, without the finetune phase. Its
    pretraining, `oscar` and `osc_nominal` cells are pour-cpu-v2's commands: `--reuse` of a
    pour-cpu-v2 grid that still has its runs copies them."""
    return _ablation(
        pour_cpu_v2(), "ablation-pour-cpu-v2", _doc(ablation_pour_cpu_v2) + _V2, version=1
    )


SPECS: dict[str, Callable[[], ExperimentSpec]] = {
    "smoke": smoke,
    "trace-cpu": trace_cpu,
    "pour-cpu": pour_cpu,
    "push-cpu": push_cpu,
    "ablation-trace-cpu": ablation_trace_cpu,
    "trace-cpu-v2": trace_cpu_v2,
    "pour-cpu-v2": pour_cpu_v2,
    "push-cpu-v2": push_cpu_v2,
    "push-cpu-v2-exact-gravity": push_cpu_v2_exact_gravity,
    "push-cpu-v2-payload-masked": push_cpu_v2_payload_masked,
    "pour-cpu-v2-finetune": pour_cpu_v2_finetune,
    "ablation-pour-cpu-v2": ablation_pour_cpu_v2,
    "paper": paper,
    "ablation-pour-paper": ablation_pour_paper,
}
"""Registry: spec name -> factory of a fresh spec."""


def spec_names() -> list[str]:
    """The registered spec names."""
    return list(SPECS)


def get_spec(name: str) -> ExperimentSpec:
    """A fresh, validated registered spec."""
    try:
        factory = SPECS[name]
    except KeyError:
        raise SpecError(
            f"unknown experiment spec {name!r}; valid: {spec_names()} or a spec's JSON file"
        ) from None
    return validate(factory())


def load_spec(name_or_path: str) -> ExperimentSpec:
    """A registered spec by name, or a spec read from a JSON file (`spec_from_dict`)."""
    if name_or_path in SPECS or not name_or_path.endswith(".json"):
        return get_spec(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise SpecError(f"no spec file {path}; registered specs: {spec_names()}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise SpecError(f"{path} is not valid JSON: {err}") from None
    return spec_from_dict(data)
