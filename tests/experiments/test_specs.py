"""Experiment specs: the registry, validation with one-line errors, JSON round trips, and the
expansion into cells in dependency order."""

import dataclasses
import json
from pathlib import Path

import pytest

from oscar.experiments.scheduler.cells import expand, select
from oscar.experiments.scheduler.griddir import GridDir
from oscar.experiments.scheduler.kinds import command, env_steps
from oscar.experiments.specs import (
    ABLATIONS,
    EXACT_GRAVITY_ROWS,
    PAPER_CONTROLLERS,
    PRETRAIN_ARM,
    PROVISIONAL_TASKS,
    TABLE_I_CONTROLLERS,
    TRAIN_ENV_STEPS,
    VARIANTS,
    SpecError,
    Variant,
    get_spec,
    load_spec,
    spec_from_dict,
    spec_names,
    spec_to_dict,
)


def test_the_issues_specs_are_registered_and_valid():
    names = spec_names()
    for name in (
        "smoke",
        "trace-cpu",
        "pour-cpu",
        "push-cpu",
        "ablation-trace-cpu",
        "paper",
        "ablation-pour-paper",
    ):
        assert name in names
    for name in names:
        spec = get_spec(name)
        assert spec.name == name and spec.reference in spec.controllers and spec.seeds
        if not set(spec.controllers) <= set(EXACT_GRAVITY_ROWS):  # a grid of extra rows
            assert "osc_nominal" in spec.controllers  # the beyond-paper baseline
    assert set(PAPER_CONTROLLERS) <= set(get_spec("trace-cpu").controllers)
    assert set(get_spec("paper").tasks) == {"trace", "pour", "push"}
    assert get_spec("ablation-trace-cpu").controllers[: len(ABLATIONS)] == ABLATIONS
    assert get_spec("pour-cpu").controllers == ("joint_position", "osc", "osc_nominal", "oscar")
    assert get_spec("push-cpu").controllers == ("ik", "osc", "osc_nominal", "oscar")
    smoke = get_spec("smoke")
    assert len(smoke.controllers) == 2 and len(smoke.seeds) == 2


def test_unknown_names_and_fields_are_one_line_naming_the_valid_choices(tmp_path):
    with pytest.raises(SpecError) as err:
        get_spec("trace")
    assert "'trace'" in str(err.value) and "smoke" in str(err.value) and "\n" not in str(err.value)
    data = spec_to_dict(get_spec("smoke"))
    bad_controller = {**data, "controllers": ["oscar", "osc_vices"]}
    with pytest.raises(SpecError, match="unknown controller 'osc_vices'; valid: ") as err:
        spec_from_dict(bad_controller)
    assert all(name in str(err.value) for name in VARIANTS)
    with pytest.raises(SpecError, match=r"unknown field spec.seed; valid: \[.*'seeds'"):
        spec_from_dict({**data, "seed": 3})
    with pytest.raises(
        SpecError,
        match=r"unknown field spec.eval.episode; valid: \['distributions', 'episodes', 'num_envs'\]",
    ):
        spec_from_dict({**data, "eval": {"episode": 3}})
    with pytest.raises(SpecError, match="unknown task 'stack'"):
        spec_from_dict(
            {**data, "tasks": ["stack"], "train": {"stack": {"num_envs": 1, "iterations": 1}}}
        )
    with pytest.raises(SpecError, match="unknown distribution 'ood' of task 'trace'"):
        spec_from_dict({**data, "eval": {"distributions": ["ood"]}})
    with pytest.raises(SpecError, match="pretrained controller needs the spec's pretrain size"):
        spec_from_dict({**data, "pretrain": None})
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({**data, "name": "mine", "seeds": [7]}))
    assert load_spec(str(path)).seeds == (7,)
    with pytest.raises(SpecError, match="no spec file"):
        load_spec(str(tmp_path / "absent.json"))


def test_a_spec_survives_its_json_round_trip():
    for name in spec_names():
        spec = get_spec(name)
        assert spec_from_dict(json.loads(json.dumps(spec_to_dict(spec)))) == spec


