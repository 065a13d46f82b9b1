"""Policy steps per second of the CPU backend against bare `Batch.step` on the same scene.

The backend step writes the torques, steps 4 substeps, checks for divergence, and then every
view a controller reads is materialized: q, qd, end-effector pose and twist, Jacobian (N, 6, 7),
mass matrix (N, 7, 7), gravity and bias torques. Bare stepping is MuJoCo alone: the default
`Batch` (one MjData per thread) and `Batch.step(nstep=4)`.
Both hold the arm at rest with gravity compensation and a weak PD (bare from the bound
`qfrc_bias`, in numpy), so both do the same physics: a constant-torque arm would fall into the
floor and the joint limits, and cost more per step, which flattered earlier versions of this
benchmark.

A third column separates MuJoCo's share of the backend's cost from ours: a bare persistent
batch (one MjData per env) that also ends every step with the position and velocity stages at
the new state, which is what makes the views current. Bare stepping also calls `Batch.step`
back to back; on this machine MuJoCo's own step is slower when anything runs between its calls
(at 512 envs a 1 ms busy wait between calls made it 9.3 -> 11.5 us per env), which every
closed-loop controller pays and this ratio charges to the backend.

Timing: short windows in rotation, best window of each, so that load from other processes on
this shared machine hits all columns alike and the minimum is the unloaded cost. Torch runs
single-threaded, as `TaskEnv.step` runs it: its OpenMP workers would otherwise spin on the cores
MuJoCo's batch threads step on.

    python benchmarks/sim_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch

from oscar.robot.panda import DEFAULT_QPOS, build_panda
from oscar.robot.payloads import attach_weight
from oscar.sim.backend import SimBackend
from oscar.sim.mujoco_cpu import MujocoCpuBackend

SUBSTEPS = 4
KP, KD = 2.0, 0.2  # N m/rad, N m s/rad: a weak PD about the pose (stable at the 20 ms period)
_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


def scene() -> mujoco.MjSpec:
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    return spec


def time_backend(be: SimBackend, steps: int) -> float:
    """Seconds per policy step."""
    home = torch.from_numpy(DEFAULT_QPOS["trace"])
    ctrl = be.gravity.clone()
    start = time.perf_counter()
    for _ in range(steps):
        be.step(ctrl, SUBSTEPS)
        views = (
            be.q,
            be.qd,
            be.ee_pos,
            be.ee_quat,
            be.ee_vel,
            be.jacobian,
            be.mass_matrix,
            be.gravity,
            be.bias,
        )
        ctrl = views[7] + KP * (home - views[0]) - KD * views[1]
    return (time.perf_counter() - start) / steps


def bare_batch(model: mujoco.MjModel, n: int, persistent: bool) -> Batch:
    batch = Batch(model, n, 0, persistent=persistent)
    batch.bind("qpos")[:, :7] = DEFAULT_QPOS["trace"]
    batch.bind("qfrc_bias")  # bound before the first call, so it is filled from the start
    batch.forward()
    return batch


def time_bare(batch: Batch, stage: int, steps: int) -> float:
    """Seconds per policy step."""
    ctrl, bias = batch.bind("ctrl"), batch.bind("qfrc_bias")
    qpos, qvel, home = batch.bind("qpos"), batch.bind("qvel"), DEFAULT_QPOS["trace"]
    start = time.perf_counter()
    for _ in range(steps):
        ctrl[:] = bias[:, :7] + KP * (home - qpos[:, :7]) - KD * qvel[:, :7]
        batch.step(nstep=SUBSTEPS, stage=stage)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer windows (about a minute)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    windows = 12 if args.quick else 40
    sizes = (64, 512, 2048)
    rows = []
    for n in sizes:
        be = MujocoCpuBackend(scene(), n, ee_site="weight_site", home_qpos=DEFAULT_QPOS["trace"])
        be.reset(
            torch.arange(n), torch.from_numpy(np.broadcast_to(DEFAULT_QPOS["trace"], (n, 7)).copy())
        )
        bare, persistent = bare_batch(be.model, n, False), bare_batch(be.model, n, True)
        runs = {
            "bare": functools.partial(time_bare, bare, 0),
            "persistent": functools.partial(time_bare, persistent, _VEL),
            "backend": functools.partial(time_backend, be),
        }
        steps = max(5, 10_000 // n)
        best = {name: float("inf") for name in runs}
        for _ in range(windows):
            for name, run in runs.items():
                best[name] = min(best[name], run(steps))
        for name, q in (("backend", be.q.numpy()), ("bare", bare.bind("qpos")[:, :7])):
            drift = np.abs(q - DEFAULT_QPOS["trace"]).max()
            if drift > 1e-3:
                raise RuntimeError(f"the {name} arm drifted {drift:.3g} rad: not the same physics")
        rows.append((n, be.persistent, *(n / best[name] for name in runs)))
    print(
        f"CPU threads: {os.cpu_count()}, torch threads: {torch.get_num_threads()},"
        f" substeps: {SUBSTEPS}, best of {windows} windows"
    )
    header = ("envs", "backend batch", "bare", "persistent+VEL", "backend")
    print(
        f"steps/s: {header[0]:>6} {header[1]:>14} {header[2]:>9} {header[3]:>15} {header[4]:>9}"
        f" {'ratio':>6}"
    )
    for n, per_env, bare, persistent, backend in rows:
        layout = "per env" if per_env else "per thread"
        print(
            f"         {n:>6} {layout:>14} {bare:>9,.0f} {persistent:>15,.0f} {backend:>9,.0f}"
            f" {backend / bare:>6.3f}"
        )
    for n, _, bare, persistent, _ in rows:
        print(f"persistent_vs_bare_{n} = {persistent / bare:.3f}")
    for n, _, bare, _, backend in rows:
        print(f"backend_vs_bare_{n} = {backend / bare:.3f}")
    print(f"backend_steps_per_s_512 = {next(r[4] for r in rows if r[0] == 512):.0f}")


if __name__ == "__main__":
    main()
