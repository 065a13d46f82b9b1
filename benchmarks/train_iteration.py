"""Time of one PPO training iteration for oscar against osc at the same env count.

Both use the quick preset's PPO (horizon 32, 4 epochs x 4 minibatches) on the trace task; the
difference is OSCAR's learned model in the rollout (its H, c, g every step) and one dynamics
learner step per PPO minibatch. Env steps/s is the rollout throughput (samples / collection
time). Torch uses all cores in the update and one core inside env steps.

    python benchmarks/train_iteration.py [--quick] [--envs 256] [--pretrained RUN]
"""

from __future__ import annotations

import argparse
import time

import torch

from oscar.rl.config import TrainConfig, to_rsl_rl_dict
from oscar.rl.runner import OscarRunner, build_env


def time_iterations(
    controller: str, envs: int, iterations: int, pretrained: str | None, samples: int | None = None
) -> dict[str, float]:
    cfg = TrainConfig(task="trace", controller=controller, num_envs=envs, seed=1,
                      pretrained=pretrained if controller == "oscar" else None)  # fmt: skip
    cfg.dynamics.max_samples = samples
    torch.manual_seed(cfg.seed)
    runner = OscarRunner(build_env(cfg), to_rsl_rl_dict(cfg), log_dir=None)
    runner.learn(1)  # warm-up
    start = time.perf_counter()
    runner.learn(iterations)
    total = time.perf_counter() - start
    recs = runner.records[-iterations:]
    collect = sum(r["collect_s"] for r in recs) / iterations
    learn = sum(r["learn_s"] for r in recs) / iterations
    samples = cfg.ppo.num_steps_per_env * envs
    return {"iteration_s": total / iterations, "collect_s": collect, "learn_s": learn,
            "env_steps_per_s": samples / collect}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 timed iterations instead of 5")
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument(
        "--pretrained", default=None, help="an `oscar pretrain` run for oscar's base"
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (training's default: 1)"
    )
    parser.add_argument(
        "--dynamics-samples", type=int, default=None, help="subsample each dynamics step"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n_it = 2 if args.quick else 5
    rows = {
        c: time_iterations(c, args.envs, n_it, args.pretrained, args.dynamics_samples)
        for c in ("osc", "oscar")
    }
    print(
        f"trace, {args.envs} envs, horizon 32, {n_it} timed iterations, torch threads {torch.get_num_threads()}"
    )
    print(
        f"{'controller':>10} {'iteration s':>12} {'collect s':>10} {'learn s':>8} {'env steps/s':>12}"
    )
    for name, r in rows.items():
        print(
            f"{name:>10} {r['iteration_s']:>12.2f} {r['collect_s']:>10.2f} {r['learn_s']:>8.2f}"
            f" {r['env_steps_per_s']:>12,.0f}"
        )
    print(f"osc_iteration_s_{args.envs} = {rows['osc']['iteration_s']:.3f}")
    print(f"oscar_iteration_s_{args.envs} = {rows['oscar']['iteration_s']:.3f}")
    print(
        f"oscar_vs_osc_iteration_ratio = {rows['oscar']['iteration_s'] / rows['osc']['iteration_s']:.3f}"
    )
    print(f"train_env_steps_per_s_{args.envs} = {rows['osc']['env_steps_per_s']:.0f}")


if __name__ == "__main__":
    main()