def test_smoke_expands_into_its_cells_in_dependency_order():
    cells = expand(get_spec("smoke"))
    ids = [c.id for c in cells]
    assert len(ids) == len(set(ids)) == 2 + 2 * 2 * (1 + 2 + 2 + 2)  # pretrain + per run 7 cells
    assert ids[:2] == ["pretrain/s1", "pretrain/s2"]
    per_run = {i.rsplit("/", 1)[1] for i in ids if i.startswith("trace/oscar/s1/")}
    assert per_run == {
        "train",
        "eval-train",
        "eval-zero_shot",
        "accuracy-train",
        "accuracy-zero_shot",
        "finetune",
        "finetune-eval",
    }
    position = {cid: k for k, cid in enumerate(ids)}
    by_id = {c.id: c for c in cells}
    for c in cells:
        assert all(position[d] < position[c.id] for d in c.deps)  # every dependency first
    assert by_id["trace/oscar/s2/train"].deps == ("pretrain/s2",)  # OSCAR waits for its seed's
    assert by_id["trace/osc_nominal/s2/train"].deps == ()  # a baseline needs no pretraining
    assert by_id["trace/oscar/s1/finetune"].deps == ("trace/oscar/s1/train",)
    assert by_id["trace/oscar/s1/finetune-eval"].deps == ("trace/oscar/s1/finetune",)
    assert by_id["trace/oscar/s1/eval-zero_shot"].deps == ("trace/oscar/s1/train",)
    assert by_id["trace/oscar/s1/eval-zero_shot"].run == "runs/trace/oscar/s1/train"
    assert by_id["trace/oscar/s1/finetune-eval"].run == "runs/trace/oscar/s1/finetune"


def test_paper_grid_size_and_the_model_accuracy_cells():
    cells = expand(get_spec("paper"))
    kinds = {}
    for c in cells:
        kinds[c.kind] = kinds.get(c.kind, 0) + 1
    runs = 3 * 8 * 3  # tasks x controllers (seven and osc_nominal) x seeds
    assert kinds == {
        "pretrain": 3,
        "train": runs,
        "eval": 3 * runs,
        "finetune": runs,
        "accuracy": 3 * 2 * 3 * 2,
    }  # (oscar, osc_nominal) x tasks x seeds x dists
    assert {c.variant for c in cells if c.kind == "accuracy"} == {"oscar", "osc_nominal"}
    ablation = expand(get_spec("ablation-trace-cpu"))
    assert not any(c.kind == "finetune" for c in ablation)
    assert {c.variant for c in ablation if c.kind == "train" and not c.deps} == {
        "oscar_base_scratch",
        "osc_nominal",
    }


def test_select_takes_the_cells_a_pattern_needs():
    cells = expand(get_spec("smoke"))
    chosen = [c.id for c in select(cells, ["trace/oscar/s1/finetune-eval"])]
    assert chosen == [
        "pretrain/s1",
        "trace/oscar/s1/train",
        "trace/oscar/s1/finetune",
        "trace/oscar/s1/finetune-eval",
    ]
    assert len(select(cells, ["pretrain/*"])) == 2 and select(cells, []) == cells
    with pytest.raises(ValueError, match="no cell matches"):
        select(cells, ["push/*"])


def test_cell_commands_are_the_clis(tmp_path):
    spec = dataclasses.replace(get_spec("ablation-trace-cpu"))
    grid = GridDir(tmp_path)
    by_id = {c.id: c for c in expand(spec)}
    train = command(
        by_id["trace/oscar_base_finetune/s2/train"], spec, grid, threads=1, resume=False
    )
    argv = list(train.argv)
    assert argv[:5] == ["train", "--task", "trace", "--controller", "oscar"]
    assert argv[argv.index("--residual") + 1] == "none" and "--no-freeze-base" in argv
    assert argv[argv.index("--pretrained") + 1] == str(tmp_path.resolve() / "runs/pretrain/s2")
    assert argv[argv.index("--iterations") + 1] == str(spec.train["trace"].iterations)
    scratch = command(by_id["trace/oscar_base_scratch/s1/train"], spec, grid, 1, resume=True)
    assert "--pretrained" not in scratch.argv and scratch.argv[-1] == "--resume"
    ev = command(by_id["trace/oscar/s1/eval-zero_shot"], spec, grid, 1, resume=False)
    assert ev.argv[:4] == (
        "eval",
        str(grid.root / "runs/trace/oscar/s1/train"),
        "--distribution",
        "zero_shot",
    )
    assert ev.locks  # two evals of one run take turns on its eval.json
    smoke = get_spec("smoke")
    ft = {c.id: c for c in expand(smoke)}["trace/oscar/s1/finetune"]
    fresh, resumed = (command(ft, smoke, grid, 1, resume=r).argv for r in (False, True))
    assert fresh[:2] == ("finetune", str(grid.root / "runs/trace/oscar/s1/train"))
    assert resumed[:2] == ("train", "--resume")


