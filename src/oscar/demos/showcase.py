"""The showcase of two trained policies (the released OSC and OSCAR, `models/`): one zero-shot
episode side by side on video, and their tracking errors beside the paper's Table I.

`side_by_side_video(left, right, out_path)`: each run's deterministic policy
(`oscar.rl.evaluate.inference_policy`) drives its own one-env trace env. Both envs are built
with the same seed and task config, so both episodes start from the same reset: the same goal
path, joint randomization, pitcher and ball. The ball is the heaviest of the distribution's
range (`heaviest_ball`): the zero-shot distribution fixes its density at 10000 kg/m^3 (2.68 kg
at r = 0.04 m), so its episode is the distribution's own; on "train" it is the top of the
500-5000 kg/m^3 range (1.34 kg). The envs step in lock step; after each step both are rendered
with the goal path drawn in the scene (blue capsules through the path's first loop,
`oscar.sim.render.add_polyline`) and the green goal marker at the current goal, each half
captioned with its label and its running tracking error (the mean of |goal - flange| over the
steps so far, the value the episode metric `tracking_error_mm` reaches at the episode's end),
and the pair is streamed into an mp4 (`oscar.sim.render.write_mp4`), left run on the left.

`evaluate_models` evaluates released models on the train and zero-shot distributions
(`oscar.rl.evaluate.evaluate`), and `paper_comparison_table` prints those errors beside the
paper's Table I trace numbers (`oscar.experiments.analysis.paper.TABLE_I`), which are zero-shot
only.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oscar.experiments.analysis.paper import TABLE_I
from oscar.files import check_file_path
from oscar.rl.config import TrainConfig
from oscar.rl.evaluate import evaluate, inference_policy
from oscar.rl.phases import build_dynamics
from oscar.rl.runner import RunSetup
from oscar.rl.runs import RunError, latest_checkpoint, load_config
from oscar.sim.randomization import fixed
from oscar.sim.registry import backend_device
from oscar.sim.render import (
    VideoRecorder,
    add_polyline,
    caption,
    side_by_side,
    simplify_polyline,
    write_mp4,
)
from oscar.tasks import EnvConfig, TaskEnv, make_env
from oscar.tasks import distributions as task_distributions
from oscar.tasks.registry import task_metric
from oscar.tasks.trace.config import TraceTaskConfig, trace_config

LABELS = {"osc": "OSC", "oscar": "OSCAR"}
"""Caption and table labels by controller (others: the controller's name)."""
DISTRIBUTION_LABELS = {
    "train": "train circle",
    "zero_shot": "zero-shot square",
    "finetune": "finetune cursive",
}
"""How the captions name a trace distribution's path."""
PATH_TOLERANCE = 0.002
"""m: the drawn path keeps every goal position within this of it (`simplify_polyline`)."""
ERROR_LOG = "Reward/error_mm"
"""The trace env's per-step log entry of |goal - flange| in mm (mean over envs: with one env,
its own), logged before the step's resets, so also on an episode's last step."""


def heaviest_ball(task: TraceTaskConfig) -> TraceTaskConfig:
    """A copy of a trace distribution whose ball density is fixed at the top of its range (the
    heaviest ball). The env draws the density from its generator either way, so the episode's
    other draws (path, joints) are those of the distribution's own."""
    return dataclasses.replace(task, ball_density=fixed(task.ball_density.high))


@dataclass
class _Side:
    """One half of the video: a run's policy in its own env."""

    label: str
    cfg: TrainConfig
    env: TaskEnv
    policy: Callable[[Any], torch.Tensor]
    error_sum_mm: float = 0.0


def _check_run(run: str | os.PathLike, distribution: str) -> tuple[TrainConfig, Path]:
    """The run's config and newest intact checkpoint; a RunError unless it is a trace run with
    that distribution."""
    cfg = load_config(run)
    if cfg.task != "trace":
        raise RunError(f"{run} is a {cfg.task} run; the side-by-side video shows trace runs")
    if distribution not in task_distributions(cfg.task):
        raise RunError(
            f"unknown distribution {distribution!r} of task trace; valid: "
            f"{list(task_distributions(cfg.task))}"
        )
    return cfg, latest_checkpoint(run)


def _build_side(
    cfg: TrainConfig,
    checkpoint: Path,
    label: str,
    task: TraceTaskConfig,
    seed: int,
    backend: str,
    device: str | None,
) -> _Side:
    """A run's policy in a one-env trace env of `task` and `seed`, built as `build_run` builds a
    run's (the model first, after seeding torch with the run's seed)."""
    cfg = dataclasses.replace(cfg, backend=backend, device=device)
    dev = backend_device(cfg.backend, cfg.device)
    torch.manual_seed(cfg.seed)
    model, learner = build_dynamics(cfg, dev)
    env_cfg = EnvConfig(
        num_envs=1, controller=cfg.controller, seed=seed, backend=cfg.backend, device=str(dev)
    )
    env = make_env("trace", task.distribution, env_cfg, dynamics=model, task_cfg=task)
    policy = inference_policy(RunSetup(env, model, learner), cfg, checkpoint)
    return _Side(label, cfg, env, policy)


def side_by_side_video(
    left_run: str | os.PathLike,
    right_run: str | os.PathLike,
    out_path: str | os.PathLike,
    distribution: str = "zero_shot",
    seed: int = 0,
    max_steps: int | None = None,
    labels: tuple[str, str] | None = None,
    draw_path: bool = True,
    width: int = 480,
    height: int = 360,
    frame_every: int = 1,
    backend: str = "cpu",
    device: str | None = None,
) -> dict[str, Any]:
    """Render one trace episode of two runs side by side into an mp4 (module docstring).

    Args:
      left_run, right_run: run or released model directories of trace runs (left: OSC, right:
        OSCAR in the showcase).
      out_path: the mp4 to write.
      distribution: the trace distribution of the episode.
      seed: the seed of both envs (the episode's reset).
      max_steps: stop after this many policy steps (None: the whole episode, 600 steps).
      labels: the two captions' names (None: by controller, `LABELS`).
      draw_path: draw the goal path into the scene.
      width, height: pixels of one half; the frame is (height, 2 width, 3).
      frame_every: render every k-th policy step (1: 50 fps, real time).
      backend, device: where both envs run (the CPU backend renders any run).

    Returns:
      {"video": the mp4's path, "steps": policy steps run, "frames": frames written,
      "ball_mass_kg": the ball's mass, "sides": [{"run", "label", "controller",
      "tracking_error_mm"}, left then right]}, the errors being the mean over the steps run.

    Raises:
      RunError: a run that is not a trace run or has no checkpoint, an unknown distribution,
        a bad size; UserError: an `out_path` that cannot be written. Checked before anything
        is built or written.
    """
    if max_steps is not None and max_steps < 1:
        raise RunError(f"max_steps must be at least 1 or None, got {max_steps}")
    if frame_every < 1 or width < 16 or height < 16:
        raise RunError(
            f"frame_every must be >= 1 and width, height >= 16, got {frame_every}, "
            f"{width}, {height}"
        )
    check_file_path(out_path, "the video")
    runs = [_check_run(run, distribution) for run in (left_run, right_run)]
    names = labels or tuple(LABELS.get(cfg.controller, cfg.controller) for cfg, _ in runs)
    task = heaviest_ball(trace_config(distribution))
    sides = [
        _build_side(cfg, path, name, task, seed, backend, device)
        for (cfg, path), name in zip(runs, names, strict=True)
    ]
    envs = [s.env for s in sides]
    if not all(torch.equal(e.path_pos, envs[0].path_pos) for e in envs):
        raise RuntimeError("the two envs drew different paths from one seed")  # a defect
    for env in envs:
        env.show_goal = True
        env.backend.mocap_pos[:, 0] = env.goal()[0]
    loop = getattr(task.path, "steps_per_loop", task.episode_length)
    vertices = simplify_polyline(envs[0].path_pos[0, : loop + 1].cpu().numpy(), PATH_TOLERANCE)
    limit = task.episode_length if max_steps is None else min(max_steps, task.episode_length)
    ball_kg = float(envs[0].ball_mass[0])

    recorders = [
        VideoRecorder(e.backend, env=0, width=width, height=height, fps=50.0 / frame_every)
        for e in envs
    ]
    overlay = (lambda scene: add_polyline(scene, vertices)) if draw_path else None
    what = f"{DISTRIBUTION_LABELS.get(distribution, distribution)}, ball {ball_kg:.2f} kg"
    steps = frames = 0

    def frame() -> np.ndarray:
        halves = []
        for side, recorder in zip(sides, recorders, strict=True):
            error = f"{side.error_sum_mm / steps:.1f} mm" if steps else "-"
            image = recorder.render(overlay)
            image = caption(image, [side.label, f"tracking error {error}"], size=20)
            image = caption(
                image, [f"{what}, t = {steps / 50.0:.2f} s"], size=13, corner="bottom-left"
            )
            halves.append(image)
        return side_by_side(halves)

    def episode() -> Iterator[np.ndarray]:
        nonlocal steps, frames
        frames += 1
        yield frame()
        while steps < limit:
            done = False
            for side in sides:
                _, _, dones, extras = side.env.step(side.policy(side.env.get_observations()))
                side.error_sum_mm += float(extras["log"][ERROR_LOG])
                done |= bool(dones[0])
            steps += 1
            if done:  # the envs have reset: a frame now would show the next episode
                break
            if steps % frame_every == 0:
                frames += 1
                yield frame()

    try:
        with torch.no_grad():
            video = write_mp4(out_path, episode(), fps=50.0 / frame_every)
    finally:
        for recorder in recorders:
            recorder.close()
    return {
        "video": str(video),
        "steps": steps,
        "frames": frames,
        "ball_mass_kg": ball_kg,
        "sides": [
            {
                "run": str(run),
                "label": s.label,
                "controller": s.cfg.controller,
                "tracking_error_mm": s.error_sum_mm / max(steps, 1),
            }
            for run, s in zip((left_run, right_run), sides, strict=True)
        ],
    }


# -- the table ------------------------------------------------------------------------------------
def evaluate_models(
    models: Mapping[str, str | os.PathLike],
    distributions: Sequence[str] = ("train", "zero_shot"),
    episodes: int = 40,
    num_envs: int = 4,
    eval_dir: str | os.PathLike | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Evaluate models (run or released directories) on distributions.

    Args:
      models: name -> directory (the names label the table's rows; a controller's name also
        finds its paper row).
      distributions: the distributions to evaluate on.
      episodes, num_envs: of each evaluation (`oscar.rl.evaluate.evaluate`).
      eval_dir: where each model's results go, as `<eval_dir>/<name>_eval.json` (None: its
        directory's eval.json, which changes a committed released directory).

    Returns:
      {name: {distribution: evaluate's summary, with the model's "controller"}}.
    """
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for name, model in models.items():
        file = None if eval_dir is None else Path(eval_dir) / f"{name}_eval.json"
        controller = load_config(model).controller
        for dist in distributions:
            summary = evaluate(model, dist, episodes=episodes, num_envs=num_envs, eval_file=file)
            results.setdefault(name, {})[dist] = {**summary, "controller": controller}
    return results


def _cell(summary: Any) -> str:
    """ "mean ± std" of an evaluation's tracking error (a summary, or a number)."""
    if summary is None:
        return "-"
    if isinstance(summary, int | float):
        return f"{summary:.1f}"
    error = summary[task_metric("trace").key]
    return f"{error['mean']:.1f} ± {error['std']:.1f}"


def paper_comparison_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """The trace tracking errors of `results` (`evaluate_models`'s: {name: {distribution:
    evaluate's summary, or a number in mm}}) on the train and zero-shot distributions, beside
    the paper's Table I trace numbers of the same controller (the summary's "controller", or
    the name), as printable text."""
    paper = TABLE_I["trace"]
    header = ("controller", "ours: train", "ours: zero-shot", "paper: zero-shot (Table I)")
    rows = [header]
    episodes: set[int] = set()
    for name, by_dist in results.items():
        controller = next(
            (
                s["controller"]
                for s in by_dist.values()
                if isinstance(s, Mapping) and "controller" in s
            ),
            name,
        )
        episodes |= {s["episodes"] for s in by_dist.values() if isinstance(s, Mapping)}
        ref = paper.get(controller)
        rows.append(
            (
                LABELS.get(name, name),
                _cell(by_dist.get("train")),
                _cell(by_dist.get("zero_shot")),
                f"{ref[0]:.1f} ± {ref[1]:.1f}" if ref else "-",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["trace: tracking error (mm), lower is better"]
    for i, row in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    count = ", ".join(str(e) for e in sorted(episodes)) or "?"
    lines += [
        f"ours: the deterministic policy of one run each, mean ± std over {count} episodes;",
        "paper: mean ± std over 3 seeds. The paper gives zero-shot numbers only (Table I), none",
        'on the train distribution; its "MSE (mm)" is read as the mean per-step error',
        "(docs/oscar-original.md).",
    ]
    return "\n".join(lines)


__all__ = [
    "DISTRIBUTION_LABELS",
    "LABELS",
    "evaluate_models",
    "heaviest_ball",
    "paper_comparison_table",
    "side_by_side_video",
]
