"""The `oscar` command line: one subcommand per job of the paper's procedure (tyro).

oscar pretrain [--preset quick]                         task-agnostic DeLaN pretraining
oscar train --task trace --controller oscar --pretrained RUN
oscar finetune RUN --distribution finetune --num-envs 4
oscar eval RUN --distribution zero_shot --episodes 40 [--video out.mp4]
oscar release RUN --out models/NAME [--command "..."]   weights, config and versions of a run
oscar demo                                              the simulator demos (make sim-demo)
oscar quick                                             the procedure at a small size (make demo)
oscar experiment list|run|status|report                 grids of the above (oscar.experiments)

Every training command (pretrain, train, finetune) and eval takes `--backend cpu|warp` and
`--device cpu|cuda|cuda:<index>`, recorded in the run's config: the env, controller, dynamics
model and PPO all run on the backend's device (`--preset paper` picks warp where CUDA is
available).

A training command prints one line per iteration and a few lines per phase; `--verbose` prints
what rsl_rl prints as well (its model dumps, observation sets, git-diff banner and its block per
iteration, in place of the line). `--logger tensorboard|wandb|none` says where the run's
scalars go besides metrics.json (`oscar.rl.loggers`; TensorBoard if not given).

The training commands' options are generated from the run's config, `oscar.rl.config.
TrainConfig` (`oscar.options`: each option's type and help are its config field's; the tables
`RUN_OPTIONS`, `TRAIN_OPTIONS` and `FINETUNE_OPTIONS` say which field each sets): its own fields
as `--num-envs`, `--update-threads` ..., every PPO setting as `--ppo.learning-rate 5e-4
--ppo.num-steps-per-env 16 ...` and the dynamics learner's as `--dynamics.lr 3e-4 ...`, each
replacing the recipe's or the preset's, and the ablation switches under their own names
(`--residual`, `--no-extrinsics`, `--no-freeze-base`, `--normalize-dynamics`,
`--dynamics-samples`). `oscar train|pretrain --recipe NAME` takes a named recipe's env count and
PPO settings in place of the preset's (`oscar.rl.recipes`). Every given value is checked against
its field's range (`oscar.rl.config.RANGES`, the same check `oscar.rl.runner.check_config`
makes) before any work starts, the error naming the option, the value and the range.

`oscar train|pretrain --resume --run-dir RUN` and `oscar finetune SRC --resume` continue a run
where it stopped, up to its own total unless --iterations gives another. Every option is
checked before any work starts: a bad value, path or file is a `UserError`, printed as one
line (`oscar: error: ...`, exit code 2) naming the value and what is allowed; any other error
is a defect and shows its traceback. OSCAR_DEBUG=1 shows the traceback of a user error too.
Ctrl-C during training saves the iteration it came in and prints the command that continues
the run (exit code 130); a second Ctrl-C stops at once.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Literal

import tyro

from oscar.demos.pipeline import QuickConfig
from oscar.demos.simulator.hold_pose import HoldPoseDemoConfig, run_hold_pose
from oscar.demos.simulator.trace import TraceDemoConfig, run_trace_demo
from oscar.errors import UserError
from oscar.experiments.command import ExperimentArgs
from oscar.options import (
    Given,
    Option,
    apply,
    changes,
    config_options,
    given,
    optional_options,
    spellings,
)
from oscar.ranges import Valid, check, integer, number
from oscar.rl.config import TrainConfig

_PRESET = "(default: the preset's)"

PPOOptions = optional_options(
    TrainConfig,
    "PPOOptions",
    "ppo",
    exclude=("save_interval",),
    hint="(default: the recipe's, else the preset's)",
)
"""`--ppo.<field>`: the `PPOConfig` fields a command line gives (`--save-interval` is its
checkpoint interval)."""

ABLATION_SWITCHES = ("residual", "extrinsics", "freeze_base", "normalize_joints", "max_samples")
"""The `DynamicsTrainConfig` fields with options of their own names (`TRAIN_OPTIONS`)."""

DynamicsOptions = optional_options(
    TrainConfig, "DynamicsOptions", "dynamics", exclude=ABLATION_SWITCHES, hint=_PRESET
)
"""`--dynamics.<field>`: the other `DynamicsTrainConfig` fields a command line gives."""


@dataclass
class _RunCommand:
    """The options of `oscar pretrain` and `oscar train` that are not fields of the run's
    config."""

    preset: Literal["quick", "paper"] = "quick"
    """quick: small sizes for a CPU, the `cpu` recipe's PPO in training (the original's in
    pretraining); paper: 2048 envs and the original's PPO and iterations (a GPU)."""
    resume: bool = False
    """Continue the run in --run-dir where it stopped: from its newest intact checkpoint (from
    its beginning if it has none), up to its own total unless --iterations is given (it becomes
    the run's new total). Options that define the run (task, controller, seed, envs, model,
    PPO) must be left out or be the run's; the threads, checkpoint interval, backend, device
    and logger may change (`RESUME_OVERRIDES`)."""
    verbose: bool = False
    """Print what rsl_rl prints (model dumps, observation sets, git-diff banner, its block per
    iteration instead of the one line: `oscar.rl.progress`)."""
    recipe: str | None = None
    """A named recipe's env count and PPO settings in place of the preset's (`oscar.rl.recipes`:
    original, playground, cpu); --num-envs and --ppo.* replace the recipe's. The preset's
    iterations stay: at another rollout length the same iterations are other env steps."""
    ppo: PPOOptions = field(default_factory=PPOOptions)
    """PPO settings (`oscar.rl.config.PPOConfig`), each replacing the recipe's or the preset's.
    With --resume each must be the run's (as must --recipe's): a resumed run keeps the PPO it
    started with, its learning rate restored from the checkpoint's optimizer."""
    dynamics: DynamicsOptions = field(default_factory=DynamicsOptions)
    """The dynamics learner's settings (`oscar.rl.config.DynamicsTrainConfig`), each replacing
    the preset's."""


