"""Policy steps per second of the CPU backend against bare `Batch.step` on the same scene.

The backend step writes the torques, steps 4 substeps, checks for divergence, and then every
view a controller reads is materialized: q, qd, end-effector pose and twist, Jacobian (N, 6, 7),
mass matrix (N, 7, 7), gravity and bias torques. Bare stepping writes ctrl and calls
`Batch.step(nstep=4)` on an identical batch, nothing else. The two are timed in alternation, best
of several repeats, so that load from other processes hits both alike. Torch runs
single-threaded, as `TaskEnv.step` runs it: its OpenMP workers would otherwise spin on the
cores MuJoCo's batch threads step on.

    python benchmarks/sim_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
from mujoco.batch import Batch

from oscar.robot.panda import DEFAULT_QPOS, build_panda
from oscar.robot.payloads import attach_weight
from oscar.sim.mujoco_cpu import MujocoCpuBackend

SUBSTEPS = 4


def scene():
    spec = build_panda()
    attach_weight(spec, "box", (0.0275, 0.0275, 0.02), mass=1.0)
    return spec


def time_backend(be: MujocoCpuBackend, steps: int) -> float:
    ctrl = be.gravity.clone()
    start = time.perf_counter()
    for _ in range(steps):
        be.step(ctrl, SUBSTEPS)
        views = (be.q, be.qd, be.ee_pos, be.ee_quat, be.ee_vel, be.jacobian, be.mass_matrix,
                 be.gravity, be.bias)  # fmt: skip
        ctrl = views[7].clone()
    return be.num_envs * steps / (time.perf_counter() - start)


def time_bare(batch: Batch, ctrl: np.ndarray, steps: int) -> float:
    bound = batch.bind("ctrl")
    start = time.perf_counter()
    for _ in range(steps):
        bound[:] = ctrl
        batch.step(nstep=SUBSTEPS)
    return batch.nsim * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (about a minute)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    repeats = 3 if args.quick else 7
    sizes = (64, 512, 2048)
    rows = []
    for n in sizes:
        be = MujocoCpuBackend(scene(), n, ee_site="weight_site", home_qpos=DEFAULT_QPOS["trace"])
        be.reset(
            torch.arange(n), torch.from_numpy(np.broadcast_to(DEFAULT_QPOS["trace"], (n, 7)).copy())
        )
        batch = Batch(be.model, n, 0)
        batch.bind("qpos")[:, :7] = DEFAULT_QPOS["trace"]
        batch.forward()
        ctrl = be.gravity.numpy().copy()
        steps = max(20, 40_000 // n) if args.quick else max(40, 120_000 // n)
        time_backend(be, 5), time_bare(batch, ctrl, 5)  # warm up
        backend, bare = [], []
        for _ in range(repeats):
            bare.append(time_bare(batch, ctrl, steps))
            backend.append(time_backend(be, steps))
        rows.append((n, max(bare), max(backend)))
    print(
        f"CPU threads: {os.cpu_count()}, torch threads: {torch.get_num_threads()},"
        f" substeps: {SUBSTEPS}"
    )
    print(f"{'envs':>6} {'bare steps/s':>14} {'backend steps/s':>16} {'ratio':>7}")
    for n, bare, backend in rows:
        print(f"{n:>6} {bare:>14,.0f} {backend:>16,.0f} {backend / bare:>7.3f}")
    for n, bare, backend in rows:
        print(f"backend_vs_bare_{n} = {backend / bare:.3f}")
    print(f"backend_steps_per_s_512 = {dict((r[0], r[2]) for r in rows)[512]:.0f}")


if __name__ == "__main__":
    main()
