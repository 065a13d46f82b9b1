"""Evaluation of a trained run: the deterministic policy (the clipped action mean) for N
episodes on a named distribution, written to the run's `eval.json` (one entry per
distribution; or another file, `eval_file`), optionally with a video of env 0. A released
model directory (`oscar.rl.release`) evaluates as its run does: the same numbers for the same
seed.

An entry (`evaluate`'s summary):

    checkpoint, episodes (E), num_envs, seed      the env seed that drew the episodes
    return, <metric>: {mean, std, median, p10, p90}   over the E episodes
    per_episode:
        env: [E]                                  the env that ran each episode
        metrics: {return: [E], <metric>: [E]}     each episode's values, in the order they ended
        parameters: {<name>: [E] or [E][d]}       what was drawn for each episode
                                                  (`TaskEnv.episode_parameters`)

The percentiles interpolate linearly between order statistics (numpy's default); the std is
the sample std (n - 1). Without `seed` the env is seeded with the run's seed, as before the
field existed, so committed evaluations reproduce.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from oscar.files import check_file_path, read_json, write_json
from oscar.rl.config import TrainConfig
from oscar.rl.runner import RunSetup, build_run
from oscar.rl.runs import RunError, latest_checkpoint, load_config
from oscar.tasks import Episodes, distributions, run_episodes

EVAL_FILE = "eval.json"
PER_EPISODE = "per_episode"
"""The key of an entry's per-episode record."""


def statistics(values: torch.Tensor) -> dict[str, float]:
    """Mean, std (n - 1; 0 for one value), median and 10th / 90th percentiles of (E,) values."""
    t = values.double()
    q = torch.quantile(t, torch.tensor([0.5, 0.1, 0.9], dtype=torch.float64)).tolist()
    return {
        "mean": values.mean().item(),
        "std": values.std().item() if t.numel() > 1 else 0.0,
        "median": q[0],
        "p10": q[1],
        "p90": q[2],
    }


def per_episode_record(ran: Episodes, count: int) -> dict[str, Any]:
    """The first `count` episodes of `ran` as JSON-able lists (`per_episode` in eval.json)."""
    return {
        "env": ran.envs[:count].tolist(),
        "metrics": {
            "return": ran.returns[:count].tolist(),
            **{k: v[:count].tolist() for k, v in ran.metrics.items()},
        },
        "parameters": {k: v[:count].tolist() for k, v in ran.parameters.items()},
    }


def inference_policy(
    setup: RunSetup, cfg: TrainConfig, checkpoint: str | Path
) -> Callable[[TensorDict], torch.Tensor]:
    """The deterministic policy of a checkpoint on a run's setup: the checkpoint's actor,
    critic, observation normalizers and dynamics model loaded into `setup` (read on the CPU,
    copied onto the env's device); returns `policy(obs) -> (N, A)`, the action mean clipped to
    [-1, 1]."""
    runner = setup.runner(cfg, log_dir=None)
    runner.load_weights(str(checkpoint))
    actor = runner.get_inference_policy()
    return lambda obs: actor(obs).clamp(-1.0, 1.0)


def evaluate(
    run: str | Path,
    distribution: str = "train",
    episodes: int = 40,
    num_envs: int = 4,
    video: str | Path | None = None,
    checkpoint: str | Path | None = None,
    backend: str | None = None,
    device: str | None = None,
    eval_file: str | Path | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """Evaluate a run's latest (or a given) checkpoint; returns and records the results.

    Args:
      run: the run directory, or a released model directory (`oscar.rl.release`: its
        model.pt).
      distribution: the task distribution to evaluate on.
      episodes: episodes in total (spread over the envs, each env finishing whole episodes).
      num_envs: parallel envs (the original evaluates with 4).
      video: if given, an mp4 path for a video of env 0's first episode.
      checkpoint: a checkpoint file instead of the run's latest.
      backend, device: the simulator backend and device to evaluate on (the run's if None); a
        run trained on one device evaluates on any other.
      eval_file: the JSON file the results are added to (None: the run's eval.json); e.g. to
        leave a committed released directory as it is.
      seed: the env seed that draws the episodes (None: the run's seed, which reproduces the
        evaluations made before this option).

    Returns:
      The distribution's entry (module docstring), as written.
    """
    run_dir = Path(run)
    file = Path(eval_file) if eval_file is not None else run_dir / EVAL_FILE
    cfg = load_config(run_dir)
    cfg = dataclasses.replace(
        cfg,
        **{
            k: v
            for k, v in (("backend", backend), ("device", device), ("seed", seed))
            if v is not None
        },
    )
    if distribution not in distributions(cfg.task):
        raise RunError(
            f"unknown distribution {distribution!r} of task {cfg.task!r}; valid: "
            f"{list(distributions(cfg.task))}"
        )
    if episodes < 1 or num_envs < 1:
        raise RunError(f"episodes and num_envs must be at least 1, got {episodes}, {num_envs}")
    if cfg.seed < 0:
        raise RunError(f"seed must be >= 0, got {cfg.seed}")
    if file.is_file():
        read_json(file)  # fails before the evaluation, not after it
    elif eval_file is not None:
        check_file_path(file, "eval_file")
    if video is not None:
        check_file_path(video, "video")
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run_dir)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg, num_envs=num_envs, distribution=distribution)
    env = setup.env
    policy = inference_policy(setup, cfg, path)
    recorder = None
    if video is not None:
        from oscar.sim.render import VideoRecorder

        recorder = VideoRecorder(env.backend, env=0)
    per_env = -(-episodes // num_envs)  # ceil

    def capture(step: int, dones: torch.Tensor, finished: torch.Tensor) -> None:
        if recorder is not None and finished[0] == 0:  # env 0's first episode
            recorder.capture()

    ran = run_episodes(env, lambda e: policy(e.get_observations()), per_env, capture)
    results = {"return": ran.returns, **ran.metrics}
    summary: dict[str, Any] = {
        "checkpoint": str(path),
        "episodes": min(episodes, ran.returns.numel()),
        "num_envs": num_envs,
        "seed": cfg.seed,
    }
    for key, values in results.items():
        summary[key] = statistics(values[:episodes])
    summary[PER_EPISODE] = per_episode_record(ran, episodes)
    if recorder is not None:
        summary["video"] = str(recorder.save(video))
        recorder.close()
    table = read_json(file) if file.is_file() else {}  # read again: another eval may have added
    table[distribution] = summary
    write_json(file, table)
    return summary
