"""Time of one PPO training iteration for oscar against osc at the same env count.

Both use the quick preset's task phase (the `cpu` recipe: horizon 16, 4 epochs x 4 minibatches,
of 1024 samples at 256 envs; printed with the table) on the trace task; the difference is
OSCAR's learned model in the rollout (its H, c, g every step) and one dynamics learner step per
PPO minibatch, on the preset's random 512 of the minibatch's samples. A third row times oscar
with the dynamics step on all the minibatch's samples (`--dynamics-samples 0` on the command
line). Figures measured before the preset took the `cpu` recipe (docs/results/notes.md) are of
32-step iterations, 2048-sample minibatches. Env steps/s is the rollout throughput (samples / collection time). Torch
runs single-threaded by default (`--threads`), as training does.

    python benchmarks/train_iteration.py [--quick] [--envs 256] [--pretrained RUN]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from oscar.rl.config import TrainConfig, preset
from oscar.rl.runner import OscarRunner, build_run


def iteration_times(runners: dict[str, OscarRunner], rounds: int) -> dict[str, list[dict]]:
    """One training iteration of each runner in turn, `rounds` times (after one warm-up each):
    load from other processes on this shared machine then falls on all of them alike."""
    for runner in runners.values():
        runner.learn(1)
    times: dict[str, list[dict]] = {name: [] for name in runners}
    for _ in range(rounds):
        for name, runner in runners.items():
            start = time.perf_counter()
            runner.learn(1)
            record = dict(runner.records[-1], iteration_s=time.perf_counter() - start)
            times[name].append(record)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 timed rounds instead of 7")
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument(
        "--pretrained", default=None, help="an `oscar pretrain` run for oscar's base"
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (training's default: 1)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n_it = 3 if args.quick else 7

    def config(controller: str) -> TrainConfig:
        pretrained = args.pretrained if controller == "oscar" else None
        return preset(
            "quick",
            task="trace",
            controller=controller,
            num_envs=args.envs,
            seed=1,
            pretrained=pretrained,
        )

    all_samples = config("oscar")
    all_samples.dynamics.max_samples = None
    configs = {"osc": config("osc"), "oscar": config("oscar"), "oscar all": all_samples}
    runners = {}
    for name, cfg in configs.items():
        torch.manual_seed(cfg.seed)
        runners[name] = build_run(cfg).runner(cfg, log_dir=None)
    times = iteration_times(runners, n_it)
    samples = configs["osc"].ppo.num_steps_per_env * args.envs
    rows = {}
    for name, recs in times.items():
        mid = {
            k: statistics.median(r[k] for r in recs)
            for k in ("iteration_s", "collect_s", "learn_s")
        }
        rows[name] = {**mid, "env_steps_per_s": samples / mid["collect_s"]}
    print(
        f"trace, {args.envs} envs, horizon {configs['osc'].ppo.num_steps_per_env}, medians of"
        f" {n_it} interleaved iterations,"
        f" torch threads {torch.get_num_threads()}"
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
    print(f"oscar_env_steps_per_s_{args.envs} = {rows['oscar']['env_steps_per_s']:.0f}")
    print(
        "oscar_all_samples_vs_osc_iteration_ratio ="
        f" {rows['oscar all']['iteration_s'] / rows['osc']['iteration_s']:.3f}"
    )


if __name__ == "__main__":
    main()
