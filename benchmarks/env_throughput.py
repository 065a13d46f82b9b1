"""Policy steps per second of the full task envs against bare backend stepping of the same scene.

Env: `TaskEnv.step` with the controller (OSC by default), observations, rewards, resets and
randomization, driven by random commands. Bare: the `Batch.step(nstep=4)` calls inside those
very steps, timed on their own: bare stepping of the same scene through the same states and
controls (a separate bare loop would step other, cheaper states: an arm at rest does not shake
the ball in its pitcher). The ratio is the share of the env step spent in physics.

    python benchmarks/env_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import torch

from oscar.tasks import EnvConfig, make_env


def measure(
    task: str, distribution: str, controller: str, n: int, quick: bool
) -> tuple[float, float]:
    """(env steps/s, bare steps/s) over the same steps."""
    env = make_env(
        task, distribution, EnvConfig(num_envs=n, controller=controller), dynamics="oracle"
    )
    batch = env.backend._batch
    physics = [0.0]
    step = batch.step

    def timed_step(*args, **kwargs):
        start = time.perf_counter()
        step(*args, **kwargs)
        physics[0] += time.perf_counter() - start

    batch.step = timed_step
    steps = max(20, (20_000 if quick else 80_000) // n)
    actions = 2 * torch.rand(steps, n, env.num_actions) - 1
    with torch.inference_mode():
        for k in range(3):
            env.step(actions[k])
        physics[0] = 0.0
        start = time.perf_counter()
        for k in range(steps):
            env.step(actions[k])
        total = time.perf_counter() - start
    return n * steps / total, n * steps / physics[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args()
    rows = []
    for n in (64, 512, 2048):
        rows.append(("trace", "train", "osc", n, *measure("trace", "train", "osc", n, args.quick)))
    for n in (64, 512):
        rows.append(("push", "train", "osc", n, *measure("push", "train", "osc", n, args.quick)))
    rows.append(("pour", "train", "osc", 512, *measure("pour", "train", "osc", 512, args.quick)))
    rows.append(("pour", "finetune", "osc", 4, *measure("pour", "finetune", "osc", 4, args.quick)))
    print(
        f"{'task':>8} {'dist':>9} {'controller':>10} {'envs':>6} {'env steps/s':>12} {'bare steps/s':>13} {'ratio':>6}"
    )
    for task, dist, ctrl, n, env_sps, bare_sps in rows:
        print(
            f"{task:>8} {dist:>9} {ctrl:>10} {n:>6} {env_sps:>12,.0f} {bare_sps:>13,.0f} {env_sps / bare_sps:>6.3f}"
        )
    by = {(r[0], r[3]): r for r in rows}
    print(f"trace_env_vs_bare_512 = {by[('trace', 512)][4] / by[('trace', 512)][5]:.3f}")
    print(f"trace_env_steps_per_s_512 = {by[('trace', 512)][4]:.0f}")
    print(f"push_env_vs_bare_512 = {by[('push', 512)][4] / by[('push', 512)][5]:.3f}")
    print(f"push_env_steps_per_s_512 = {by[('push', 512)][4]:.0f}")
    print(f"pour_env_vs_bare_512 = {by[('pour', 512)][4] / by[('pour', 512)][5]:.3f}")
    print(f"pour_env_steps_per_s_512 = {by[('pour', 512)][4]:.0f}")
    print(f"pour_finetune_env_steps_per_s_4 = {by[('pour', 4)][4]:.0f}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
