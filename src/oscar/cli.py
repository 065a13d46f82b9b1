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

`oscar train|pretrain --recipe NAME` takes a named recipe's env count and PPO settings in
place of the preset's (`oscar.rl.recipes`: quick, playground), and every PPO setting is an
option of its own, `--ppo.learning-rate 5e-4 --ppo.num-steps-per-env 16 ...` (the fields of
`oscar.rl.config.PPOConfig`), replacing the recipe's or the preset's; each is checked against
its valid range (`oscar.rl.recipes.PPO_VALID`) before any work starts.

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
from oscar.options import optional_options
from oscar.rl.config import PPOConfig

PPOOptions = optional_options(PPOConfig, "PPOOptions", exclude=("save_interval",),
                              hint="(default: the recipe's, else the preset's)")  # fmt: skip
"""`--ppo.<field>`: the `PPOConfig` fields a command line gives (`--save-interval` is its
checkpoint interval)."""


@dataclass
class RunArgs:
    """Options every training run shares."""

    preset: Literal["quick", "paper"] = "quick"
    """quick: small sizes for a CPU; paper: 2048 envs and the original's iterations (a GPU)."""
    iterations: int | None = None
    """Total PPO iterations (the preset's if not given; with --resume the run's own total, and
    a given one becomes the run's new total)."""
    num_envs: int | None = None
    """Parallel envs (the preset's if not given)."""
    seed: int | None = None
    """Seed (1 if not given)."""
    run_dir: str | None = None
    """Run directory (a new one under runs/ if not given)."""
    resume: bool = False
    """Continue the run in --run-dir where it stopped: from its newest intact checkpoint (from
    its beginning if it has none), up to its own total unless --iterations is given. Options
    that define the run (task, controller, seed, envs, model) must be left out or be the
    run's."""
    torch_threads: int | None = None
    """Torch threads for the updates (1 if not given; 0: all cores; 1 keeps torch's OpenMP
    workers from spin-waiting beside the simulator's threads, docs/results/notes.md)."""
    save_interval: int | None = None
    """Iterations between checkpoints (the preset's if not given: 50); the last iteration is
    always saved, and so is the one a Ctrl-C comes in."""
    backend: str | None = None
    """Simulator backend: cpu (threaded C MuJoCo) or warp (MuJoCo Warp, for GPUs: the gpu
    extra). The preset's if not given (quick: cpu; paper: warp where CUDA is available)."""
    device: str | None = None
    """Device of the run: cpu, cuda or cuda:<index> (the backend's default if not given: cpu
    on the cpu backend; on warp the GPU where there is one, else Warp's CPU device)."""
    verbose: bool = False
    """Print what rsl_rl prints (model dumps, observation sets, git-diff banner, its block per
    iteration instead of the one line: `oscar.rl.progress`)."""
    logger: Literal["tensorboard", "wandb", "none"] | None = None
    """Where the run's scalars go besides metrics.json: TensorBoard event files, Weights &
    Biases (the wandb extra; WANDB_MODE=offline keeps it on the disk) or none (`oscar.rl.loggers`).
    tensorboard if not given; with --resume the run's own unless given."""
    recipe: str | None = None
    """A named recipe's env count and PPO settings in place of the preset's (`oscar.rl.recipes`:
    quick, playground); --num-envs and --ppo.* replace the recipe's. The preset's iterations
    stay: at a shorter rollout the same iterations are fewer env steps."""
    ppo: PPOOptions = field(default_factory=PPOOptions)
    """PPO settings (`oscar.rl.config.PPOConfig`), each replacing the recipe's or the preset's.
    With --resume each must be the run's (as must --recipe's): a resumed run keeps the PPO it
    started with, its learning rate restored from the checkpoint's optimizer."""


@dataclass
class PretrainArgs(RunArgs):
    """Task-agnostic pretraining: the DeLaN base trained from scratch beside a policy that
    follows random straight segments (the bare arm, fixed dynamics)."""

    distribution: str | None = None
    """The pretraining motion (`oscar.tasks.pretrain`): train (the original's segments) or
    workspace (segments reaching all three tasks' states); the preset's if not given (quick:
    workspace, paper: train)."""


