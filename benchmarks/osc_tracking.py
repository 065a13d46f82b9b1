"""OSC tracking accuracy and controller cost on the simulated Panda.

Measures, with the original OSCAR's timing (the controller runs once per 20 ms policy step and
its torques are held for 4 MuJoCo substeps of 5 ms):

- step response: a 10 cm Cartesian step along +-x, +-y and +-z from the trace task's default
  pose, orientation held; the time to 10 mm / 1 mm is the first policy step after which the
  position error stays below the threshold; the worst of the six directions is reported;
- circle tracking: a 5 cm-radius horizontal circle at 0.25 Hz and 0.5 Hz starting at the
  end effector, orientation held, no velocity feed-forward (a zero-velocity goal, as robosuite's
  probe); the error at each policy step is |p(t_k) - c(t_k)| against the circle point the
  command aims at, RMS over the periods after the first;
- cost: one controller call (set_command + torques) at 2048 envs, in microseconds per env, on
  one torch thread (and, in the full run, on the default thread count).

Commands come from a scripted outer loop: each policy step the delta command is the remaining
pose error, normalized by the delta range (so the goal is the target itself whenever it lies
within +-0.1 m / +-0.5 rad). robosuite 1.5.2's default OSC (kp 150, zeta 1, 500 Hz control,
20 Hz policy) is listed next to it from docs/results/robosuite-osc.md.

Usage: python benchmarks/osc_tracking.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import dataclass

import numpy as np
import torch

from oscar.controllers import RobotState, TrueDynamics, make_controller
from oscar.controllers.base import Controller
from oscar.controllers.rotations import orientation_error, quat_angle
from oscar.robot.panda import DEFAULT_QPOS, PandaConfig, build_panda
from oscar.sim.mujoco_cpu import MujocoCpuBackend

SUBSTEPS = 4
POLICY_DT = 0.02  # s
HOME = DEFAULT_QPOS["trace"]
ROBOSUITE = {  # robosuite 1.5.2 default OSC (kp 150, zeta 1), docs/results/robosuite-osc.md
    "step_10mm_s": 0.40,
    "step_1mm_s": 1.10,
    "circle_rms_mm_025hz": 11.6,
    "circle_rms_mm_05hz": 26.2,
}


@dataclass(frozen=True)
class Variant:
    """One OSC setting: a registry name and, for variable impedance, the scripted gains."""

    label: str
    name: str
    kp: float | None = None  # 1/s^2 commanded stiffness (variable impedance only)
    zeta: float | None = None  # commanded damping ratio (variable impedance only)


VARIANTS = (
    Variant("osc fixed (kp 150, zeta 1)", "osc_fixed"),
    Variant("osc variable (kp 150, zeta 1)", "osc", 150.0, 1.0),
    Variant("osc variable (kp 300, zeta 1)", "osc", 300.0, 1.0),
)


def make_backend(num_envs: int) -> MujocoCpuBackend:
    spec = build_panda(PandaConfig(actuation="torque"))
    backend = MujocoCpuBackend(spec, num_envs=num_envs, home_qpos=HOME)
    backend.reset(torch.arange(num_envs), torch.tensor(HOME).expand(num_envs, 7))
    return backend


def command_toward(
    ctrl: Controller, variant: Variant, state: RobotState, pos: torch.Tensor, quat: torch.Tensor
) -> torch.Tensor:
    """(N, A) normalized command whose goal is (pos, quat) when within the delta range."""
    delta = torch.cat((pos - state.ee_pos, orientation_error(quat, state.ee_quat)), dim=-1)
    physical = delta
    if ctrl.command_dim == 18:
        n = delta.shape[0]
        gains = torch.tensor([variant.kp] * 6 + [variant.zeta] * 6, dtype=delta.dtype)
        physical = torch.cat((delta, gains.expand(n, 12)), dim=-1)
    return ctrl.normalize_command(physical)


def step_response(variant: Variant, horizon_s: float) -> dict[str, float]:
    backend = make_backend(6)
    ctrl = make_controller(variant.name, num_envs=6)
    state = RobotState.from_backend(backend)
    ctrl.reset(state=state)
    quat0 = state.ee_quat.clone()
    eye = torch.eye(3, dtype=torch.float64)
    target = state.ee_pos + 0.1 * torch.cat((eye, -eye))  # +x +y +z -x -y -z
    below10 = torch.full((6,), math.inf, dtype=torch.float64)
    below1 = below10.clone()
    max_ori = torch.zeros(6, dtype=torch.float64)
    history = [float((state.ee_pos - target).norm(dim=-1).max())]  # worst axis, at t = 0, dt, ..
    steps = round(horizon_s / POLICY_DT)
    for k in range(steps):
        state = RobotState.from_backend(backend, clone=False)
        ctrl.set_command(command_toward(ctrl, variant, state, target, quat0), state)
        backend.step(ctrl.control(state), SUBSTEPS)
        t = (k + 1) * POLICY_DT
        err = (backend.ee_pos - target).norm(dim=-1)
        max_ori = torch.maximum(max_ori, quat_angle(backend.ee_quat, quat0))
        # first time after which the error stays below the threshold
        below10 = torch.where(err < 0.01, torch.minimum(below10, torch.tensor(t)), math.inf)
        below1 = torch.where(err < 0.001, torch.minimum(below1, torch.tensor(t)), math.inf)
        history.append(float(err.max()))
    times = np.arange(len(history)) * POLICY_DT
    err_at = {mark: float(np.interp(mark, times, history)) for mark in (0.25, 0.5, 1.0)}
    return {
        "t10": float(below10.max()),
        "t1": float(below1.max()),
        "err_025": err_at[0.25] * 1e3,
        "err_05": err_at[0.5] * 1e3,
        "err_1": err_at[1.0] * 1e3,
        "ori_deg": math.degrees(float(max_ori.max())),
    }


def circle_rms(variant: Variant, freq_hz: float, periods: int, radius: float = 0.05) -> dict:
    backend = make_backend(1)
    ctrl = make_controller(variant.name, num_envs=1)
    state = RobotState.from_backend(backend)
    ctrl.reset(state=state)
    quat0 = state.ee_quat.clone()
    center = state.ee_pos - torch.tensor([radius, 0.0, 0.0], dtype=torch.float64)
    omega = 2.0 * math.pi * freq_hz
    steps = round(periods / freq_hz / POLICY_DT)
    skip = round(1.0 / freq_hz / POLICY_DT)  # first period: transient
    errors, max_ori = [], 0.0
    for k in range(steps):
        t = k * POLICY_DT
        point = center + radius * torch.tensor(
            [math.cos(omega * t), math.sin(omega * t), 0.0], dtype=torch.float64
        )
        state = RobotState.from_backend(backend, clone=False)
        if k >= skip:
            errors.append(float((state.ee_pos - point).norm()))
            max_ori = max(max_ori, float(quat_angle(state.ee_quat, quat0).max()))
        ctrl.set_command(command_toward(ctrl, variant, state, point, quat0), state)
        backend.step(ctrl.control(state), SUBSTEPS)
    e = np.asarray(errors)
    return {
        "rms_mm": float(np.sqrt(np.mean(e**2))) * 1e3,
        "max_mm": float(e.max()) * 1e3,
        "ori_deg": math.degrees(max_ori),
    }


def call_cost_us_per_env(name: str, num_envs: int, repeats: int, threads: int) -> float:
    """Median wall time of one set_command + torques, per env (us), on `threads` torch threads."""
    backend = make_backend(num_envs)
    rng = np.random.default_rng(0)
    qpos = torch.tensor(HOME + rng.uniform(-0.25, 0.25, (num_envs, 7)))
    backend.reset(torch.arange(num_envs), qpos, torch.tensor(rng.normal(0, 0.3, (num_envs, 7))))
    state = RobotState.from_backend(backend)
    dynamics = TrueDynamics(state, check=False)
    ctrl = make_controller(name, num_envs=num_envs)
    ctrl.reset(state=state)
    gen = torch.Generator().manual_seed(0)
    command = torch.rand(num_envs, ctrl.command_dim, generator=gen, dtype=torch.float64) * 2 - 1
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    times = []
    try:
        for i in range(repeats + 2):
            t0 = time.perf_counter()
            ctrl.set_command(command, state)
            ctrl.control(state, dynamics)
            if i >= 2:  # warm-up
                times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)
    return statistics.median(times) / num_envs * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (well under a minute)")
    args = parser.parse_args()
    horizon = 2.0 if args.quick else 3.0
    periods = 2 if args.quick else 4
    repeats = 5 if args.quick else 20
    num_envs = 2048

    print(
        f"OSC tracking, Panda, {SUBSTEPS} x 5 ms substeps per 20 ms policy step "
        f"({'quick' if args.quick else 'full'} run)\n"
    )
    header = (
        f"{'controller':34s} {'step<10mm s':>11s} {'step<1mm s':>10s} {'e@0.25s mm':>10s} "
        f"{'e@0.5s mm':>9s} {'e@1s mm':>8s} {'ori max deg':>11s} "
        f"{'circle .25Hz rms/max mm':>24s} {'circle .5Hz rms/max mm':>23s}"
    )
    print(header)
    print("-" * len(header))
    results = {}
    for variant in VARIANTS:
        step = step_response(variant, horizon)
        c025 = circle_rms(variant, 0.25, periods)
        c05 = circle_rms(variant, 0.5, periods)
        results[variant.label] = (step, c025, c05)
        ori = max(step["ori_deg"], c025["ori_deg"], c05["ori_deg"])
        print(
            f"{variant.label:34s} {step['t10']:11.2f} {step['t1']:10.2f} {step['err_025']:10.1f} "
            f"{step['err_05']:9.2f} {step['err_1']:8.3f} {ori:11.2f} "
            f"{c025['rms_mm']:13.1f} / {c025['max_mm']:6.1f} "
            f"{c05['rms_mm']:12.1f} / {c05['max_mm']:6.1f}"
        )
    rs = ROBOSUITE
    print(
        f"{'robosuite 1.5.2 OSC (kp 150, 500 Hz)':34s} {rs['step_10mm_s']:11.2f} "
        f"{rs['step_1mm_s']:10.2f} {28.5:10.1f} {4.0:9.2f} {2.0:8.3f} {1.7:11.2f} "
        f"{rs['circle_rms_mm_025hz']:13.1f} / {12.8:6.1f} "
        f"{rs['circle_rms_mm_05hz']:12.1f} / {32.0:6.1f}"
    )
    print("(step: worst of the +-x, +-y, +-z steps; circle: RMS after the first period)\n")

    default_threads = torch.get_num_threads()
    multi = not args.quick and default_threads > 1
    columns = "1 torch thread" + (f" | {default_threads} threads" if multi else "")
    print(
        f"controller cost, one set_command + torques, {num_envs} envs, float64, "
        f"median of {repeats}: {columns}"
    )
    costs = {}
    for name in ("osc_fixed", "osc", "oscar", "ik", "joint_velocity", "joint_torque"):
        costs[name] = call_cost_us_per_env(name, num_envs, repeats, 1)
        line = f"  {name:16s} {costs[name]:7.2f} us/env ({costs[name] * num_envs / 1e3:6.2f} ms)"
        if multi:
            line += (
                f"  | {call_cost_us_per_env(name, num_envs, repeats, default_threads):7.2f} us/env"
            )
        print(line)
    print("  (oscar here with the oracle model: the law alone, not the learned model's cost)")
    print()

    fixed_step, fixed_025, fixed_05 = results[VARIANTS[0].label]
    print(f"osc_fixed_step_10mm_s = {fixed_step['t10']:.2f}")
    print(f"osc_fixed_step_1mm_s = {fixed_step['t1']:.2f}")
    print(f"osc_fixed_circle_rms_mm_025hz = {fixed_025['rms_mm']:.1f}")
    print(f"osc_fixed_circle_rms_mm_05hz = {fixed_05['rms_mm']:.1f}")
    print(f"osc_call_us_per_env_2048 = {costs['osc']:.2f}")


if __name__ == "__main__":
    main()