RUN_OPTIONS: dict[str, Option] = {
    "seed": Option("seed", "(default: 1)"),
    "num_envs": Option("num_envs", "(default: the recipe's, else the preset's)"),
    "iterations": Option("iterations", "(default: the preset's; with --resume the run's own)"),
    "distribution": Option("distribution", "(default: the preset's)"),
    "run_dir": Option("run_dir", "(default: a new one under runs/)"),
    "torch_threads": Option("torch_threads", "(default: 1)"),
    "update_threads": Option("update_threads", "(default: --torch-threads)"),
    "dynamics_thread": Option("dynamics_thread", "(default: True)"),
    "save_interval": Option("ppo.save_interval", "(default: the preset's, 50)"),
    "backend": Option("backend", "(default: the preset's: quick cpu, paper warp with CUDA)"),
    "device": Option("device", "(default: the backend's)"),
    "logger": Option("logger", "(default: tensorboard; with --resume the run's own)"),
    "video_every": Option("video_every", "(default: 0)"),
    "normalize_dynamics": Option("dynamics.normalize_joints", _PRESET),
    "dynamics_samples": Option(
        "dynamics.max_samples", _PRESET, note="0 for all", to_config=lambda v: v or None
    ),
}
"""The options of `oscar pretrain` and `oscar train`: option name -> the `TrainConfig` field it
sets (`oscar.options`)."""

TRAIN_OPTIONS: dict[str, Option] = {
    "task": Option("task", "(default: trace)"),
    "controller": Option("controller", "(default: osc)"),
    "pretrained": Option("pretrained", "(default: none, the base trains from scratch)"),
    "residual": Option("dynamics.residual", _PRESET),
    "extrinsics": Option("dynamics.extrinsics", flag=True),
    "freeze_base": Option("dynamics.freeze_base", flag=True),
    "baseline_gravity": Option("baseline_gravity", "(default: links)"),
    "mask_payload_contacts": Option("mask_payload_contacts", flag=True),
}
"""The options of `oscar train` beside `RUN_OPTIONS`."""

SET_BY_COMMAND = {
    "train": ("phase", "init_from"),
    "pretrain": ("phase", "init_from", *(option.path for option in TRAIN_OPTIONS.values())),
}
"""The `TrainConfig` fields a command sets itself rather than through an option (a pretraining
run trains the base alone, of oscar, on the pretraining task)."""