@dataclass
class TrainArgs(RunArgs):
    """Train a policy on a task with a controller; oscar starts from a pretrained base."""

    task: str | None = None
    """Task: pretrain, trace, push, pour (trace if not given)."""
    controller: str | None = None
    """joint_position, joint_velocity, joint_torque, ik, osc_fixed, osc, oscar (osc if not
    given)."""
    pretrained: str | None = None
    """oscar: the `oscar pretrain` run whose base model to load and freeze (none: the base
    trains from scratch, the "no pretraining" ablation)."""
    residual: Literal["multiplicative", "additive", "none"] = "multiplicative"
    """oscar: residual form (additive and none are ablations)."""
    extrinsics: bool = True
    """oscar: condition the residual on the history's latent extrinsics (--no-extrinsics)."""
    freeze_base: bool = True
    """oscar: keep the pretrained base frozen (--no-freeze-base finetunes it; with
    --residual none this is the base-only ablation)."""
    normalize_dynamics: bool | None = None
    """oscar: per-joint normalized dynamics losses (the preset's if not given: quick True,
    paper False, the original's unnormalized losses)."""
    dynamics_samples: int | None = None
    """oscar: train each dynamics step on a random subset of at most this many samples of the
    PPO minibatch; 0 for all of it (the preset's if not given: quick 512, paper all)."""
    baseline_gravity: Literal["links", "exact"] | None = None
    """osc, osc_fixed, joint_torque: compensate the gravity of the arm's own links, the pitcher,
    weight and payload excluded (links: the paper's baselines, the default), or MuJoCo's exact
    gravity of the arm and all it carries (exact: a stronger baseline)."""


@dataclass
class FinetuneArgs:
    """Continue a trained run under a shifted distribution with few envs (the original's
    finetune PPO: horizon 1024, minibatches of 512, fresh optimizers)."""

    run: tyro.conf.Positional[str]
    """The trained run's directory."""
    distribution: str | None = None
    """The distribution to finetune on (finetune if not given)."""
    num_envs: int | None = None
    """Parallel envs (4 if not given, the original's)."""
    iterations: int | None = None
    """Finetune iterations, each 1024 steps per env (20 if not given; with --resume the
    run's own total)."""
    run_dir: str | None = None
    """Where the finetune run writes (default: <run>/finetune_<distribution>)."""
    resume: bool = False
    """Continue the finetune run in --run-dir (default: <run>/finetune_<distribution>) where it
    stopped, up to its own total unless --iterations is given."""
    save_interval: int | None = None
    """Iterations between checkpoints (the trained run's if not given); the last iteration is
    always saved."""
    backend: str | None = None
    """Simulator backend: cpu or warp (the trained run's if not given)."""
    device: str | None = None
    """Device: cpu, cuda or cuda:<index> (the trained run's if not given)."""
    verbose: bool = False
    """Print what rsl_rl prints (model dumps, observation sets, git-diff banner, its block per
    iteration instead of the one line)."""
    logger: Literal["tensorboard", "wandb", "none"] | None = None
    """Where the run's scalars go besides metrics.json: tensorboard, wandb or none (the trained
    run's if not given; with --resume the finetune run's own unless given)."""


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


def pretrain(args: PretrainArgs) -> None:
    from oscar.rl.phases import PRETRAIN_TASK, run_config
    from oscar.rl.runner import train

    _check_run_args(args)
    if args.resume:
        _resume(args, ("pretrain",), {})
        return
    from oscar.tasks import distributions

    valid = distributions(PRETRAIN_TASK)
    if args.distribution is not None and args.distribution not in valid:
        raise UserError(f"--distribution {args.distribution!r} is not a pretraining "
                        f"distribution; valid: {list(valid)}")  # fmt: skip
    given = {} if args.distribution is None else {"distribution": args.distribution}
    cfg = run_config(args.preset, PRETRAIN_TASK, seed=_or(args.seed, 1),
                     torch_threads=_or(args.torch_threads, 1), **given)  # fmt: skip
    cfg = _sized(_tuned(cfg, args), args)
    cfg = _placed(cfg, args.backend, args.device)
    train(cfg)


