"""Controllers: the paper's seven action spaces, batched over envs in torch.

Every controller takes a normalized command in [-1, 1] once per policy step
(`Controller.set_command`) and returns joint torques or joint targets (`Controller.torques`);
build them by name with `make_controller`.
"""

from oscar.controllers.base import (
    GRAVITY_MODELS,
    Controller,
    DynamicsSource,
    GravityModel,
    RobotState,
    TrueDynamics,
)
from oscar.controllers.ik import IKConfig, IKController, damped_least_squares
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
    nullspace_projector,
    osc_config,
    osc_fixed_config,
    osc_torque,
    oscar_config,
    task_space_inertia,
)
from oscar.controllers.registry import (
    CONTROLLERS,
    controller_names,
    default_config,
    make_controller,
)

__all__ = [
    "GRAVITY_MODELS",
    "GravityModel",
    "CONTROLLERS",
    "Controller",
    "DynamicsSource",
    "IKConfig",
    "IKController",
    "JointPositionConfig",
    "JointPositionController",
    "JointTorqueConfig",
    "JointTorqueController",
    "JointVelocityConfig",
    "JointVelocityController",
    "OSCConfig",
    "OSCController",
    "RobotState",
    "TrueDynamics",
    "controller_names",
    "damped_least_squares",
    "default_config",
    "make_controller",
    "nullspace_projector",
    "osc_config",
    "osc_fixed_config",
    "osc_torque",
    "oscar_config",
    "task_space_inertia",
]
