"""The paper's three training phases: what each builds, loads and freezes.

    phase     dynamics model (oscar)           starts from                        base
    pretrain  the base alone (variant "base")  random weights                     trained
    train     base + residual (+ extrinsics),  the base of the `pretrained` run   frozen if freeze_base
              by the run's switches            (random weights without one)       and a base was loaded
    finetune  the trained run's                the trained run's policy,          frozen if freeze_base
                                               normalizers and dynamics model
                                               (`init_from`); fresh optimizers
                                               and iteration count

Pretraining runs on the "pretrain" task (the bare arm on random straight segments), training on
a task's train distribution, finetuning on a trained run's task under a shifted distribution
with the original's finetune PPO (4 envs, horizon 1024). The baselines (every controller but
oscar) build no model; for them a phase only decides what the policy starts from.

A run's phase is `TrainConfig.phase`, the phase's name (so in config.json). The run's model
switches (`DynamicsTrainConfig.residual`, `extrinsics`, `freeze_base`) are those of the paper's
variant table, `oscar.dynamics.model.MODEL_VARIANTS`; the phase decides whether the base is
frozen. `build_dynamics` builds a run's model and learner, `Phase.start` loads what a fresh run
starts from, `run_config` and `finetune_config` make a new run's config.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, ClassVar, Protocol

import torch

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig
from oscar.dynamics.model import MODEL_VARIANTS, DynamicsModel, ModelVariant
from oscar.rl.config import TrainConfig, finetune_ppo, preset
from oscar.rl.runs import RunError, latest_checkpoint, load_checkpoint, load_config
from oscar.robot.panda import VELOCITY_LIMIT

PRETRAIN_TASK = "pretrain"
"""The task of the pretraining phase."""


class _Loads(Protocol):
    """What `Phase.start` needs of a runner (`oscar.rl.runner.OscarRunner`)."""

    def load(
        self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: Any = None
    ) -> Any: ...


class Phase:
    """One of the phases (the subclasses below). Stateless: `PHASES` holds one of each."""

    name: ClassVar[str]

    def check(self, cfg: TrainConfig) -> None:
        """Raise a RunError where `cfg` cannot be a run of this phase."""

    def model_variant(self, cfg: TrainConfig) -> ModelVariant:
        """The model a run of this phase trains."""
        d = cfg.dynamics
        return ModelVariant(d.residual, d.extrinsics, d.freeze_base)

    def load_model(self, cfg: TrainConfig, model: DynamicsModel) -> None:
        """Load the weights the run's model starts from (none: its random initialization)."""

    def start(self, runner: _Loads, cfg: TrainConfig) -> None:
        """Before a fresh run's first iteration: load what its policy starts from (none: a
        random policy). A resumed run restores its own checkpoint instead."""


class Pretrain(Phase):
    """Phase I: the DeLaN base from scratch, beside a policy on the pretraining task."""

    name = "pretrain"

    def check(self, cfg: TrainConfig) -> None:
        if cfg.pretrained is not None or cfg.init_from is not None:
            raise RunError(
                "a pretraining run trains its base from scratch: it takes neither "
                "a pretrained base nor an init_from checkpoint"
            )

    def model_variant(self, cfg: TrainConfig) -> ModelVariant:
        return MODEL_VARIANTS["base"]


class Train(Phase):
    """Phase II: a policy on a task; oscar's residual (and encoder) on the pretrained base."""

    name = "train"

    def check(self, cfg: TrainConfig) -> None:
        if cfg.init_from is not None:
            raise RunError(
                "init_from is where a finetune run starts; a train run starts "
                "from its pretrained base (pretrained)"
            )

    def model_variant(self, cfg: TrainConfig) -> ModelVariant:
        """The run's switches; the base is frozen only if a pretrained one is loaded (a frozen
        random base, the "no pretraining" ablation, would be no model at all)."""
        variant = super().model_variant(cfg)
        freeze = variant.freeze_base and cfg.pretrained is not None
        return dataclasses.replace(variant, freeze_base=freeze)

    def load_model(self, cfg: TrainConfig, model: DynamicsModel) -> None:
        if cfg.pretrained is not None:
            model.load_base(pretrained_base(cfg.pretrained))


class Finetune(Phase):
    """Phase III: a trained run continued under a shifted distribution."""

    name = "finetune"

    def check(self, cfg: TrainConfig) -> None:
        if cfg.init_from is None:
            raise RunError("a finetune run starts from a trained run: set init_from")
        if cfg.pretrained is not None:
            raise RunError(
                "a finetune run's dynamics model comes with its init_from "
                "checkpoint: pretrained must be None"
            )

    def start(self, runner: _Loads, cfg: TrainConfig) -> None:
        """The trained run's policy, critic, normalizers and dynamics model (with its
        optimizer), fresh PPO optimizer and iteration count (as the original)."""
        source = Path(cfg.init_from)
        path = latest_checkpoint(source) if source.is_dir() else source
        if source.is_dir():
            src_cfg = load_config(source)
            if (src_cfg.task, src_cfg.controller) != (cfg.task, cfg.controller):
                raise RunError(
                    f"{source} is a {src_cfg.task}/{src_cfg.controller} run; this "
                    f"run is {cfg.task}/{cfg.controller}"
                )
        runner.load_weights(str(path))


