"""The controllers in your own scene: OSC and OSCAR on a MuJoCo Panda outside the project's tasks.

The project's controllers (`oscar.controllers`) run inside its task envs, driven by a policy.
This package embeds them in someone else's simulation: any `mujoco.MjModel` holding a 7-joint
Panda, one `MjData` or a batch of them, a goal pose and gains in, joint torques out.

- `PandaArm` (`arm`): finds the Panda's joints, end-effector frame and torque motors in the
  user's model (errors name what is missing), reads the controllers' `RobotState` from MuJoCo's
  own functions, applies torques;
- `PoseController` (`control`): osc, osc_nominal or oscar toward a goal pose, the law of
  `oscar.controllers.osc` unchanged;
- `load_released_dynamics` (`released`): the learned model of a released OSCAR policy, whose
  extrinsics latent reads the caller's own `HistoryBuffer`.

A control step, at the released model's control period (0.02 s: 4 physics steps of 5 ms)::

    arm = PandaArm(model)                       # or PandaArm(model, joints=..., ee_site=...)
    learned = load_released_dynamics("models/trace_oscar")
    ctrl = PoseController("oscar", dynamics=learned.model)
    history = ctrl.new_history()
    while ...:
        state = arm.state(data)
        tau = ctrl.torques(state, goal_pos, goal_quat, kp=150.0, history=history)
        arm.apply_torques(data, tau)
        for _ in range(4):
            mujoco.mj_step(model, data)
        history.push(state.q, state.qd, tau)

`examples/osc_in_your_scene.py` runs this; the README's "The controllers in your own scene"
says more.
"""

from oscar.dynamics.extrinsics import HistoryBuffer
from oscar.embed.arm import PandaArm
from oscar.embed.control import POSE_CONTROLLERS, PoseController
from oscar.embed.released import CONTROL_PERIOD, ReleasedDynamics, load_released_dynamics

__all__ = [
    "CONTROL_PERIOD",
    "POSE_CONTROLLERS",
    "HistoryBuffer",
    "PandaArm",
    "PoseController",
    "ReleasedDynamics",
    "load_released_dynamics",
]
