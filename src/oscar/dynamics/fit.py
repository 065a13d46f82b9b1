"""Offline fitting of a dynamics model to a dataset: the learner in a loop, its learning rate
decaying.

Each step draws `batch_size` samples uniformly with replacement (the fit's own generator) and
takes one `DynamicsLearner.update` on them, at the learning rate

    lr(f) = lr_0 (r + (1 - r) (1 + cos(pi f)) / 2),   f = max(k / steps, t / seconds)

for step k (from 0) at wall-clock time t since the start, r = `final_lr_fraction` and lr_0 the
learner config's lr: a cosine from lr_0 to r lr_0 over the budget (torch's CosineAnnealingLR
in closed form, eta_min = r lr_0). The budget is a step count, a time, or both (whichever ends
first). Online, beside PPO, the learner keeps a constant rate (`OscarPPO`); offline pretraining
starts high (`pretrain_learner_config`: 1e-2) and needs the decay.

A dataset is anything with `len(data)` and `data[index]` for a (B,) long tensor giving a batch
the learner takes: a `DynamicsSample`, or a mapping of equally long tensors ("q", "qd", "qdd",
"tau", optional "history", "mask" and the constraint flags `oscar.dynamics.learner.
CONSTRAINT_KEYS`), indexed per key.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import torch

from oscar.dynamics.learner import Batch, DynamicsLearner, LearnerConfig, cosine_lr
from oscar.dynamics.model import DynamicsModel


class SampleSet(Protocol):
    """A dataset of dynamics samples: its size and batches by index."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: torch.Tensor) -> Batch: ...


@dataclass
class FitConfig:
    """The budget, batches and schedule of an offline fit."""

    steps: int | None = None
    """Learner steps (None: only `seconds` bounds the fit)."""
    seconds: float | None = None
    """Wall-clock budget, s (None: only `steps` bounds the fit)."""
    batch_size: int = 512
    """Samples per step, drawn uniformly with replacement."""
    final_lr_fraction: float = 0.01
    """r: the cosine ends at this fraction of the initial learning rate (1: constant)."""
    seed: int = 0
    """Seed of the batch draws."""

    def validate(self) -> None:
        if self.steps is None and self.seconds is None:
            raise ValueError("a fit needs a budget: steps, seconds or both")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.seconds is not None and not self.seconds > 0:
            raise ValueError(f"seconds must be > 0, got {self.seconds}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not 0.0 <= self.final_lr_fraction <= 1.0:
            raise ValueError(f"final_lr_fraction must be in [0, 1], got {self.final_lr_fraction}")


@dataclass
class FitResult:
    """What a fit did."""

    learner: DynamicsLearner
    """The learner (its optimizer state and statistics; the model is the one passed in)."""
    steps: int
    """Learner steps taken."""
    seconds: float
    """Wall-clock time of the fit, s."""
    losses: dict[str, float]
    """The last step's losses (`DynamicsLearner.update`)."""


def fit(
    model: DynamicsModel,
    data: SampleSet | Mapping[str, torch.Tensor],
    config: FitConfig,
    learner: LearnerConfig | None = None,
    callback: Callable[[int, float, dict[str, float]], None] | None = None,
) -> FitResult:
    """Fit `model` to `data` offline (see the module docstring); trains the model in place.

    Args:
      model: the model; only its trainable parameters change.
      data: a dataset (`SampleSet`) or a mapping of equally long tensors.
      config: budget, batch size, schedule and seed.
      learner: the learner's settings (the stock `LearnerConfig` if None); its lr is the
        schedule's start.
      callback: called after every step with (steps so far, seconds so far, the step's losses).
    """
    config.validate()
    dataset = _TensorSet(data) if isinstance(data, Mapping) else data
    size = len(dataset)
    if size < 1:
        raise ValueError("the dataset is empty")
    trainer = DynamicsLearner(model, learner or LearnerConfig())
    if trainer.optimizer is None:
        raise RuntimeError("every parameter of the model is frozen: nothing to fit")
    lr0 = trainer.config.lr
    generator = torch.Generator().manual_seed(config.seed)
    steps, losses, start = 0, {}, time.perf_counter()
    while True:
        elapsed = time.perf_counter() - start
        fraction = 0.0
        if config.steps is not None:
            if steps >= config.steps:
                break
            fraction = steps / config.steps
        if config.seconds is not None:
            if elapsed >= config.seconds:
                break
            fraction = max(fraction, elapsed / config.seconds)
        lr = cosine_lr(lr0, fraction, config.final_lr_fraction)
        for group in trainer.optimizer.param_groups:
            group["lr"] = lr
        index = torch.randint(0, size, (config.batch_size,), generator=generator)
        losses = trainer.update(dataset[index])
        steps += 1
        if callback is not None:
            callback(steps, time.perf_counter() - start, losses)
    return FitResult(trainer, steps, time.perf_counter() - start, losses)


class _TensorSet:
    """A mapping of equally long tensors as a dataset, indexed per key."""

    def __init__(self, tensors: Mapping[str, torch.Tensor]):
        sizes = {k: v.shape[0] for k, v in tensors.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"the dataset's tensors differ in length: {sizes}")
        self.tensors, self.size = dict(tensors), next(iter(sizes.values()), 0)

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
        return {k: v[index] for k, v in self.tensors.items()}


__all__ = ["FitConfig", "FitResult", "SampleSet", "cosine_lr", "fit"]