@pytest.mark.parametrize("problem", ["spec", "controller", "field"])
def test_the_command_line_says_one_line_and_writes_nothing(tmp_path, capsys, problem):
    from oscar.cli import main

    data = spec_to_dict(get_spec("smoke"))
    target, expected = {
        "spec": ("nope", "unknown experiment spec 'nope'; valid: ['smoke', "),
        "controller": (
            {**data, "controllers": ["oscar", "vices"]},
            "unknown controller 'vices'; valid: ",
        ),
        "field": ({**data, "seed": 1}, "unknown field spec.seed; valid: "),
    }[problem]
    if isinstance(target, dict):
        path = tmp_path / "spec.json"
        path.write_text(json.dumps(target))
        target = str(path)
    out = tmp_path / "grid"
    with pytest.raises(SystemExit) as exit_:
        main(["experiment", "run", target, "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("oscar: error: " + expected) and "\n" not in err
    assert not out.exists()


def test_every_kind_of_cell_is_in_the_kinds_table():
    """The kinds a cell may have (`Kind`) are the table's, and the cells of the registered specs
    use every one of them."""
    import typing

    from oscar.experiments.scheduler.cells import Cell, Kind
    from oscar.experiments.scheduler.kinds import KINDS, owns_run

    assert set(typing.get_args(Kind)) == set(KINDS)
    used = {c.kind for name in spec_names() for c in expand(get_spec(name))}
    assert used == set(KINDS)
    runs = {k for k in KINDS if owns_run(Cell("x", k, 1))}
    assert runs == {"pretrain", "train", "finetune"}


@pytest.mark.parametrize("name", [n for n, v in VARIANTS.items() if v.model_variant is not None])
def test_a_variants_train_flags_give_its_model_variant(name):
    """Parsed by `oscar train` as a user's command line is, a variant's flags give the run the
    switches of its model variant (`MODEL_VARIANTS`, the one table of them)."""
    import tyro

    from oscar.cli import TrainArgs
    from oscar.dynamics.model import MODEL_VARIANTS

    v = VARIANTS[name]
    args = tyro.cli(TrainArgs, args=["--controller", v.controller, *v.train_args()])
    want = MODEL_VARIANTS[v.model_variant]
    assert args.residual == want.residual and args.freeze_base == want.freeze_base
    if want.residual != "none":  # the latent feeds the residual alone
        assert args.extrinsics == want.extrinsics


def test_the_v2_specs_are_the_issues():
    """trace: every controller, 3 seeds; pour and push: OSCAR, OSC, osc_nominal, fixed-gain OSC
    and the old grid's best other baseline, 3 seeds, pour also the exact-gravity rows of theirs;
    the `cpu` recipe at budgets of at least OSC's measured env steps to 90 %, 32 episodes,
    finetuning on 4 envs, each seed's base pretrained on the whole arm."""
    from oscar.rl.recipes import get_recipe

    trace, pour, push = (get_spec(f"{t}-cpu-v2") for t in ("trace", "pour", "push"))
    assert trace.controllers == TABLE_I_CONTROLLERS + EXACT_GRAVITY_ROWS and trace.seeds == (
        1,
        2,
        3,
    )
    common = {
        "oscar",
        "osc",
        "osc_nominal",
        "osc_fixed",
        "osc_fixed_exact_gravity",
        "osc_exact_gravity",
    }
    assert set(pour.controllers) == common | {"joint_position"} and pour.seeds == (1, 2, 3)
    assert set(push.controllers) == common - set(EXACT_GRAVITY_ROWS) | {"ik"}
    assert push.seeds == (1, 2, 3)
    assert TRAIN_ENV_STEPS["trace"] >= 1_500_000  # OSC's 90 % point, 1.44-1.50 M, rounded up
    assert TRAIN_ENV_STEPS["pour"] >= 1_490_000  # 1.45-1.49 M on the seeds that pour
    assert TRAIN_ENV_STEPS["push"] >= 6_860_000  # 5.30, 9.25 and 6.03 M on the 3 seeds
    assert PROVISIONAL_TASKS == set()
    recipe = get_recipe("cpu")
    per_iteration = recipe.num_envs * recipe.ppo.num_steps_per_env
    for spec in (trace, pour, push):
        (task,) = spec.tasks
        size = spec.train[task]
        assert spec.recipe == "cpu" and spec.baseline_gravity == "links"
        assert spec.provisional == (task in PROVISIONAL_TASKS)
        assert size.num_envs == recipe.num_envs
        steps = TRAIN_ENV_STEPS[task]
        assert (size.iterations - 1) * per_iteration < steps <= size.iterations * per_iteration
        assert spec.eval.episodes >= 32 and "zero_shot" in spec.eval.distributions
        assert spec.finetune.num_envs == 4 and spec.finetune.episodes >= 32
        assert spec.finetune.distribution in spec.eval.distributions  # before finetuning too
        assert spec.pretrain == PRETRAIN_ARM and spec.pretrain_distribution == "arm"
        train = next(c for c in expand(spec) if c.kind == "train")
        assert env_steps(spec, train) == size.iterations * per_iteration  # the recipe's rollout


def test_env_steps_are_each_runs_envs_iterations_and_its_phases_rollout():
    """A spec without a recipe trains on its preset's task-phase rollout (quick: the cpu
    recipe's 16 steps per env, paper: the original's 32) and pretrains on the preset's
    pretraining rollout (32); a finetune run steps 1024 per env; eval cells make no run."""
    rollouts = {"smoke": 16, "paper": 32, "trace-cpu": 32, "trace-cpu-v2": 16}
    for name, train_steps in rollouts.items():
        spec = get_spec(name)
        cells = {c.kind: c for c in expand(spec)}
        train, pre, ft = spec.train[cells["train"].task], spec.pretrain, spec.finetune
        assert env_steps(spec, cells["train"]) == train.num_envs * train.iterations * train_steps
        assert env_steps(spec, cells["pretrain"]) == pre.num_envs * pre.iterations * 32
        assert env_steps(spec, cells["finetune"]) == ft.num_envs * ft.iterations * 1024
        assert env_steps(spec, cells["eval"]) == 0


def test_pretrain_cells_pass_the_specs_distribution_as_oscar_pretrain_parses_it(tmp_path):
    """The v2 specs' bases are pretrained on the whole arm, as models/pretrain_arm's COMMAND
    says; the committed -cpu specs pass no distribution (the preset's, what their cells ran)."""
    import tyro

    from oscar.cli import PretrainArgs

    for name, wanted in (("trace-cpu-v2", "arm"), ("trace-cpu", None)):
        spec = get_spec(name)
        cell = {c.id: c for c in expand(spec)}["pretrain/s1"]
        argv = command(cell, spec, GridDir(tmp_path), threads=1, resume=False).argv
        args = tyro.cli(PretrainArgs, args=list(argv[1:]))
        assert args.distribution == wanted
        assert (args.num_envs, args.iterations) == (
            spec.pretrain.num_envs,
            spec.pretrain.iterations,
        )
    released = (Path(__file__).parents[2] / "models/pretrain_arm/COMMAND").read_text()
    assert (
        "--distribution arm" in released and f"--iterations {PRETRAIN_ARM.iterations}" in released
    )
    with pytest.raises(SpecError, match=r"unknown pretrain_distribution 'hand'; valid: \['train'"):
        spec_from_dict({**spec_to_dict(get_spec("trace-cpu-v2")), "pretrain_distribution": "hand"})


def _train_args(spec_name: str, variant: str, tmp_path):
    import tyro

    from oscar.cli import TrainArgs

    spec = get_spec(spec_name)
    cell = {c.id: c for c in expand(spec)}[f"{spec.tasks[0]}/{variant}/s1/train"]
    argv = command(cell, spec, GridDir(tmp_path), threads=1, resume=False).argv
    assert argv[0] == "train"
    return tyro.cli(TrainArgs, args=list(argv[1:]))


@pytest.mark.parametrize(
    ("spec", "variant", "gravity"),
    [
        ("trace-cpu-v2", "osc", "links"),
        ("trace-cpu-v2", "joint_torque", "links"),
        ("trace-cpu-v2", "osc_fixed", "links"),
        ("trace-cpu-v2", "osc_exact_gravity", "exact"),
        ("trace-cpu-v2", "joint_torque_exact_gravity", "exact"),
        ("trace-cpu-v2", "oscar", None),
        ("trace-cpu-v2", "osc_nominal", None),
        ("trace-cpu-v2", "ik", None),
        ("trace-cpu", "osc", "exact"),
        ("pour-cpu", "osc", "exact"),
        ("push-cpu", "osc", "exact"),
        ("push-cpu-v2-exact-gravity", "osc_exact_gravity", "exact"),
        ("push-cpu-v2-exact-gravity", "osc_fixed_exact_gravity", "exact"),
        ("paper", "osc", "links"),
    ],
)
def test_train_commands_give_the_torque_baselines_their_gravity(spec, variant, gravity, tmp_path):
    """As `oscar train` parses them: the paper's gravity for the Table I baselines of the new
    specs, exact for their extra rows and for the committed -cpu grids' baselines (what their
    cells ran with), no flag for controllers that read their model's gravity; the v2 specs'
    recipe, the committed -cpu grids' original PPO (the quick preset's when they ran), none for
    the paper spec (its preset's PPO, the original's)."""
    args = _train_args(spec, variant, tmp_path)
    assert args.controller == VARIANTS[variant].controller
    assert args.baseline_gravity == gravity
    recipes = {"trace-cpu-v2": "cpu", "push-cpu-v2-exact-gravity": "cpu", "paper": None}
    assert args.recipe == recipes.get(spec, "original")


def test_gravity_recipe_and_legacy_fields_are_checked(monkeypatch):
    data = spec_to_dict(get_spec("trace-cpu"))
    with pytest.raises(SpecError, match=r"unknown recipe 'gpu'; valid: \['original', "):
        spec_from_dict({**data, "recipe": "gpu"})
    with pytest.raises(SpecError, match=r"unknown baseline_gravity 'mass'; valid: \['links'"):
        spec_from_dict({**data, "baseline_gravity": "mass"})
    monkeypatch.setitem(VARIANTS, "oscar_exact", Variant("oscar", "x", gravity="exact"))
    with pytest.raises(SpecError, match="variant 'oscar_exact': gravity 'exact' needs a torque"):
        spec_from_dict({**data, "controllers": [*data["controllers"], "oscar_exact"]})
    # a grid saved before the field ran its baselines with exact gravity; a new spec file does not
    old = {k: v for k, v in data.items() if k != "baseline_gravity"}
    assert spec_from_dict(old, saved=True).baseline_gravity == "exact"
    assert spec_from_dict(old).baseline_gravity == "links"
    # and before the recipe field, on the quick preset's PPO of then: the original's
    old = {k: v for k, v in data.items() if k not in ("baseline_gravity", "recipe")}
    assert spec_from_dict(old, saved=True).recipe == "original"
    assert spec_from_dict(old).recipe is None
    paper = {k: v for k, v in spec_to_dict(get_spec("paper")).items() if k != "recipe"}
    assert spec_from_dict(paper, saved=True).recipe is None  # the paper preset's PPO: unchanged
    for name in ("cpu", "original"):
        assert spec_from_dict({**old, "recipe": name}, saved=True).recipe == name


def _reused_as(cell, spec, grid) -> tuple[str, ...]:
    """A cell's command as `--reuse` compares it (`normalized_command`)."""
    from oscar.experiments.scheduler.reuse import normalized_command

    shell = command(cell, spec, grid, 1, resume=False).shell()
    return normalized_command(shell, grid.root, spec.recipe)


def test_push_v2s_extra_rows_are_its_cells_for_the_exact_gravity_baselines(tmp_path):
    """push-cpu-v2-exact-gravity: the two exact-gravity torque baselines push-cpu-v2 left out,
    with its seeds, budget, evaluations and finetuning and no pretraining (neither reads a
    model); each of its cells is the cell push-cpu-v2 would have for that controller."""
    extra, base = get_spec("push-cpu-v2-exact-gravity"), get_spec("push-cpu-v2")
    assert set(extra.controllers) == set(EXACT_GRAVITY_ROWS) - {"joint_torque_exact_gravity"}
    assert extra.tasks == base.tasks and extra.seeds == base.seeds and extra.train == base.train
    assert (extra.eval, extra.finetune, extra.recipe) == (base.eval, base.finetune, base.recipe)
    cells = expand(extra)
    assert {c.kind for c in cells} == {"train", "eval", "finetune"}
    with_rows = dataclasses.replace(base, controllers=base.controllers + extra.controllers)
    theirs = {c.id: c for c in expand(with_rows)}
    grid = GridDir(tmp_path)
    for cell in cells:
        mine = command(cell, extra, grid, threads=1, resume=False).argv
        assert mine == command(theirs[cell.id], with_rows, grid, threads=1, resume=False).argv


def test_the_longer_finetune_spec_runs_only_pour_cpu_v2s_finetune_cells_again(tmp_path):
    """pour-cpu-v2-finetune's cells are pour-cpu-v2's for its controllers, every command the same
    (so `--reuse` of a pour-cpu-v2 grid copies them) except the finetune runs', which train four
    times as many iterations on the same 4 envs and are evaluated on as many episodes."""
    from oscar.experiments.specs import FINETUNE_ITERATIONS, FINETUNE_LONG_ITERATIONS

    long, base = get_spec("pour-cpu-v2-finetune"), get_spec("pour-cpu-v2")
    assert FINETUNE_LONG_ITERATIONS == 4 * FINETUNE_ITERATIONS == 4 * base.finetune.iterations
    assert set(long.controllers) == {"oscar", "osc", "osc_nominal", "osc_fixed", "joint_position"}
    assert long.finetune.num_envs == base.finetune.num_envs == 4
    assert long.finetune.episodes == base.finetune.episodes
    grid = GridDir(tmp_path)
    theirs = {c.id: c for c in expand(base)}
    differ = set()
    for cell in expand(long):
        assert cell.id in theirs
        mine, other = _reused_as(cell, long, grid), _reused_as(theirs[cell.id], base, grid)
        if mine != other:
            differ.add(cell.kind)
            argv = list(mine)
            assert argv[argv.index("--iterations") + 1] == str(FINETUNE_LONG_ITERATIONS)
            assert list(other)[argv.index("--iterations") + 1] == str(FINETUNE_ITERATIONS)
    assert differ == {"finetune"}


def test_the_pour_ablation_takes_pour_cpu_v2s_base_oscar_and_nominal_cells():
    """ablation-pour-cpu-v2: Table II's six variants and osc_nominal at pour-cpu-v2's sizes,
    without finetuning; every cell both specs have (the pretraining, `oscar`, `osc_nominal`,
    their evaluations and accuracy cells) runs pour-cpu-v2's command, so `--reuse` copies it."""
    abl, base = get_spec("ablation-pour-cpu-v2"), get_spec("pour-cpu-v2")
    assert abl.controllers == ABLATIONS + ("osc_nominal",) and abl.finetune is None
    assert abl.tasks == ("pour",) and abl.seeds == base.seeds and abl.train == base.train
    grid = GridDir(Path("/grid"))
    theirs = {c.id: c for c in expand(base)}
    shared = [c for c in expand(abl) if c.id in theirs]
    assert {c.variant for c in shared} == {None, "oscar", "osc_nominal"}
    assert {c.kind for c in shared} == {"pretrain", "train", "eval", "accuracy"}
    for cell in shared:
        assert _reused_as(cell, abl, grid) == _reused_as(theirs[cell.id], base, grid), cell.id


def test_the_payload_masked_push_grid_takes_push_cpu_v2s_base_and_oscar_cells():
    """push-cpu-v2-payload-masked: OSCAR with the payload-contact mask beside push-cpu-v2's
    OSCAR and osc_nominal, at its sizes; every cell of theirs both have runs push-cpu-v2's command (so `--reuse`
    copies it), and the masked variant's train command is OSCAR's with the one flag added."""
    masked, base = get_spec("push-cpu-v2-payload-masked"), get_spec("push-cpu-v2")
    assert masked.controllers == ("osc_nominal", "oscar", "oscar_payload_masked")
    assert masked.reference == "oscar_payload_masked"
    assert (masked.train, masked.eval, masked.finetune) == (base.train, base.eval, base.finetune)
    grid = GridDir(Path("/grid"))
    theirs = {c.id: c for c in expand(base)}
    cells = expand(masked)
    shared = [c for c in cells if c.id in theirs]
    assert {c.variant for c in shared} == {None, "oscar", "osc_nominal"}
    for cell in shared:
        assert _reused_as(cell, masked, grid) == _reused_as(theirs[cell.id], base, grid), cell.id
    ids = {c.id: c for c in cells}
    mine = list(_reused_as(ids["push/oscar_payload_masked/s1/train"], masked, grid))
    other = list(_reused_as(ids["push/oscar/s1/train"], masked, grid))
    assert mine.count("--mask-payload-contacts") == 1
    mine.remove("--mask-payload-contacts")
    assert [a.replace("oscar_payload_masked", "oscar") for a in mine] == other
