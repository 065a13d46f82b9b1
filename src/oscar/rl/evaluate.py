"""Evaluation of a trained run: the deterministic policy (the clipped action mean) for N
episodes on a named distribution; metric mean and std over episodes and the return, written to
the run's `eval.json` (one entry per distribution), optionally with a video of env 0.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from oscar.files import check_file_path, read_json, write_json
from oscar.rl.runner import build_run
from oscar.rl.runs import RunError, latest_checkpoint, load_config
from oscar.tasks import distributions, run_episodes

EVAL_FILE = "eval.json"


def evaluate(
    run: str | Path,
    distribution: str = "train",
    episodes: int = 40,
    num_envs: int = 4,
    video: str | Path | None = None,
    checkpoint: str | Path | None = None,
    backend: str | None = None,
    device: str | None = None,
) -> dict[str, Any]:
    """Evaluate a run's latest (or a given) checkpoint; returns and records the results.

    Args:
      run: the run directory.
      distribution: the task distribution to evaluate on.
      episodes: episodes in total (spread over the envs, each env finishing whole episodes).
      num_envs: parallel envs (the original evaluates with 4).
      video: if given, an mp4 path for a video of env 0's first episode.
      checkpoint: a checkpoint file instead of the run's latest.
      backend, device: the simulator backend and device to evaluate on (the run's if None); a
        run trained on one device evaluates on any other.
    """
    run_dir = Path(run)
    cfg = load_config(run_dir)
    cfg = dataclasses.replace(cfg, **{k: v for k, v in (("backend", backend), ("device", device))
                                      if v is not None})  # fmt: skip
    if distribution not in distributions(cfg.task):
        raise RunError(f"unknown distribution {distribution!r} of task {cfg.task!r}; valid: "
                       f"{list(distributions(cfg.task))}")  # fmt: skip
    if episodes < 1 or num_envs < 1:
        raise RunError(f"episodes and num_envs must be at least 1, got {episodes}, {num_envs}")
    if (run_dir / EVAL_FILE).is_file():
        read_json(run_dir / EVAL_FILE)  # fails before the evaluation, not after it
    if video is not None:
        check_file_path(video, "video")
    path = Path(checkpoint) if checkpoint else latest_checkpoint(run_dir)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg, num_envs=num_envs, distribution=distribution)
    env = setup.env
    runner = setup.runner(cfg, log_dir=None)
    runner.load(str(path), load_cfg={"actor": True, "critic": True, "optimizer": False,
                                     "iteration": False, "dynamics": True},
                map_location="cpu")  # fmt: skip
    policy = runner.get_inference_policy()
    recorder = None
    if video is not None:
        from oscar.sim.render import VideoRecorder

        recorder = VideoRecorder(env.backend, env=0)
    per_env = -(-episodes // num_envs)  # ceil

    def capture(step: int, dones: torch.Tensor, finished: torch.Tensor) -> None:
        if recorder is not None and finished[0] == 0:  # env 0's first episode
            recorder.capture()

    ran = run_episodes(
        env, lambda e: policy(e.get_observations()).clamp(-1.0, 1.0), per_env, capture
    )
    results = {"return": ran.returns, **ran.metrics}
    summary: dict[str, Any] = {
        "checkpoint": str(path),
        "episodes": ran.returns.numel(),
        "num_envs": num_envs,
    }
    for key, values in results.items():
        t = values[:episodes]
        summary[key] = {"mean": t.mean().item(), "std": t.std().item() if t.numel() > 1 else 0.0}
    if recorder is not None:
        summary["video"] = str(recorder.save(video))
        recorder.close()
    file = run_dir / EVAL_FILE
    table = read_json(file) if file.is_file() else {}  # read again: another eval may have added
    table[distribution] = summary
    write_json(file, table)
    return summary