def train_cmd(args: TrainArgs) -> None:
    from oscar.controllers import controller_names
    from oscar.rl.phases import run_config
    from oscar.rl.runner import train
    from oscar.tasks import task_names

    _check_run_args(args)
    task, controller = _or(args.task, "trace"), _or(args.controller, "osc")
    if task not in task_names():
        raise UserError(f"unknown task {task!r}; valid: {task_names()}")
    if controller not in controller_names():
        raise UserError(f"unknown controller {controller!r}; valid: {controller_names()}")
    if args.pretrained is not None and controller != "oscar" and not args.resume:
        raise UserError("--pretrained only applies to --controller oscar")
    if args.dynamics_samples is not None and args.dynamics_samples < 0:
        raise UserError(f"--dynamics-samples must be >= 0 (0: all), got {args.dynamics_samples}")
    if args.resume:
        _resume(args, ("train", "finetune"), _given_train_options(args))
        return
    cfg = run_config(args.preset, task, controller=controller, seed=_or(args.seed, 1),
                     pretrained=args.pretrained, torch_threads=_or(args.torch_threads, 1))  # fmt: skip
    cfg.dynamics = dataclasses.replace(
        cfg.dynamics,
        residual=args.residual,
        extrinsics=args.extrinsics and args.residual != "none",
        freeze_base=args.freeze_base,
    )
    if args.normalize_dynamics is not None:
        cfg.dynamics.normalize_joints = args.normalize_dynamics
    if args.dynamics_samples is not None:
        cfg.dynamics.max_samples = args.dynamics_samples or None
    if args.baseline_gravity is not None:
        cfg.baseline_gravity = args.baseline_gravity
    cfg = _sized(_tuned(cfg, args), args)
    cfg = _placed(cfg, args.backend, args.device)
    train(cfg)


def finetune(args: FinetuneArgs) -> None:
    from oscar.rl.phases import finetune_config
    from oscar.rl.runner import resume_run, train
    from oscar.rl.runs import load_config
    from oscar.tasks import distributions

    _check_run_args(args)
    distribution = _or(args.distribution, "finetune")
    run_dir = args.run_dir or os.path.join(args.run, f"finetune_{distribution}")
    if args.resume:
        given = {"init_from": (args.run, args.run), "num_envs": _given("--num-envs", args.num_envs),
                 "distribution": _given("--distribution", args.distribution)}  # fmt: skip
        resume_run(run_dir, args.iterations, phases=("finetune",),
                   expect={k: v for k, v in given.items() if v is not None},
                   override=_overrides(args))  # fmt: skip
        return
    task = load_config(args.run).task
    if distribution not in distributions(task):
        raise UserError(f"unknown distribution {distribution!r} of task {task!r}; valid: "
                        f"{list(distributions(task))}")  # fmt: skip
    cfg = finetune_config(args.run, distribution, _or(args.num_envs, 4), _or(args.iterations, 20),
                          run_dir)  # fmt: skip
    if args.save_interval is not None:
        cfg.ppo.save_interval = args.save_interval
    if args.logger is not None:
        cfg.logger = args.logger
    train(_placed(cfg, args.backend, args.device))


def evaluate_cmd(args: EvalArgs) -> None:
    from oscar.files import check_file_path, read_json
    from oscar.rl.evaluate import EVAL_FILE, PER_EPISODE, evaluate
    from oscar.rl.runs import load_config

    _at_least(("--episodes", args.episodes, 1), ("--num-envs", args.num_envs, 1),
              ("--seed", args.seed, 0))  # fmt: skip
    load_config(args.run)  # a run directory with a config that loads
    results = args.eval_file or os.path.join(args.run, EVAL_FILE)
    if os.path.exists(results):
        read_json(results)  # parses, so the results can be added
    elif args.eval_file is not None:
        check_file_path(args.eval_file, "--eval-file")
    if args.video is not None:
        check_file_path(args.video, "--video")

    summary = evaluate(args.run, args.distribution, args.episodes, args.num_envs, args.video,
                       backend=args.backend, device=args.device, eval_file=args.eval_file,
                       seed=args.seed)  # fmt: skip
    print(json.dumps({k: v for k, v in summary.items() if k != PER_EPISODE}, indent=2))


