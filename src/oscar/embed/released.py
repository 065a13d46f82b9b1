"""The learned dynamics model of a released OSCAR policy (`models/trace_oscar`), for OSCAR in a
user's own scene.

A released directory (`oscar.rl.release`) holds the whole dynamics model in its `model.pt`
(DeLaN base, residual, extrinsics encoder); it is built as the run built it
(`oscar.rl.phases.build_dynamics`, from the directory's config.json) and its weights loaded.
The policy in the same file is not used: the caller sets the goals.

What the model was trained on, and so where its M, c and g are to be trusted:

- the Panda as the project builds it, upright (gravity along -z of link0), with the task's
  payload (trace: the closed pitcher, 0.5 kg, and a free ball of 0.13-1.3 kg in it) and its
  randomized joint friction, damping, armature and link-inertia offsets;
- its extrinsics latent from a history of the last T = 25 control steps of
  [cos q, sin q, qd, tau / tau_max] (`oscar.dynamics.extrinsics.HistoryBuffer`), one step per
  control period of `control_period` s (the tasks' 4 physics steps of 5 ms), each with the
  state a torque was computed at and the torque applied over the period.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

from oscar.dynamics.model import DynamicsModel
from oscar.errors import UserError
from oscar.robot.panda import PandaConfig
from oscar.tasks.base import EnvConfig

CONTROL_PERIOD = EnvConfig().substeps * PandaConfig().timestep
"""s between two steps of the history the tasks record (and their policies act): 0.02."""


@dataclass(frozen=True)
class ReleasedDynamics:
    """A released model's learned dynamics and how it was fed."""

    model: DynamicsModel
    """The learned model (eval mode, CPU, its own precision); a `DynamicsSource` through
    `oscar.dynamics.conditioned.ConditionedDynamics`, which `PoseController` builds."""
    history_length: int | None
    """T, steps of the history window its extrinsics encoder reads (None: no encoder)."""
    control_period: float
    """s per history step in training (`CONTROL_PERIOD`): control at this period for the
    latent to read the history as it was trained to."""
    path: Path
    """The released directory."""


def load_released_dynamics(path: str | os.PathLike) -> ReleasedDynamics:
    """The learned dynamics model of a released OSCAR directory (or an oscar run directory).

    Raises:
      oscar.errors.UserError: `path` is not a released directory or run, or its policy is not
        oscar's (it then holds no learned model: the message names its controller).
    """
    from oscar.rl.phases import build_dynamics
    from oscar.rl.runs import load_checkpoint, load_config

    path = Path(path)
    cfg = load_config(path)
    if cfg.controller != "oscar":
        raise UserError(
            f"{path} is a released {cfg.task}/{cfg.controller} policy: it holds no learned "
            "dynamics model; pass an oscar one (e.g. models/trace_oscar)"
        )
    # the whole model, base included, is in the checkpoint: no pretraining run to load
    model, _ = build_dynamics(dataclasses.replace(cfg, pretrained=None))
    assert model is not None
    _, state = load_checkpoint(path)
    if "dynamics_learner" not in state:
        raise UserError(f"{path}'s checkpoint holds no dynamics model")
    model.load_state_dict(state["dynamics_learner"]["model"])
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    length = model.encoder.config.history_length if model.uses_extrinsics else None
    return ReleasedDynamics(model, length, CONTROL_PERIOD, path)
