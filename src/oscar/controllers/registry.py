"""Controllers by name: the paper's seven action spaces, and OSC on the robot's nominal model."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from oscar.controllers.base import Controller
from oscar.controllers.ik import IKConfig, IKController
from oscar.controllers.joint import (
    JointPositionConfig,
    JointPositionController,
    JointTorqueConfig,
    JointTorqueController,
    JointVelocityConfig,
    JointVelocityController,
)
from oscar.controllers.osc import (
    OSCConfig,
    OSCController,
    osc_config,
    osc_fixed_config,
    oscar_config,
)


@dataclass(frozen=True)
class ControllerEntry:
    """How to build one named controller."""

    cls: type[Controller]
    """The controller class."""
    config_type: type
    """The config dataclass it takes."""
    default_config: Callable[[], Any]
    """Factory of the named variant's default config."""
    dynamics: str | None = None
    """The dynamics source an env gives this controller when it reads a model and the caller
    passes none (a name of `oscar.tasks.dynamics_source.DYNAMICS_SOURCES`): "nominal" for the
    robot's nominal model (`oscar.dynamics.nominal.NominalDynamics`: osc_nominal's M and g, and
    the links' gravity of the torque baselines, `GravityModel` "links"); None when the caller
    must pass one (oscar's learned model)."""


def osc_nominal_config(**overrides: object) -> OSCConfig:
    """OSC (VICES, 18-D) with gravity compensation on the model the env passes to `control`,
    which for this controller is the robot's nominal model: the bare Panda's M(q) and g(q),
    without the randomized joint offsets and without the payload (`NominalDynamics`)."""
    return osc_config(**{"model": "given", **overrides})


CONTROLLERS: dict[str, ControllerEntry] = {
    "joint_position": ControllerEntry(
        JointPositionController, JointPositionConfig, JointPositionConfig
    ),
    "joint_velocity": ControllerEntry(
        JointVelocityController, JointVelocityConfig, JointVelocityConfig
    ),
    "joint_torque": ControllerEntry(
        JointTorqueController, JointTorqueConfig, JointTorqueConfig, "nominal"
    ),
    "ik": ControllerEntry(IKController, IKConfig, IKConfig),
    "osc_fixed": ControllerEntry(OSCController, OSCConfig, osc_fixed_config, "nominal"),
    "osc": ControllerEntry(OSCController, OSCConfig, osc_config, "nominal"),
    "oscar": ControllerEntry(OSCController, OSCConfig, oscar_config),
    "osc_nominal": ControllerEntry(OSCController, OSCConfig, osc_nominal_config, "nominal"),
}
"""Registry: name -> entry. osc_fixed is the paper's "OSC (no VICES)", osc the paper's OSC
(VICES), oscar the same law on a learned dynamics model, osc_nominal (not in the paper) OSC
(VICES) on the Panda's nominal model: the controller a user without a learned model has."""


def controller_names() -> list[str]:
    """The valid controller names."""
    return list(CONTROLLERS)


def default_dynamics_source(name: str) -> str | None:
    """The dynamics source an env gives the named controller by default (`ControllerEntry.dynamics`)."""
    return _entry(name).dynamics


def default_config(name: str) -> Any:
    """A fresh default config of the named controller."""
    return _entry(name).default_config()


def _entry(name: str) -> ControllerEntry:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; valid: {controller_names()}") from None


def make_controller(
    name: str,
    config: Any = None,
    num_envs: int = 1,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float64,
) -> Controller:
    """Build a controller by name.

    Args:
      name: one of `controller_names()`.
      config: the controller's config dataclass; the named variant's default if None. For the
        OSC family, a given config is used as is (its impedance/model fields decide the law).
      num_envs: N.
      device, dtype: where and in what precision it computes.

    Raises:
      ValueError: unknown name (the message lists the valid ones).
      TypeError: a config of the wrong type.
    """
    entry = _entry(name)
    cfg = entry.default_config() if config is None else config
    if not isinstance(cfg, entry.config_type):
        raise TypeError(
            f"controller {name!r} takes a {entry.config_type.__name__}, got {type(cfg).__name__}"
        )
    if entry.cls is OSCController:
        return OSCController(cfg, num_envs, device, dtype, name=name)
    return entry.cls(cfg, num_envs, device, dtype)