PHASES: dict[str, Phase] = {p.name: p for p in (Pretrain(), Train(), Finetune())}
"""The phases by name, in the paper's order."""


def get_phase(name: str) -> Phase:
    """The phase of that name (`PHASES`)."""
    if name not in PHASES:
        raise RunError(f"unknown phase {name!r}; valid: {list(PHASES)}")
    return PHASES[name]


# -- what a run builds and loads ------------------------------------------------------------------
def learner_config(cfg: TrainConfig) -> LearnerConfig:
    """The online learner of a run: the run's learning rate (constant, or decaying over the
    run's dynamics steps), steps per minibatch, loss normalization and subsampling; samples
    faster than `velocity_mask_scale` times the Panda's velocity limit masked."""
    d = cfg.dynamics
    limit = tuple(d.velocity_mask_scale * v for v in VELOCITY_LIMIT.tolist())
    steps = cfg.iterations * cfg.ppo.num_learning_epochs * cfg.ppo.num_mini_batches
    return LearnerConfig(
        lr=d.lr,
        normalize_joints=d.normalize_joints,
        max_samples=d.max_samples,
        velocity_limit=limit,
        steps_per_batch=d.steps_per_minibatch,
        decay_updates=steps * d.steps_per_minibatch if d.lr_decay else None,
        final_lr_fraction=d.final_lr_fraction,
        shards=d.shards,
    )


def build_dynamics(
    cfg: TrainConfig, device: torch.device | str | None = None
) -> tuple[DynamicsModel | None, DynamicsLearner | None]:
    """The run's dynamics model, loaded as its phase says and moved to `device` (None: left on
    the CPU), and its learner (None where every parameter is frozen); (None, None) for the
    controllers that read no learned model."""
    if cfg.controller != "oscar":
        return None, None
    phase = get_phase(cfg.phase)
    model = DynamicsModel(phase.model_variant(cfg).config())
    phase.load_model(cfg, model)
    if device is not None:
        model.to(device)
    learner = DynamicsLearner(model, learner_config(cfg)) if model.trainable_parameters() else None
    return model, learner


def pretrained_base(run: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The base model's weights of an `oscar pretrain` run (its latest checkpoint)."""
    run_dir = Path(run)
    cfg = load_config(run_dir)
    if cfg.phase != Pretrain.name:
        raise RunError(
            f"--pretrained {run_dir} is a {cfg.phase!r} run ({cfg.task}/{cfg.controller}), "
            "not an `oscar pretrain` run"
        )
    _, state = load_checkpoint(run_dir)  # on the CPU; the newest intact one
    if "dynamics_learner" not in state:
        raise RunError(f"{run_dir} has no dynamics model in its checkpoints")
    return state["dynamics_learner"]["model"]


# -- new runs' configs ----------------------------------------------------------------------------
def run_config(preset_name: str, task: str, **overrides: Any) -> TrainConfig:
    """A new run's config from a preset: on the pretraining task a pretrain run (of oscar unless
    `controller` is given), on any other task a train run."""
    if task == PRETRAIN_TASK:
        overrides = {"controller": "oscar", **overrides, "phase": Pretrain.name}
    else:
        overrides = {**overrides, "phase": Train.name}
    return preset(preset_name, task=task, **overrides)


def finetune_config(
    run: str | os.PathLike,
    distribution: str = "finetune",
    num_envs: int = 4,
    iterations: int = 20,
    run_dir: str | None = None,
) -> TrainConfig:
    """A finetune run of a trained run: its config on `distribution` with the original's
    finetune PPO, starting from its latest checkpoint; writes to <run>/finetune_<distribution>
    unless `run_dir` is given."""
    source = load_config(Path(run))
    return dataclasses.replace(
        source,
        phase=Finetune.name,
        distribution=distribution,
        num_envs=num_envs,
        iterations=iterations,
        ppo=finetune_ppo(source.ppo),
        init_from=str(run),
        pretrained=None,  # the dynamics model comes with the checkpoint
        run_dir=run_dir or str(Path(run) / f"finetune_{distribution}"),
    )


__all__ = [
    "PHASES",
    "PRETRAIN_TASK",
    "Finetune",
    "Phase",
    "Pretrain",
    "Train",
    "build_dynamics",
    "finetune_config",
    "get_phase",
    "learner_config",
    "pretrained_base",
    "run_config",
]
