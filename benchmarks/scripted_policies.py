"""Scripted experts and random policies on the task distributions: the tasks' sanity figures.

A scripted expert knows the ground truth (the goal path) and must succeed; a random policy must
fail; the zero-shot distribution must be harder for the same expert.

    python benchmarks/scripted_policies.py [--quick]
"""

from __future__ import annotations

import argparse

import torch

from oscar.tasks import EnvConfig, make_env, run_episodes
from oscar.tasks.pour import offset_expert, pour_expert
from oscar.tasks.push import PushExpert
from oscar.tasks.scripted import random_policy
from oscar.tasks.trace import trace_expert


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer envs")
    parser.add_argument("--envs", type=int, default=None, help="envs per row (one episode each)")
    args = parser.parse_args()
    n = args.envs or (8 if args.quick else 32)
    rows = []
    for task, dist, ctrl, policy, name in (
        ("trace", "train", "osc", trace_expert, "scripted"),
        ("trace", "zero_shot", "osc", trace_expert, "scripted"),
        ("trace", "finetune", "osc", trace_expert, "scripted"),
        ("trace", "train", "osc", random_policy, "random"),
    ):
        env = make_env(task, dist, EnvConfig(num_envs=n, controller=ctrl, seed=0))
        err = run_episodes(env, policy).metrics["tracking_error_mm"]
        rows.append((task, dist, ctrl, name, err.mean().item(), err.std().item()))
    print(
        f"{'task':>6} {'distribution':>12} {'controller':>10} {'policy':>9} {'error mm':>9} {'std':>7}"
        f"  ({n} episodes each)"
    )
    for task, dist, ctrl, name, mean, std in rows:
        print(f"{task:>6} {dist:>12} {ctrl:>10} {name:>9} {mean:>9.1f} {std:>7.1f}")
    push_rows = []
    for dist, make_policy, name in (  # the pusher is stateful: one per env
        ("train", PushExpert, "scripted"),
        ("zero_shot", PushExpert, "scripted"),
        ("finetune", PushExpert, "scripted"),
        ("train", lambda env: random_policy, "random"),
    ):
        env = make_env("push", dist, EnvConfig(num_envs=n, controller="osc", seed=0))
        m = run_episodes(env, make_policy(env)).metrics
        push_rows.append(
            (
                dist,
                name,
                m["completed"].mean().item(),
                m["completed"].std().item(),
                m["goal"].mean().item(),
                m["fell"].mean().item(),
            )
        )
    head = ("task", "distribution", "controller", "policy", "completed", "std", "goal", "fell")
    print("{:>6} {:>12} {:>10} {:>9} {:>9} {:>6} {:>6} {:>6}".format(*head), f" ({n} each)")
    row = "{:>6} {:>12} {:>10} {:>9} {:>9.3f} {:>6.3f} {:>6.3f} {:>6.3f}"
    for dist, name, *values in push_rows:
        print(row.format("push", dist, "osc", name, *values))
    pour_rows = []
    for dist, policy, name in (
        ("train", pour_expert, "scripted"),
        ("train", offset_expert, "offset"),
        ("zero_shot", pour_expert, "scripted"),
        ("finetune", pour_expert, "scripted"),
        ("train", random_policy, "random"),
    ):
        env = make_env("pour", dist, EnvConfig(num_envs=n, controller="osc", seed=0))
        m = run_episodes(env, policy).metrics
        pour_rows.append(
            (
                dist,
                name,
                m["fill_fraction"].mean().item(),
                m["fill_fraction"].std().item(),
                m["miss_fraction"].mean().item(),
                m["cup_upright"].mean().item(),
            )
        )
    head = ("task", "distribution", "controller", "policy", "filled", "std", "missed", "upright")
    print("{:>6} {:>12} {:>10} {:>9} {:>9} {:>6} {:>6} {:>7}".format(*head), f" ({n} each)")
    row = "{:>6} {:>12} {:>10} {:>9} {:>9.3f} {:>6.3f} {:>6.3f} {:>7.3f}"
    for dist, name, *values in pour_rows:
        print(row.format("pour", dist, "osc", name, *values))
    by = {(r[1], r[3]): r[4] for r in rows}
    print(f"trace_scripted_err_mm_train = {by[('train', 'scripted')]:.2f}")
    print(f"trace_scripted_err_mm_zero_shot = {by[('zero_shot', 'scripted')]:.2f}")
    print(f"trace_random_err_mm_train = {by[('train', 'random')]:.2f}")
    push = {(r[0], r[1]): r for r in push_rows}
    print(f"push_scripted_completed_train = {push[('train', 'scripted')][2]:.3f}")
    print(f"push_scripted_completed_zero_shot = {push[('zero_shot', 'scripted')][2]:.3f}")
    print(f"push_scripted_completed_finetune = {push[('finetune', 'scripted')][2]:.3f}")
    print(f"push_scripted_goal_train = {push[('train', 'scripted')][4]:.3f}")
    print(f"push_random_completed_train = {push[('train', 'random')][2]:.3f}")
    pour = {(r[0], r[1]): r for r in pour_rows}
    print(f"pour_scripted_fill_train = {pour[('train', 'scripted')][2]:.3f}")
    print(f"pour_offset_fill_train = {pour[('train', 'offset')][2]:.3f}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
