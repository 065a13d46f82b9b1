"""The episode loop: run a policy until every env has finished its episodes, collect the metrics.

Every evaluation in the project runs through `run_episodes`: the scripted experts' checks
(tests, benchmarks, the demo) and the evaluation of a trained policy (`oscar.rl.evaluate`).

    repeat until every env has finished `episodes` episodes:
        obs, reward, dones, extras = env.step(policy(env))
        return += reward
        for each env that finished an episode and has finished fewer than `episodes` before:
            keep its episode's metrics (extras["log"]["Metric/<key>"]) and return

Episodes end by time-out or divergence (the env resets itself inside `step`), so envs may
finish at different steps; the results are in the order the episodes ended, envs by index
within a step. Each env contributes its first `episodes` episodes, N * episodes in all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

Policy = Callable[[Any], torch.Tensor]
"""`policy(env) -> (N, A)` normalized actions for the env's current observations and state."""

METRIC_PREFIX = "Metric/"
"""The prefix of the episode metrics in a step's `extras["log"]`."""


@dataclass
class Episodes:
    """What `run_episodes` collects: one entry per finished episode, N * episodes in all."""

    metrics: dict[str, torch.Tensor]
    """The task's episode metrics by name (`Metric/<name>` without the prefix), (E,) each, in
    the order the episodes ended."""
    returns: torch.Tensor
    """(E,) float32 the undiscounted sum of each episode's rewards, in the same order."""


def run_episodes(
    env: Any,
    policy: Policy,
    episodes: int = 1,
    on_step: Callable[[int, torch.Tensor, torch.Tensor], None] | None = None,
) -> Episodes:
    """Run `policy` on `env` until every env has finished `episodes` episodes (no gradients).

    Args:
      env: a task env (`oscar.tasks.TaskEnv`), in whatever state it is: an episode under way
        counts as the env's first.
      policy: `policy(env) -> (N, A)` actions, called once per step.
      episodes: episodes per env, at least 1.
      on_step: called after every step as `on_step(step, dones, finished)`: the step's index
        (from 0), its (N,) bool done flags, and the (N,) episodes each env had finished before
        it (e.g. to record a video of env 0's first episode).

    Returns:
      The first `episodes` episodes of every env: their metrics and returns.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    finished = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
    returns = torch.zeros(env.num_envs, device=env.device)
    kept_returns: list[torch.Tensor] = []
    metrics: dict[str, list[torch.Tensor]] = {}
    step = 0
    with torch.no_grad():
        while (finished < episodes).any():
            _, reward, dones, extras = env.step(policy(env))
            returns += reward
            if on_step is not None:
                on_step(step, dones, finished.clone())
            ids = dones.nonzero().squeeze(-1)
            if ids.numel():
                keep = finished[ids] < episodes
                for key, value in extras["log"].items():
                    if key.startswith(METRIC_PREFIX):
                        metrics.setdefault(key[len(METRIC_PREFIX) :], []).append(value[keep])
                kept_returns.append(returns[ids][keep])
                returns[ids] = 0.0
                finished[ids] += 1
            step += 1
    return Episodes(
        metrics={key: torch.cat(values) for key, values in metrics.items()},
        returns=torch.cat(kept_returns),
    )
