"""Evaluation of a trained run: the deterministic policy (the clipped action mean) for N
episodes on a named distribution; metric mean and std over episodes and the return, written to
the run's `eval.json` (one entry per distribution), optionally with a video of env 0.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from oscar.rl.config import to_rsl_rl_dict
from oscar.rl.runner import (
    OscarRunner,
    RunError,
    build_env,
    latest_checkpoint,
    load_config,
    write_json,
)
from oscar.tasks import distributions

EVAL_FILE = "eval.json"


def evaluate(
    run: str | Path,
    distribution: str = "train",
    episodes: int = 40,
    num_envs: int = 4,
    video: str | Path | None = None,
    checkpoint: str | Path | None = None,
) -> dict[str, Any]:
    """Evaluate a run's latest (or a given) checkpoint; returns and records the results.

    Args:
      run: the run directory.
      distribution: the task distribution to evaluate on.
      episodes: episodes in total (spread over the envs, each env finishing whole episodes).
      num_envs: parallel envs (the original evaluates with 4).
      video: if given, an mp4 path for a video of env 0's first episode.
      checkpoint: a checkpoint file instead of the run's latest.
    """
    run_dir = Path(run)
    cfg = load_config(run_dir)
    if distribution not in distributions(cfg.task):
        raise RunError(f"unknown distribution {distribution!r} of task {cfg.task!r}; valid: "
                       f"{list(distributions(cfg.task))}")  # fmt: skip
    if episodes < 1 or num_envs < 1:
        raise ValueError("episodes and num_envs must be at least 1")
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run_dir)
    torch.manual_seed(cfg.seed)
    env = build_env(cfg, num_envs=num_envs, distribution=distribution)
    runner = OscarRunner(env, to_rsl_rl_dict(cfg), log_dir=None)
    runner.load(str(path), load_cfg={"actor": True, "critic": True, "optimizer": False,
                                     "iteration": False, "dynamics": True})  # fmt: skip
    policy = runner.get_inference_policy()
    recorder = None
    if video is not None:
        from oscar.sim.render import VideoRecorder

        recorder = VideoRecorder(env.backend, env=0)
    per_env = -(-episodes // num_envs)  # ceil
    finished = torch.zeros(num_envs, dtype=torch.long)
    returns = torch.zeros(num_envs)
    results: dict[str, list[float]] = {"return": []}
    obs = env.get_observations()
    with torch.inference_mode():
        while (finished < per_env).any():
            actions = policy(obs).clamp(-1.0, 1.0)
            obs, reward, dones, extras = env.step(actions)
            returns += reward
            if recorder is not None and finished[0] == 0:
                recorder.capture()
            ids = dones.nonzero().squeeze(-1)
            if ids.numel():
                keep = finished[ids] < per_env
                for key, value in extras["log"].items():
                    if key.startswith("Metric/"):
                        results.setdefault(key[len("Metric/") :], []).extend(value[keep].tolist())
                results["return"].extend(returns[ids][keep].tolist())
                returns[ids] = 0.0
                finished[ids] += 1
    summary: dict[str, Any] = {
        "checkpoint": str(path),
        "episodes": len(results["return"]),
        "num_envs": num_envs,
    }
    for key, values in results.items():
        t = torch.tensor(values[:episodes])
        summary[key] = {"mean": t.mean().item(), "std": t.std().item() if t.numel() > 1 else 0.0}
    if recorder is not None:
        summary["video"] = str(recorder.save(video))
        recorder.close()
    file = run_dir / EVAL_FILE
    table = json.loads(file.read_text()) if file.is_file() else {}
    table[distribution] = summary
    write_json(file, table)
    return summary
