"""The dynamics source an env gives its controller: one protocol, built by name or from a model.

A controller that reads a model (`Controller.uses_dynamics_model`: oscar, osc_nominal, and the
torque baselines that compensate the links' gravity) gets M(q), c(q, qd) and g(q) from the
env's dynamics source. Every source satisfies `StepDynamics`: the controller's
`DynamicsSource` plus `condition(window)`, which the env calls once per policy step with the
state-action history before the controller's queries. The sources:

    "oracle"     MuJoCo's true values at the backend's current state (`TrueDynamics`)
    "nominal"    the bare Panda's model (`oscar.dynamics.nominal.NominalDynamics`)
    a model      a learned `oscar.dynamics.DynamicsModel` on the env's device, conditioned on
                 the history window (`oscar.dynamics.conditioned.ConditionedDynamics`)

`resolve_dynamics_source` checks a request against the controller before anything is built;
`make_dynamics_source` builds it once the backend exists.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch

from oscar.controllers.base import DynamicsSource, TrueDynamics
from oscar.controllers.registry import default_dynamics_source
from oscar.dynamics.conditioned import ConditionedDynamics
from oscar.dynamics.model import DynamicsModel
from oscar.dynamics.nominal import NominalDynamics
from oscar.sim.backend import SimBackend


@runtime_checkable
class StepDynamics(DynamicsSource, Protocol):
    """A dynamics source as an env steps it: conditioned once per policy step, then queried."""

    def condition(self, window: torch.Tensor | None) -> None:
        """Start a policy step: the state-action history window (N, T, 28) before it (a source
        that reads no history ignores it)."""
        ...


NamedSource = Callable[[SimBackend, int], StepDynamics]
"""Builds a named source from the env's backend and its physics thread count."""

DYNAMICS_SOURCES: dict[str, NamedSource] = {
    "oracle": lambda backend, nthread: TrueDynamics(backend, check=False),
    "nominal": lambda backend, nthread: NominalDynamics(backend.num_envs, nthread=nthread),
}
"""The named dynamics sources (module docstring)."""

DynamicsRequest = str | DynamicsModel | None
"""What a caller passes as an env's dynamics: a name of `DYNAMICS_SOURCES`, a learned model, or
None for the controller's default."""


def dynamics_source_names() -> list[str]:
    """The names of the named dynamics sources."""
    return list(DYNAMICS_SOURCES)


def _valid() -> str:
    return f"valid: {dynamics_source_names()} or a learned model (oscar.dynamics.DynamicsModel)"


def resolve_dynamics_source(
    controller: str, uses_model: bool, dynamics: DynamicsRequest, device: torch.device
) -> str | DynamicsModel | None:
    """The source an env of `controller` will build: None where the controller reads no model
    (`uses_model` False; `dynamics` is ignored), else `dynamics` or, for None, the controller's
    default (`oscar.controllers.registry.default_dynamics_source`).

    Raises:
      ValueError: an unknown name (naming the valid ones), no source for a controller without a
        default (oscar), or a model on another device than `device`.
      TypeError: neither a name nor a `DynamicsModel`.
    """
    if not uses_model:
        return None
    if dynamics is None:
        dynamics = default_dynamics_source(controller)
    if dynamics is None:
        raise ValueError(
            f"controller {controller!r} needs a dynamics model: pass a learned model "
            "(oscar.dynamics.DynamicsModel), dynamics='oracle' for MuJoCo's values or "
            "dynamics='nominal' for the bare Panda's"
        )
    if isinstance(dynamics, str):
        if dynamics not in DYNAMICS_SOURCES:
            raise ValueError(f"unknown dynamics source {dynamics!r}; {_valid()}")
        return dynamics
    if not isinstance(dynamics, DynamicsModel):
        raise TypeError(f"unknown dynamics source of type {type(dynamics).__name__}; {_valid()}")
    model_device = next(dynamics.parameters()).device
    if model_device != device:
        raise ValueError(
            f"the dynamics model is on {model_device}, the env on {device}: move the "
            "model there (model.to(env_device(cfg))) before building its learner"
        )
    return dynamics


def make_dynamics_source(
    source: str | DynamicsModel, backend: SimBackend, history_length: int, nthread: int = 0
) -> StepDynamics:
    """The dynamics source of a resolved request (`resolve_dynamics_source`) for the envs of
    `backend`: a named one built on it, or a learned model reading windows of `history_length`
    steps (checked against its encoder).

    Raises:
      ValueError: an unknown name (naming the valid ones) or a window length the model's
        encoder does not read.
    """
    if isinstance(source, DynamicsModel):
        return ConditionedDynamics(source, history_length=history_length)
    try:
        build = DYNAMICS_SOURCES[source]
    except KeyError:
        raise ValueError(f"unknown dynamics source {source!r}; {_valid()}") from None
    return build(backend, nthread)