def release(args: ReleaseArgs) -> None:
    from oscar.rl.release import release_run
    from oscar.rl.runs import RELEASED_MODEL

    out = release_run(args.run, args.out, args.command)
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    listed = ", ".join(f"{name} ({size / 1e6:.2f} MB)" if name == RELEASED_MODEL else name
                       for name, size in sizes.items())  # fmt: skip
    print(f"released {args.run} to {out}: {listed}; {sum(sizes.values()) / 1e6:.2f} MB in all")


def quick(cfg) -> None:
    from oscar.demos.pipeline import run_quick
    from oscar.files import check_dir_path

    check_dir_path(cfg.out, "--out")
    if cfg.out.is_dir() and any(cfg.out.iterdir()):
        raise UserError(f"--out {cfg.out} exists and is not empty: remove it or pass another --out")
    _at_least(("--num-envs", cfg.num_envs, 1), ("--pretrain-iterations", cfg.pretrain_iterations, 1),
              ("--train-iterations", cfg.train_iterations, 1),
              ("--eval-episodes", cfg.eval_episodes, 1), ("--seed", cfg.seed, 0),
              ("--released-episodes", cfg.released_episodes, 1),
              ("--video-frame-every", cfg.video_frame_every, 1),
              ("--progress-every", cfg.progress_every, 1))  # fmt: skip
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
    _at_least(("--num-envs", cfg.num_envs, 1), ("--seed", cfg.seed, 0))
    if not cfg.seconds > 0:
        raise UserError(f"--seconds must be > 0, got {cfg.seconds}")
    run_hold_pose(cfg)
    run_trace_demo(TraceDemoConfig(out=cfg.out, video=cfg.video, seed=cfg.seed))


def experiment(args: ExperimentArgs) -> None:
    """Experiment grids (`oscar.experiments.command`)."""
    from oscar.experiments.command import experiment as run_experiment
    from oscar.files import check_dir_path, check_file_path

    if args.out is not None:  # summary writes a markdown file, run a grid directory
        (check_file_path if args.action == "summary" else check_dir_path)(args.out, "--out")
    run_experiment(args)


def _tuned(cfg, args: RunArgs):
    """The preset's config with the recipe and the PPO settings the command line gives."""
    from oscar.options import given_values
    from oscar.rl.recipes import apply_recipe, get_recipe

    if args.recipe is not None:
        cfg = apply_recipe(cfg, get_recipe(args.recipe))
    return dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, **given_values(args.ppo)))


def _sized(cfg, args: RunArgs):
    """The preset's config with the sizes (and the logger) the command line gives."""
    changes = {
        k: getattr(args, k)
        for k in ("iterations", "num_envs", "run_dir", "logger")
        if getattr(args, k) is not None
    }
    cfg = dataclasses.replace(cfg, **changes)
    if args.save_interval is not None:
        cfg.ppo = dataclasses.replace(cfg.ppo, save_interval=args.save_interval)
    return cfg


def _or(value: Any, default: Any) -> Any:
    """`value`, or `default` where it is None (an option not given)."""
    return default if value is None else value


def _at_least(*checks: tuple[str, Any, int]) -> None:
    """A UserError for the first (option, value, least) whose value is below its least."""
    for option, value, least in checks:
        if value is not None and value < least:
            raise UserError(f"{option} must be at least {least}, got {value}")


def _check_run_args(args: RunArgs | FinetuneArgs) -> None:
    """The sizes and the run directory of a training command, before any work."""
    from oscar.files import check_dir_path

    _at_least(("--num-envs", args.num_envs, 1), ("--iterations", args.iterations, 1),
              ("--save-interval", args.save_interval, 1),
              ("--seed", getattr(args, "seed", None), 0))  # fmt: skip
    threads = getattr(args, "torch_threads", None)
    if threads is not None and threads < 0:
        raise UserError(f"--torch-threads must be >= 0 (0: all cores), got {threads}")
    if args.run_dir is not None:
        check_dir_path(args.run_dir, "--run-dir")
    if args.resume and args.run_dir is None and not isinstance(args, FinetuneArgs):
        raise UserError("--resume continues the run in --run-dir: give it (--run-dir RUN)")
    if isinstance(args, RunArgs):
        from oscar.options import given_values
        from oscar.rl.recipes import check_ppo_value, get_recipe

        if args.recipe is not None:
            get_recipe(args.recipe)  # an unknown name stops here, naming the valid ones
        for name, value in given_values(args.ppo).items():
            check_ppo_value(name, value)


