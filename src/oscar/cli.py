"""The `oscar` command line: one subcommand per job of the paper's procedure (tyro).

oscar pretrain [--preset quick]                         task-agnostic DeLaN pretraining
oscar train --task trace --controller oscar --pretrained RUN
oscar finetune RUN --distribution finetune --num-envs 4
oscar eval RUN --distribution zero_shot --episodes 40 [--video out.mp4]
oscar demo                                              simulator and tracing demos
oscar experiment list|run|status|report                 grids of the above (oscar.experiments)
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from typing import Literal

import tyro

from oscar.demos.hold_pose import HoldPoseDemoConfig, run_hold_pose
from oscar.demos.trace import TraceDemoConfig, run_trace_demo
from oscar.experiments.command import ExperimentArgs
from oscar.experiments.quick import QuickConfig


@dataclass
class RunArgs:
    """Options every training run shares."""

    preset: Literal["quick", "paper"] = "quick"
    """quick: small sizes for a CPU; paper: 2048 envs and the original's iterations (a GPU)."""
    iterations: int | None = None
    """Total PPO iterations (the preset's if not given)."""
    num_envs: int | None = None
    """Parallel envs (the preset's if not given)."""
    seed: int = 1
    """Seed."""
    run_dir: str | None = None
    """Run directory (a new one under runs/ if not given)."""
    resume: bool = False
    """Continue the run in --run-dir where it stopped."""
    torch_threads: int = 1
    """Torch threads for the updates (0: all cores; 1 keeps torch's OpenMP workers from
    spin-waiting beside the simulator's threads, docs/results/notes.md)."""


@dataclass
class PretrainArgs(RunArgs):
    """Task-agnostic pretraining: the DeLaN base trained from scratch beside a policy that
    follows random straight segments (the bare arm, fixed dynamics)."""


@dataclass
class TrainArgs(RunArgs):
    """Train a policy on a task with a controller; oscar starts from a pretrained base."""

    task: str = "trace"
    """Task: pretrain, trace, push, pour."""
    controller: str = "osc"
    """joint_position, joint_velocity, joint_torque, ik, osc_fixed, osc, oscar."""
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


@dataclass
class FinetuneArgs:
    """Continue a trained run under a shifted distribution with few envs (the original's
    finetune PPO: horizon 1024, minibatches of 512, fresh optimizers)."""

    run: tyro.conf.Positional[str]
    """The trained run's directory."""
    distribution: str = "finetune"
    """The distribution to finetune on."""
    num_envs: int = 4
    """Parallel envs (the original: 4)."""
    iterations: int = 20
    """Finetune iterations (each 1024 steps per env)."""
    run_dir: str | None = None
    """Where the finetune run writes (default: <run>/finetune_<distribution>)."""


@dataclass
class EvalArgs:
    """Evaluate a run's deterministic policy; writes <run>/eval.json."""

    run: tyro.conf.Positional[str]
    """The run directory."""
    distribution: str = "train"
    """Distribution to evaluate on (train, zero_shot, finetune)."""
    episodes: int = 40
    """Episodes in total."""
    num_envs: int = 4
    """Parallel envs."""
    video: str | None = None
    """Write a video of env 0's first episode to this mp4 path."""


def pretrain(args: PretrainArgs) -> None:
    from oscar.rl.phases import PRETRAIN_TASK, run_config
    from oscar.rl.runner import train

    cfg = run_config(args.preset, PRETRAIN_TASK, seed=args.seed, torch_threads=args.torch_threads)
    cfg = _sized(cfg, args)
    train(cfg, resume=args.resume)


def train_cmd(args: TrainArgs) -> None:
    from oscar.controllers import controller_names
    from oscar.rl.phases import run_config
    from oscar.rl.runner import train
    from oscar.rl.runs import RunError
    from oscar.tasks import task_names

    if args.task not in task_names():
        raise RunError(f"unknown task {args.task!r}; valid: {task_names()}")
    if args.controller not in controller_names():
        raise RunError(f"unknown controller {args.controller!r}; valid: {controller_names()}")
    if args.pretrained is not None and args.controller != "oscar":
        raise RunError("--pretrained only applies to --controller oscar")
    cfg = run_config(args.preset, args.task, controller=args.controller, seed=args.seed,
                     pretrained=args.pretrained, torch_threads=args.torch_threads)  # fmt: skip
    cfg.dynamics = dataclasses.replace(
        cfg.dynamics,
        residual=args.residual,
        extrinsics=args.extrinsics and args.residual != "none",
        freeze_base=args.freeze_base,
    )
    if args.normalize_dynamics is not None:
        cfg.dynamics.normalize_joints = args.normalize_dynamics
    if args.dynamics_samples is not None:
        if args.dynamics_samples < 0:
            raise RunError(f"--dynamics-samples must be >= 0 (0: all), got {args.dynamics_samples}")
        cfg.dynamics.max_samples = args.dynamics_samples or None
    cfg = _sized(cfg, args)
    train(cfg, resume=args.resume)


def finetune(args: FinetuneArgs) -> None:
    from oscar.rl.phases import finetune_config
    from oscar.rl.runner import train

    train(finetune_config(args.run, args.distribution, args.num_envs, args.iterations,
                          args.run_dir))  # fmt: skip


def evaluate_cmd(args: EvalArgs) -> None:
    from oscar.rl.evaluate import evaluate

    summary = evaluate(args.run, args.distribution, args.episodes, args.num_envs, args.video)
    print(json.dumps(summary, indent=2))


def quick(cfg) -> None:
    from oscar.experiments.quick import run_quick

    run_quick(cfg)


def demo(cfg: HoldPoseDemoConfig) -> None:
    """The simulator demos: the Panda holds its pose under gravity compensation while its joints
    are kicked (`hold_pose.mp4`), then a scripted OSC expert traces a circle and the cursive
    stroke (`trace_circle.mp4`, `trace_cursive.mp4`); tables on the terminal, videos in
    `--out` (outputs/demo)."""
    run_hold_pose(cfg)
    run_trace_demo(TraceDemoConfig(out=cfg.out, video=cfg.video, seed=cfg.seed))


def experiment(args: ExperimentArgs) -> None:
    """Experiment grids (`oscar.experiments.command`)."""
    from oscar.experiments.command import experiment as run_experiment

    run_experiment(args)


def _sized(cfg, args: RunArgs):
    """The preset's config with the sizes the command line gives."""
    changes = {
        k: getattr(args, k)
        for k in ("iterations", "num_envs", "run_dir")
        if getattr(args, k) is not None
    }
    return dataclasses.replace(cfg, **changes)


COMMANDS = {  # name: (options, job)
    "pretrain": (PretrainArgs, pretrain),
    "train": (TrainArgs, train_cmd),
    "finetune": (FinetuneArgs, finetune),
    "eval": (EvalArgs, evaluate_cmd),
    "demo": (HoldPoseDemoConfig, demo),
    "quick": (QuickConfig, quick),
    "experiment": (ExperimentArgs, experiment),
}


def main(argv: list[str] | None = None) -> None:
    """Parse the command line and run the job; user errors print one line and exit 2
    (OSCAR_DEBUG=1 shows the traceback)."""
    import os

    from oscar.rl.runs import RunError

    args = tyro.extras.subcommand_cli_from_dict({k: v[0] for k, v in COMMANDS.items()}, args=argv)
    job = next(v[1] for v in COMMANDS.values() if isinstance(args, v[0]))
    try:
        job(args)
    except (RunError, ValueError) as err:
        if os.environ.get("OSCAR_DEBUG"):
            raise
        print(f"oscar: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
