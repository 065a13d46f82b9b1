"""How often a constraint outside the rigid-body model acts on the arm, and what finding out costs.

1. Fractions: the pretraining env (the oscar controller with an untrained model, as a
   pretraining run starts) under a random policy (the PPO actor's initial Gaussian, std 1), 64
   envs, 400 steps: the fraction of samples flagged with an arm joint at its limit, an arm body
   on the static world, either, over every substep of their step (`TaskEnv`'s
   `dynamics/masked_*` log entries), and, for comparison, the fraction at the step's last
   substep alone (the validity sensors' readings after the step), which is what a check of
   MuJoCo's `qfrc_constraint` after the step would see (without the joints' dry friction, which
   acts in every sample and is part of the dynamics).
2. Cost: `Batch.step` of the pretraining scene at 256 envs, 4 substeps, with the validity
   sensors and their history buffers (what the CPU backend steps) against the scene without
   them, in short interleaved windows (median of each), with the load average.

    python benchmarks/constraint_flags.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch

from oscar.rl.phases import run_config
from oscar.rl.runner import build_run
from oscar.robot.panda import PandaConfig
from oscar.sim.mujoco_cpu import VALIDITY_SAMPLES
from oscar.sim.scene import add_validity_sensors
from oscar.tasks.pretrain import pretrain_config
from oscar.tasks.trace.scene import build_trace_scene

_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


def fractions(num_envs: int, steps: int) -> dict[str, float]:
    torch.manual_seed(0)
    cfg = run_config("quick", "pretrain", num_envs=num_envs)
    env = build_run(cfg).env
    be = env.backend
    generator = torch.Generator().manual_seed(1)
    sums: dict[str, float] = {}
    limits = [be.sensor(name) for name in be._validity.limits]
    contacts = [be.sensor(name) for name in be._validity.contacts]
    for _ in range(steps):
        actions = cfg.ppo.init_std * torch.randn(num_envs, env.num_actions, generator=generator)
        _, _, _, extras = env.step(actions)
        last_limit = torch.stack([(s != 0).any(-1) for s in limits]).any(0)
        last_contact = torch.stack([(s != 0).any(-1) for s in contacts]).any(0)
        entries = {
            "flagged_joint_limit": extras["log"]["dynamics/masked_joint_limit"],
            "flagged_arm_world_contact": extras["log"]["dynamics/masked_arm_world_contact"],
            "flagged_any": extras["log"]["dynamics/masked"],
            "last_substep_joint_limit": last_limit.float().mean(),
            "last_substep_arm_world_contact": last_contact.float().mean(),
            "last_substep_any": (last_limit | last_contact).float().mean(),
        }
        for key, value in entries.items():
            sums[key] = sums.get(key, 0.0) + float(value) / steps
    return sums


def step_cost(num_envs: int, rounds: int) -> dict[str, float]:
    spec = build_trace_scene(pretrain_config(), PandaConfig()).spec
    flagged = spec.copy()
    add_validity_sensors(flagged, nsample=VALIDITY_SAMPLES)
    home = np.asarray(pretrain_config().default_qpos)
    batches = {}
    for name, model in (("without", spec.compile()), ("with", flagged.compile())):
        batch = Batch(model, num_envs, 0, persistent=True)
        batch.reset(stage=0)
        batch.bind("qpos")[:, :7] = home
        batch.forward(stage=_VEL)
        batches[name] = batch
    times: dict[str, list[float]] = {name: [] for name in batches}
    load = os.getloadavg()[0]
    for k in range(rounds):
        for name, batch in batches.items() if k % 2 == 0 else reversed(batches.items()):
            bias, ctrl = batch.bind("qfrc_bias"), batch.bind("ctrl")
            start = time.perf_counter()
            for _ in range(10):
                ctrl[:, :7] = bias[:, :7]  # gravity compensation: the arm at rest
                batch.step(nstep=4, stage=_VEL)
            times[name].append((time.perf_counter() - start) / 10)
    without, with_ = (float(np.median(times[n])) for n in ("without", "with"))
    return {
        "step_ms_without_flags": 1e3 * without,
        "step_ms_with_flags": 1e3 * with_,
        "flag_cost_ratio": with_ / without,
        "load_average": (load + os.getloadavg()[0]) / 2,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and rounds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps, rounds = (50, 6) if args.quick else (400, 30)
    results = {**fractions(64, steps), **step_cost(256, rounds)}
    for key, value in results.items():
        print(f"{key} = {value:.4g}")


if __name__ == "__main__":
    main()