RESUME_OVERRIDES = frozenset(
    "torch_threads update_threads dynamics_thread video_every ppo.save_interval backend device "
    "logger".split()
)
"""The fields a resumed run takes from the command line: those that do not define the run."""

PretrainArgs = config_options(
    TrainConfig,
    "PretrainArgs",
    RUN_OPTIONS,
    bases=(_RunCommand,),
    doc="""Task-agnostic pretraining: the DeLaN base trained from scratch beside a policy that
    follows random straight segments (the bare arm, fixed dynamics; --distribution: train, the
    original's segments, or workspace, segments reaching all three tasks' states).""",
)

TrainArgs = config_options(
    TrainConfig,
    "TrainArgs",
    {**TRAIN_OPTIONS, **RUN_OPTIONS},
    bases=(_RunCommand,),
    doc="Train a policy on a task with a controller; oscar starts from a pretrained base.",
)


@dataclass
class _FinetuneCommand:
    """The options of `oscar finetune` that are not fields of the run's config."""

    run: tyro.conf.Positional[str]
    """The trained run's directory."""
    resume: bool = False
    """Continue the finetune run in --run-dir (default: <run>/finetune_<distribution>) where it
    stopped, up to its own total unless --iterations is given."""
    verbose: bool = False
    """Print what rsl_rl prints (model dumps, observation sets, git-diff banner, its block per
    iteration instead of the one line)."""


FINETUNE_OPTIONS: dict[str, Option] = {
    "distribution": Option("distribution", "(default: finetune)"),
    "num_envs": Option("num_envs", "(default: 4, the original's)"),
    "iterations": Option(
        "iterations", "(default: 20, of 1024 steps per env; with --resume the run's own)"
    ),
    "run_dir": Option("run_dir", "(default: <run>/finetune_<distribution>)"),
    "save_interval": Option("ppo.save_interval", "(default: the trained run's)"),
    "backend": Option("backend", "(default: the trained run's)"),
    "device": Option("device", "(default: the trained run's)"),
    "logger": Option("logger", "(default: the trained run's; with --resume the finetune run's)"),
}
"""The options of `oscar finetune`: option name -> the `TrainConfig` field it sets."""

FinetuneArgs = config_options(
    TrainConfig,
    "FinetuneArgs",
    FINETUNE_OPTIONS,
    bases=(_FinetuneCommand,),
    doc="""Continue a trained run under a shifted distribution with few envs (the original's
    finetune PPO: horizon 1024, minibatches of 512, fresh optimizers).""",
)


@dataclass
class EvalArgs:
    """Evaluate a run's deterministic policy; writes <run>/eval.json (or --eval-file): per
    distribution the summary (mean, std, median, 10th and 90th percentiles of each metric) and
    each episode's metrics and drawn parameters (`per_episode`); prints the summary."""

    run: tyro.conf.Positional[str]
    """The run directory, or a released model directory (`oscar release`, models/)."""
    distribution: str = "train"
    """Distribution to evaluate on (train, zero_shot, finetune)."""
    episodes: int = 40
    """Episodes in total."""
    num_envs: int = 4
    """Parallel envs."""
    video: str | None = None
    """Write a video of env 0's first episode to this mp4 path."""
    backend: str | None = None
    """Simulator backend: cpu or warp (the run's if not given)."""
    device: str | None = None
    """Device: cpu, cuda or cuda:<index> (the run's if not given)."""
    eval_file: str | None = None
    """Add the results to this JSON file instead of <run>/eval.json (e.g. to leave a committed
    released directory unchanged)."""
    seed: int | None = None
    """The env seed that draws the episodes (the run's seed if not given: the evaluation the
    run's committed results were made with)."""
    verbose: bool = False
    """Print what rsl_rl prints as it builds the policy (model dumps, observation sets)."""


