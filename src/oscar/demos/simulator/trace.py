"""Demo: the scripted OSC expert traces a `train` circle and the `finetune` cursive stroke.

The expert knows the goal path (`oscar.tasks.trace.trace_expert`); the green sphere is the
goal. Writes `trace_circle.mp4` and `trace_cursive.mp4` and prints the tracking errors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from oscar.tasks import EnvConfig, make_env, run_episodes
from oscar.tasks.trace import trace_expert


@dataclass
class TraceDemoConfig:
    """Options of the tracing demo."""

    out: Path = Path("outputs/demo")
    """Folder for the videos."""
    num_envs: int = 4
    """Envs per distribution (the video shows env 0; the table averages all)."""
    video: bool = True
    """Record env 0 of each distribution."""
    frame_every: int = 2
    """Capture every k-th policy step (25 fps video at k = 2, in real time)."""
    seed: int = 0
    """Seed of the paths and randomization."""


def _capture_every(recorder: Any, every: int) -> Callable[[int, torch.Tensor, torch.Tensor], None]:
    """A `run_episodes` step callback: a frame of env 0 every `every` steps, but not on the
    step that ends its episode (the frame after the reset)."""

    def capture(step: int, dones: torch.Tensor, finished: torch.Tensor) -> None:
        if step % every == 0 and not dones[0]:
            recorder.capture()

    return capture


def run_trace_demo(cfg: TraceDemoConfig) -> dict[str, float]:
    """Run the expert on one episode of each distribution; returns the mean errors (mm)."""
    results = {}
    print(f"{'distribution':>12} {'path':>8} {'error mm (mean over envs)':>26} {'worst env':>10}")
    for dist, name in (("train", "circle"), ("finetune", "cursive")):
        env = make_env(
            "trace", dist, EnvConfig(num_envs=cfg.num_envs, controller="osc", seed=cfg.seed)
        )
        env.show_goal = True
        env.backend.mocap_pos[:, 0] = env.goal()[0]
        recorder = None
        if cfg.video:
            from oscar.sim.render import VideoRecorder

            recorder = VideoRecorder(env.backend, env=0, fps=50 / cfg.frame_every)
        on_step = None if recorder is None else _capture_every(recorder, cfg.frame_every)
        errors = run_episodes(env, trace_expert, on_step=on_step).metrics["tracking_error_mm"]
        results[name] = errors.mean().item()
        print(f"{dist:>12} {name:>8} {errors.mean().item():>26.1f} {errors.max().item():>10.1f}")
        if recorder is not None:
            print(f"video: {recorder.save(cfg.out / f'trace_{name}.mp4')}")
            recorder.close()
    for name, value in results.items():
        print(f"trace_expert_error_mm_{name} = {value:.2f}")
    return results


if __name__ == "__main__":
    torch.set_num_threads(1)
    run_trace_demo(TraceDemoConfig())
