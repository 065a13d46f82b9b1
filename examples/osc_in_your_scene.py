"""OSC and OSCAR in your own MuJoCo scene: hold a pose through a push, then trace a straight line.

    python examples/osc_in_your_scene.py                          # OSC, the demo scene
    python examples/osc_in_your_scene.py --controller oscar       # OSCAR, models/trace_oscar
    python examples/osc_in_your_scene.py --controller oscar --model true   # OSCAR's law, MuJoCo's model
    python examples/osc_in_your_scene.py --xml my_scene.xml --joints j1 j2 j3 j4 j5 j6 j7 \\
        --ee-site tool_tip                                        # your scene, your names

The demo scene stands for yours: the project's Panda (`oscar.robot.panda.build_panda`) on a
pedestal beside a round table, holding a 0.8 kg box tool whose tip is the controlled site. With `--xml`, any MJCF
holding a torque-driven 7-joint Panda works: name its joints and end-effector site (or body,
`--ee-body`); a missing one is an error that lists what the scene has. The arm starts at the
model's first keyframe if it has one, else at the tasks' tool-down pose.

What it does, at the released model's control period (0.02 s; kp = 150 1/s^2, critically
damped): holds the start pose for 2 s while link7 is pushed with `--push` N along y for 0.3 s,
then moves the goal `--line` m in a straight line over 2 s and holds it. It prints how far the
push moved the tip and how close it came back, and the tip's lag along the line (the law has no
goal velocity, so an exactly compensated axis lags a ramp of speed v by 2 v / sqrt(kp)) and its
distance from the line. The loop in `run` is the whole interface: `PandaArm.state`,
`PoseController.torques`, `PandaArm.apply_torques`, `mj_step`, and for OSCAR
`history.push`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import torch
import tyro

from oscar.embed import CONTROL_PERIOD, PandaArm, PoseController, load_released_dynamics
from oscar.robot.panda import (
    DEFAULT_QPOS,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    JOINT_NAMES,
    PandaConfig,
    build_panda,
)


@dataclass
class Options:
    """Command-line options."""

    xml: str | None = None
    """Your MJCF scene (None: the demo scene)."""
    joints: tuple[str, ...] = JOINT_NAMES
    """The Panda's 7 joints in your scene, base to flange."""
    ee_site: str | None = None
    """The site to control (default: the demo's `tool_tip`, else `ee`)."""
    ee_body: str | None = None
    """A body to control instead of a site."""
    controller: Literal["osc", "osc_nominal", "oscar"] = "osc"
    """osc: MuJoCo's model; osc_nominal: the bare Panda's; oscar: a learned model."""
    model: str = "models/trace_oscar"
    """oscar's dynamics: a released OSCAR directory, or "true" for MuJoCo's model."""
    kp: float = 150.0
    """1/s^2 stiffness on every task axis (critically damped)."""
    push: float = 20.0
    """N on link7 along world y, for 0.3 s from t = 1 s."""
    line: tuple[float, float, float] = field(default=(0.1, 0.15, -0.1))
    """m the goal moves in a straight line, world frame, over 2 s."""


def demo_scene() -> mujoco.MjModel:
    """The Panda on a pedestal beside a round table, a 0.8 kg box tool under the flange, its tip
    site `tool_tip`."""
    spec = build_panda(PandaConfig(base_pos=(0.0, 0.0, 0.6)))
    for name, kind, size, pos in (
        ("pedestal", mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.1, 0.3], [0.0, 0.0, 0.3]),
        ("table", mujoco.mjtGeom.mjGEOM_CYLINDER, [0.4, 0.15, 0.0], [0.6, 0.0, 0.15]),
    ):
        spec.worldbody.add_geom(name=name, type=kind, size=size, pos=pos,
                                contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY)  # fmt: skip
    tool = spec.body("flange").add_body(name="tool", pos=[0.0, 0.0, 0.04])
    tool.add_geom(name="tool_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.05, 0.04],
                  mass=0.8, rgba=[0.3, 0.5, 0.8, 1.0], contype=0, conaffinity=0)  # fmt: skip
    tool.add_site(name="tool_tip", pos=[0.0, 0.0, 0.06])
    return spec.compile()


def run(opts: Options) -> dict[str, float]:
    """The hold-and-push and the line (module docstring); returns the figures it prints (m)."""
    model = demo_scene() if opts.xml is None else mujoco.MjModel.from_xml_path(opts.xml)
    site = opts.ee_site or (None if opts.ee_body else "tool_tip" if opts.xml is None else "ee")
    arm = PandaArm(model, joints=opts.joints, ee_site=site, ee_body=opts.ee_body)
    dynamics = None
    if opts.controller == "oscar":
        dynamics = "true" if opts.model == "true" else load_released_dynamics(opts.model).model
    controller = PoseController(opts.controller, dynamics=dynamics)
    history = controller.new_history()  # oscar's latent reads it; the others ignore it

    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    else:
        data.qpos[arm.qpos_ids] = DEFAULT_QPOS["trace"]
    start = arm.state(data)
    line = torch.tensor(opts.line, dtype=torch.float64)
    substeps = round(CONTROL_PERIOD / model.opt.timestep)
    link7 = model.body(model.jnt_bodyid[arm.joint_ids[-1]]).id
    tips, goals = [], []
    for k in range(round(6.5 / CONTROL_PERIOD)):
        t = k * CONTROL_PERIOD
        goal = start.ee_pos[0] + line * min(max(t - 2.0, 0.0), 2.0) / 2.0
        state = arm.state(data)
        tau = controller.torques(state, goal, start.ee_quat[0], kp=opts.kp, history=history)
        arm.apply_torques(data, tau)
        data.xfrc_applied[link7, 1] = opts.push if 1.0 <= t < 1.3 else 0.0
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        history.push(state.q, state.qd, tau)
        tips.append(state.ee_pos[0])
        goals.append(goal)
    tip, goal = torch.stack(tips), torch.stack(goals)
    error = (tip - goal).norm(dim=1)
    period = lambda a, b: slice(round(a / CONTROL_PERIOD), round(b / CONTROL_PERIOD))  # noqa: E731
    direction = line / line.norm()
    rel = tip - start.ee_pos[0]
    along = rel @ direction
    cross = (rel - along[:, None] * direction).norm(dim=1)
    lag = (goal - start.ee_pos[0]) @ direction - along
    speed = line.norm().item() / 2.0
    return {
        "held_before_push": error[period(0.5, 1.0)].max().item(),
        "push_peak": error[period(1.0, 2.0)].max().item(),
        "held_after_push": error[period(1.8, 2.0)].max().item(),
        "line_lag": lag[period(2.5, 4.0)].mean().item(),
        "line_lag_closed_form": 2.0 * speed / math.sqrt(opts.kp),
        "line_distance": cross[period(2.0, 4.0)].max().item(),
        "held_at_the_end": error[period(6.0, 6.5)].max().item(),
    }


def main() -> None:
    opts = tyro.cli(Options)
    figures = run(opts)
    source = {"osc": "MuJoCo's model", "osc_nominal": "the bare Panda's nominal model",
              "oscar": "MuJoCo's model" if opts.model == "true" else opts.model}  # fmt: skip
    print(f"{opts.controller} on {source[opts.controller]}, kp {opts.kp:g} 1/s^2, errors in mm:")
    for name, value in figures.items():
        print(f"  {name.replace('_', ' '):24s} {1e3 * value:8.2f}")


if __name__ == "__main__":
    main()