@dataclass
class ReleaseArgs:
    """Release a trained run: its latest checkpoint without optimizer or env state (model.pt),
    its config, versions, evaluations and the command that made it, in a new directory that
    `oscar eval` and `oscar finetune` take as they take a run (`oscar.rl.release`)."""

    run: tyro.conf.Positional[str]
    """The run directory."""
    out: str
    """The released directory (new or empty), e.g. models/trace_oscar."""
    command: str | None = None
    """The command that made the run, for COMMAND and README.md ("not recorded" if not
    given)."""


EVAL_RANGES: dict[str, Valid] = {"episodes": integer(1), "num_envs": integer(1), "seed": integer(0)}
"""The valid values of `oscar eval`'s numbers."""

QUICK_RANGES: dict[str, Valid] = {
    **{
        name: integer(1)
        for name in (
            "num_envs",
            "pretrain_iterations",
            "train_iterations",
            "eval_episodes",
            "released_episodes",
            "video_frame_every",
            "progress_every",
        )
    },
    "seed": integer(0),
}
"""The valid values of `oscar quick`'s numbers."""

DEMO_RANGES: dict[str, Valid] = {
    "num_envs": integer(1),
    "seed": integer(0),
    "seconds": number(0, low_open=True),
}
"""The valid values of `oscar demo`'s numbers."""


def pretrain(args: Any) -> None:
    from oscar.rl.phases import PRETRAIN_TASK, run_config
    from oscar.rl.runner import train

    options = _checked_options(args)
    _check_distribution(PRETRAIN_TASK, args.distribution, "a pretraining distribution")
    if args.resume:
        _resume(args, ("pretrain",), options)
        return
    cfg = run_config(args.preset, PRETRAIN_TASK)
    train(_checked_config(_configured(cfg, args, options), PretrainArgs))


def train_cmd(args: Any) -> None:
    from oscar.controllers import controller_names
    from oscar.rl.phases import run_config
    from oscar.rl.runner import train
    from oscar.tasks import task_names

    options = _checked_options(args)
    task, controller = _or(args.task, "trace"), _or(args.controller, "osc")
    if task not in task_names():
        raise UserError(f"unknown task {task!r}; valid: {task_names()}")
    if controller not in controller_names():
        raise UserError(f"unknown controller {controller!r}; valid: {controller_names()}")
    if args.pretrained is not None and controller != "oscar" and not args.resume:
        raise UserError("--pretrained only applies to --controller oscar")
    _check_distribution(task, args.distribution, f"a distribution of task {task!r}")
    if args.resume:
        _resume(args, ("train", "finetune"), options)
        return
    cfg = _configured(run_config(args.preset, task, controller=controller), args, options)
    if cfg.dynamics.residual == "none":  # the latent feeds the residual alone
        cfg.dynamics = dataclasses.replace(cfg.dynamics, extrinsics=False)
    train(_checked_config(cfg, TrainArgs))


def finetune(args: Any) -> None:
    from oscar.rl.phases import finetune_config
    from oscar.rl.runner import resume_run, train
    from oscar.rl.runs import load_config
    from oscar.tasks import distributions

    options = _checked_options(args)
    distribution = _or(args.distribution, "finetune")
    run_dir = args.run_dir or os.path.join(args.run, f"finetune_{distribution}")
    if args.resume:
        expect, override = _resume_settings(options)
        resume_run(
            run_dir,
            args.iterations,
            phases=("finetune",),
            expect={"init_from": (args.run, args.run), **expect},
            override=override,
        )
        return
    task = load_config(args.run).task
    if distribution not in distributions(task):
        raise UserError(
            f"unknown distribution {distribution!r} of task {task!r}; valid: "
            f"{list(distributions(task))}"
        )
    cfg = finetune_config(
        args.run, distribution, _or(args.num_envs, 4), _or(args.iterations, 20), run_dir
    )
    train(_checked_config(apply(cfg, changes(options)), FinetuneArgs))