def _given(option: str, value: Any) -> tuple[str, Any] | None:
    """How an option was given on the command line, and its value (None if not given)."""
    return None if value is None else (f"{option} {value}", value)


def _overrides(args: RunArgs | FinetuneArgs) -> dict[str, Any]:
    """The settings a resumed run takes from the command line: those that do not define it."""
    given = {"torch_threads": getattr(args, "torch_threads", None),
             "ppo.save_interval": args.save_interval, "backend": args.backend,
             "device": args.device, "logger": args.logger}  # fmt: skip
    return {k: v for k, v in given.items() if v is not None}


def _resume(args: RunArgs, phases: tuple[str, ...], given: dict[str, tuple[str, Any]]) -> None:
    """Continue the run in --run-dir (`oscar.rl.runner.resume_run`), refusing options that
    differ from the run's."""
    from oscar.rl.runner import resume_run

    options = {"seed": _given("--seed", args.seed), "num_envs": _given("--num-envs", args.num_envs)}
    given = {**options, **given}
    # a given option in place of the recipe's value of its field
    expect = {**_given_ppo_options(args), **{k: v for k, v in given.items() if v is not None}}
    assert args.run_dir is not None
    resume_run(args.run_dir, args.iterations, phases=phases, expect=expect,
               override=_overrides(args))  # fmt: skip


def _given_ppo_options(args: RunArgs) -> dict[str, tuple[str, Any]]:
    """The recipe's settings and the --ppo.* options the command line gives, as `resume_run`'s
    `expect` (each option in place of the recipe's value of its field)."""
    from oscar.options import given_values
    from oscar.rl.recipes import get_recipe, option_name

    given: dict[str, tuple[str, Any]] = {}
    if args.recipe is not None:
        recipe, how = get_recipe(args.recipe), f"--recipe {args.recipe}"
        given["num_envs"] = (how, recipe.num_envs)
        for f in dataclasses.fields(PPOOptions):
            given[f"ppo.{f.name}"] = (how, getattr(recipe.ppo, f.name))
    for name, value in given_values(args.ppo).items():
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        given[f"ppo.{name}"] = (f"{option_name(name)} {shown}", value)
    return given


def _given_train_options(args: TrainArgs) -> dict[str, tuple[str, Any]]:
    """The run-defining options of `oscar train` that the command line gives (those at their
    defaults are taken as not given), as `resume_run`'s `expect`."""
    given = {
        "task": _given("--task", args.task),
        "controller": _given("--controller", args.controller),
        "pretrained": _given("--pretrained", args.pretrained),
        "dynamics.normalize_joints": _given("--normalize-dynamics", args.normalize_dynamics),
        "baseline_gravity": _given("--baseline-gravity", args.baseline_gravity),
    }
    if args.dynamics_samples is not None:
        given["dynamics.max_samples"] = (f"--dynamics-samples {args.dynamics_samples}",
                                         args.dynamics_samples or None)  # fmt: skip
    if args.residual != "multiplicative":
        given["dynamics.residual"] = _given("--residual", args.residual)
    if not args.extrinsics and args.residual != "none":
        given["dynamics.extrinsics"] = ("--no-extrinsics", False)
    if not args.freeze_base:
        given["dynamics.freeze_base"] = ("--no-freeze-base", False)
    return {k: v for k, v in given.items() if v is not None}


def _placed(cfg, backend: str | None, device: str | None):
    """The config with the backend and device the command line gives (the config's where not
    given), checked before any work: a bad name is a UserError that names the valid ones."""
    from oscar.sim.registry import backend_device

    changes = {k: v for k, v in (("backend", backend), ("device", device)) if v is not None}
    cfg = dataclasses.replace(cfg, **changes)
    backend_device(cfg.backend, cfg.device)
    return cfg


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
