"""What a cell runs: one command of the `oscar` CLI (`pretrain`, `train`, `finetune`, `eval`) or
the model-accuracy measurement (`oscar.experiments.accuracy`), built from the cell and the spec.

The grid knows nothing of training internals: it passes the command line and reads the small
files the command leaves (`oscar.experiments.scheduler.collect`). `oscar.experiments.scheduler.
kinds` says which builder makes the command of each kind of cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from oscar.experiments.scheduler.cells import Cell
from oscar.experiments.scheduler.griddir import GridDir
from oscar.experiments.specs import ExperimentSpec

CLI_ENTRY, ACCURACY_ENTRY = "oscar.cli:main", "oscar.experiments.accuracy:main"


@dataclass(frozen=True)
class Command:
    """How a cell's process is started."""

    entry: str
    """`module:function` called with the argument list (`oscar.cli:main` for the CLI)."""
    argv: tuple[str, ...]
    """Its arguments."""
    locks: tuple[str, ...] = ()
    """Files the process holds an exclusive lock on while it runs (two evals of one run
    rewrite the same eval.json)."""

    def shell(self) -> str:
        """The command as a user would type it."""
        head = "oscar" if self.entry == CLI_ENTRY else f"python -m {self.entry.split(':')[0]}"
        return " ".join([head, *self.argv])


@dataclass(frozen=True)
class CommandInput:
    """What a cell's command is built from."""

    cell: Cell
    spec: ExperimentSpec
    grid: GridDir
    threads: int
    """Torch threads of the process (its cores)."""
    resume: bool
    """Continue the cell's run from its last checkpoint."""
    placement: tuple[str, ...] = ()
    """The `--backend` / `--device` options of the pretrain and train runs (the other cells run
    where their run's config says)."""

    @property
    def run(self) -> str:
        """The cell's run directory (absolute)."""
        return str(self.grid.run_dir(self.cell))

    def common(self) -> list[str]:
        """The options every pretrain and train command takes."""
        return [
            "--preset",
            self.spec.preset,
            "--seed",
            str(self.cell.seed),
            "--run-dir",
            self.run,
            "--torch-threads",
            str(self.threads),
            *self.placement,
        ]

    def resumed(self) -> list[str]:
        return ["--resume"] if self.resume else []


def pretrain_command(c: CommandInput) -> Command:
    size = c.spec.pretrain
    assert size is not None
    dist = c.spec.pretrain_distribution
    distribution = ["--distribution", dist] if dist is not None else []
    return Command(
        CLI_ENTRY,
        (
            "pretrain",
            *c.common(),
            "--num-envs",
            str(size.num_envs),
            "--iterations",
            str(size.iterations),
            *distribution,
            *c.resumed(),
        ),
    )


def train_command(c: CommandInput) -> Command:
    cell = c.cell
    assert cell.task is not None and cell.variant is not None
    v = c.spec.variants()[cell.variant]
    size = c.spec.train[cell.task]
    args = [
        "train",
        "--task",
        cell.task,
        "--controller",
        v.controller,
        *c.common(),
        "--num-envs",
        str(size.num_envs),
        "--iterations",
        str(size.iterations),
        *v.train_args(),
    ]
    gravity = c.spec.gravity(cell.variant)
    if gravity is not None:
        args += ["--baseline-gravity", gravity]
    if c.spec.recipe is not None:
        args += ["--recipe", c.spec.recipe]
    if v.pretrained:
        args += ["--pretrained", str(c.grid.root / f"runs/pretrain/s{cell.seed}")]
    return Command(CLI_ENTRY, (*args, *c.resumed()))


def finetune_command(c: CommandInput) -> Command:
    ft = c.spec.finetune
    assert ft is not None
    if c.resume:  # a finetune run continues like any run
        return Command(
            CLI_ENTRY,
            (
                "train",
                "--resume",
                "--run-dir",
                c.run,
                "--iterations",
                str(ft.iterations),
                "--torch-threads",
                str(c.threads),
            ),
        )
    source = str(c.grid.root / c.cell.run.rsplit("/", 1)[0] / "train")
    return Command(
        CLI_ENTRY,
        (
            "finetune",
            source,
            "--distribution",
            ft.distribution,
            "--num-envs",
            str(ft.num_envs),
            "--iterations",
            str(ft.iterations),
            "--run-dir",
            c.run,
        ),
    )


def eval_command(c: CommandInput) -> Command:
    ft = c.spec.finetune
    if c.cell.id.endswith("/finetune-eval") and ft is not None:
        episodes, envs = ft.episodes, ft.num_envs
    else:
        episodes, envs = c.spec.eval.episodes, c.spec.eval.num_envs
    return Command(
        CLI_ENTRY,
        (
            "eval",
            c.run,
            "--distribution",
            str(c.cell.distribution),
            "--episodes",
            str(episodes),
            "--num-envs",
            str(envs),
        ),
        locks=(str(Path(c.run) / ".eval.lock"),),
    )


def accuracy_command(c: CommandInput) -> Command:
    acc = c.spec.accuracy
    assert acc is not None
    out = str(c.grid.cell_dir(c.cell) / "accuracy.json")
    return Command(
        ACCURACY_ENTRY,
        (
            c.run,
            "--distribution",
            str(c.cell.distribution),
            "--steps",
            str(acc.steps),
            "--num-envs",
            str(acc.num_envs),
            "--out",
            out,
        ),
    )