def evaluate_cmd(args: EvalArgs) -> None:
    from oscar.files import check_file_path, read_json
    from oscar.rl.evaluate import EVAL_FILE, PER_EPISODE, evaluate
    from oscar.rl.runs import load_config

    _check_numbers(args, EVAL_RANGES)
    load_config(args.run)  # a run directory with a config that loads
    results = args.eval_file or os.path.join(args.run, EVAL_FILE)
    if os.path.exists(results):
        read_json(results)  # parses, so the results can be added
    elif args.eval_file is not None:
        check_file_path(args.eval_file, "--eval-file")
    if args.video is not None:
        check_file_path(args.video, "--video")

    summary = evaluate(
        args.run,
        args.distribution,
        args.episodes,
        args.num_envs,
        args.video,
        backend=args.backend,
        device=args.device,
        eval_file=args.eval_file,
        seed=args.seed,
    )
    print(json.dumps({k: v for k, v in summary.items() if k != PER_EPISODE}, indent=2))


def release(args: ReleaseArgs) -> None:
    from oscar.rl.release import release_run
    from oscar.rl.runs import RELEASED_MODEL

    out = release_run(args.run, args.out, args.command)
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    listed = ", ".join(
        f"{name} ({size / 1e6:.2f} MB)" if name == RELEASED_MODEL else name
        for name, size in sizes.items()
    )
    print(f"released {args.run} to {out}: {listed}; {sum(sizes.values()) / 1e6:.2f} MB in all")


def quick(cfg) -> None:
    from oscar.demos.pipeline import run_quick
    from oscar.files import check_dir_path

    check_dir_path(cfg.out, "--out")
    if cfg.out.is_dir() and any(cfg.out.iterdir()):
        raise UserError(f"--out {cfg.out} exists and is not empty: remove it or pass another --out")
    _check_numbers(cfg, QUICK_RANGES)
    if cfg.models.exists() and not cfg.models.is_dir():
        raise UserError(f"--models {cfg.models} is not a folder")
    if cfg.backend is not None or cfg.device is not None:
        from oscar.sim.registry import backend_device

        backend_device(cfg.backend or "cpu", cfg.device)  # a bad name stops here, one line
    run_quick(cfg)


def demo(cfg: HoldPoseDemoConfig) -> None:
    """The simulator demos: the Panda holds its pose under gravity compensation while its joints
    are kicked (`hold_pose.mp4`), then a scripted OSC expert traces a circle and the cursive
    stroke (`trace_circle.mp4`, `trace_cursive.mp4`); tables on the terminal, videos in
    `--out` (outputs/demo)."""
    from oscar.files import check_dir_path

    check_dir_path(cfg.out, "--out")
    _check_numbers(cfg, DEMO_RANGES)
    run_hold_pose(cfg)
    run_trace_demo(TraceDemoConfig(out=cfg.out, video=cfg.video, seed=cfg.seed))


def experiment(args: ExperimentArgs) -> None:
    """Experiment grids (`oscar.experiments.command`)."""
    from oscar.experiments.command import experiment as run_experiment
    from oscar.files import check_dir_path, check_file_path

    if args.out is not None:  # summary writes a markdown file, run a grid directory
        (check_file_path if args.action == "summary" else check_dir_path)(args.out, "--out")
    run_experiment(args)


def _or(value: Any, default: Any) -> Any:
    """`value`, or `default` where it is None (an option not given)."""
    return default if value is None else value


def _check_numbers(args: Any, ranges: dict[str, Valid]) -> None:
    """A UserError for the first of `args`' fields out of its range (`oscar.ranges.check`)."""
    for name, valid in ranges.items():
        value = getattr(args, name)
        if value is not None:
            check(name, value, valid, "--" + name.replace("_", "-"))


def _checked_options(args: Any) -> list[Given]:
    """The options a training command gives, each checked against its field's range
    (`oscar.rl.config.check_value`), with the run directory and the recipe: before any work."""
    from oscar.files import check_dir_path
    from oscar.rl.config import check_value

    if args.resume and args.run_dir is None and not isinstance(args, FinetuneArgs):
        raise UserError("--resume continues the run in --run-dir: give it (--run-dir RUN)")
    options = given(args)
    names = spellings(type(args))
    for option in options:
        check_value(option.option.path, option.value, names[option.option.path])
    if args.run_dir is not None:
        check_dir_path(args.run_dir, "--run-dir")
    if getattr(args, "recipe", None) is not None:
        from oscar.rl.recipes import get_recipe

        get_recipe(args.recipe)  # an unknown name stops here, naming the valid ones
    return options


