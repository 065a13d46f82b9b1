"""The episode loop: run a policy until every env has finished its episodes, collect the metrics
and the parameters drawn for each episode.

Every evaluation in the project runs through `run_episodes`: the scripted experts' checks
(tests, benchmarks, the demo) and the evaluation of a trained policy (`oscar.rl.evaluate`).

    params = env.episode_parameters(all envs)          # those of the episodes under way
    repeat until every env has finished `episodes` episodes:
        obs, reward, dones, extras = env.step(policy(env))
        return += reward
        for each env that finished an episode and has finished fewer than `episodes` before:
            keep its episode's metrics (extras["log"]["Metric/<key>"]), return and params
        params[finished envs] = env.episode_parameters(finished envs)   # redrawn at the reset

Episodes end by time-out or divergence (the env resets itself inside `step`, redrawing its
parameters), so envs may finish at different steps; the results are in the order the episodes
ended, envs by index within a step. Each env contributes its first `episodes` episodes,
N * episodes in all.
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
    envs: torch.Tensor
    """(E,) int64 the env that ran each episode, in the same order."""
    parameters: dict[str, torch.Tensor]
    """The parameters drawn for each episode by name (`TaskEnv.episode_parameters`), (E, ...)
    each, in the same order; empty for an env without that hook."""


def run_episodes(
    env: Any,
    policy: Policy,
    episodes: int = 1,
    on_step: Callable[[int, torch.Tensor, torch.Tensor], None] | None = None,
) -> Episodes:
    """Run `policy` on `env` until every env has finished `episodes` episodes (no gradients).

    Args:
      env: a task env (`oscar.tasks.TaskEnv`), in whatever state it is: an episode under way
        counts as the env's first. Its `episode_parameters(env_ids)` gives each episode's
        parameters (an env without it records none).
      policy: `policy(env) -> (N, A)` actions, called once per step.
      episodes: episodes per env, at least 1.
      on_step: called after every step as `on_step(step, dones, finished)`: the step's index
        (from 0), its (N,) bool done flags, and the (N,) episodes each env had finished before
        it (e.g. to record a video of env 0's first episode).

    Returns:
      The first `episodes` episodes of every env: their metrics, returns and parameters.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    finished = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
    returns = torch.zeros(env.num_envs, device=env.device)
    kept_returns: list[torch.Tensor] = []
    kept_envs: list[torch.Tensor] = []
    metrics: dict[str, list[torch.Tensor]] = {}
    kept_params: dict[str, list[torch.Tensor]] = {}
    drawn = getattr(env, "episode_parameters", None)
    every = torch.arange(env.num_envs, device=env.device)
    params = drawn(every) if drawn is not None else {}  # the episodes under way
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
                kept_envs.append(ids[keep])
                for key, value in params.items():
                    kept_params.setdefault(key, []).append(value[ids][keep])
                if drawn is not None:  # the new episodes' parameters, drawn at the reset
                    for key, value in drawn(ids).items():
                        params[key][ids] = value
                returns[ids] = 0.0
                finished[ids] += 1
            step += 1
    return Episodes(
        metrics={key: torch.cat(values) for key, values in metrics.items()},
        returns=torch.cat(kept_returns),
        envs=torch.cat(kept_envs),
        parameters={key: torch.cat(values) for key, values in kept_params.items()},
    )