def _check_distribution(task: str, distribution: str | None, what: str) -> None:
    """A UserError unless `distribution` (given) is one of the task's."""
    from oscar.tasks import distributions

    valid = distributions(task)
    if distribution is not None and distribution not in valid:
        raise UserError(f"--distribution {distribution!r} is not {what}; valid: {list(valid)}")


def _configured(cfg: TrainConfig, args: Any, options: list[Given]) -> TrainConfig:
    """The preset's config with the recipe and the options the command line gives."""
    if args.recipe is not None:
        from oscar.rl.recipes import apply_recipe, get_recipe

        cfg = apply_recipe(cfg, get_recipe(args.recipe))
    return apply(cfg, changes(options))


def _checked_config(cfg: TrainConfig, command: type) -> TrainConfig:
    """`cfg`, checked before any work: every field in its range (`oscar.rl.config.
    check_ranges`, naming the command's option of a field), the backend and the device."""
    from oscar.rl.config import check_ranges
    from oscar.sim.registry import backend_device

    check_ranges(cfg, spellings(command))
    backend_device(cfg.backend, cfg.device)  # a bad name is a UserError naming the valid ones
    return cfg


def _resume_settings(options: list[Given]) -> tuple[dict[str, tuple[str, Any]], dict[str, Any]]:
    """`resume_run`'s `expect` and `override` of the given options: the fields that define the
    run (which must be the run's) and those a continuation may change (`RESUME_OVERRIDES`)."""
    expect, override = {}, {}
    for option in options:
        path = option.option.path
        if path in RESUME_OVERRIDES:
            override[path] = option.value
        elif path not in ("iterations", "run_dir"):  # the new total, the run itself
            expect[path] = (option.spelling, option.value)
    return expect, override


def _resume(args: Any, phases: tuple[str, ...], options: list[Given]) -> None:
    """Continue the run in --run-dir (`oscar.rl.runner.resume_run`), refusing options that
    differ from the run's (a recipe's settings among them, each option in place of the recipe's
    value of its field)."""
    from oscar.rl.runner import resume_run

    expect: dict[str, tuple[str, Any]] = {}
    if args.recipe is not None:
        from oscar.rl.recipes import get_recipe

        recipe, how = get_recipe(args.recipe), f"--recipe {args.recipe}"
        expect["num_envs"] = (how, recipe.num_envs)
        for f in dataclasses.fields(PPOOptions):
            expect[f"ppo.{f.name}"] = (how, getattr(recipe.ppo, f.name))
    given_expect, override = _resume_settings(options)
    resume_run(
        args.run_dir,
        args.iterations,
        phases=phases,
        expect={**expect, **given_expect},
        override=override,
    )


COMMANDS = {  # name: (options, job)
    "pretrain": (PretrainArgs, pretrain),
    "train": (TrainArgs, train_cmd),
    "finetune": (FinetuneArgs, finetune),
    "eval": (EvalArgs, evaluate_cmd),
    "release": (ReleaseArgs, release),
    "demo": (HoldPoseDemoConfig, demo),
    "quick": (QuickConfig, quick),
    "experiment": (ExperimentArgs, experiment),
}


def main(argv: list[str] | None = None) -> None:
    """Parse the command line and run the job. A `UserError` prints one line and exits 2, a
    Ctrl-C one line and exits 130 (OSCAR_DEBUG=1 shows their tracebacks); any other error shows
    its traceback."""
    args = tyro.extras.subcommand_cli_from_dict({k: v[0] for k, v in COMMANDS.items()}, args=argv)
    job = next(v[1] for v in COMMANDS.values() if isinstance(args, v[0]))
    from oscar.rl.progress import set_verbose

    set_verbose(getattr(args, "verbose", False))
    try:
        job(args)
    except UserError as err:
        if os.environ.get("OSCAR_DEBUG"):
            raise
        print(f"oscar: error: {_one_line(err)}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt as err:
        if os.environ.get("OSCAR_DEBUG"):
            raise
        print(f"\noscar: {_one_line(err) or 'interrupted'}", file=sys.stderr)
        raise SystemExit(130) from None


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).splitlines())


if __name__ == "__main__":
    main()
