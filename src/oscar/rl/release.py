"""Released models: a trained run reduced to the small files that evaluate and finetune it.

`release_run(run_dir, out_dir, command)` writes a *released model directory*:

    model.pt      the run's newest intact checkpoint without its training state: the actor and
                  critic (with their observation normalizers) and, for oscar, the dynamics
                  learner's model (base, residual, extrinsics encoder) and loss statistics; no
                  PPO optimizer ("optimizer_state_dict"), no learner optimizer (its "optimizer"
                  is None), no env, RNG or logger state
    config.json   the run's config, loadable without the runs it came from (below)
    versions.json the run's versions (packages, git commit)
    eval.json     the run's evaluations, where it has them
    release.json  where it came from: the run, its checkpoint, iterations and env steps, the
                  pretraining run, the command, model.pt's size and SHA-256
    COMMAND       the command that made the run
    README.md     what the directory is and how to use it

The files are written into a temporary directory beside `out_dir`, renamed into place once
complete: a crash leaves no half-released directory.

An oscar run's config names its pretraining run (`pretrained`), which a fresh clone does not
have. The released checkpoint holds the whole dynamics model, base included, so the released
config sets `pretrained` to None (the path is kept in release.json): the model built for it is
the same architecture, its weights all come from model.pt. Only the freezing of the base
differs (`oscar.rl.phases.Train.model_variant` freezes it only with a pretrained base), which
changes no evaluation. A run whose model has no trainable parameter (the frozen base alone)
saves no learner state in its checkpoints; its release takes the model from its pretraining
run, which must then exist.

`oscar.rl.runs.load_checkpoint` reads `model.pt` where a directory has no `model_<i>.pt`, so
`oscar eval` and `oscar finetune` take a released directory as they take a run; no run trains
in one (`oscar.rl.runs.RunLock`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import secrets
import shlex
import shutil
from pathlib import Path
from typing import Any

import torch

from oscar.files import atomic_write, check_dir_path, read_json, write_json
from oscar.rl.config import TrainConfig, config_to_dict
from oscar.rl.evaluate import EVAL_FILE
from oscar.rl.runs import (
    CONFIG_FILE,
    RELEASED_MODEL,
    VERSIONS_FILE,
    RunError,
    load_checkpoint,
    load_config,
)

RELEASE_FILE = "release.json"
"""Where a released model came from."""
COMMAND_FILE = "COMMAND"
"""The command that made the released run."""
README_FILE = "README.md"
KEPT = (
    "actor_state_dict",
    "critic_state_dict",
    "dynamics_learner",
    "iter",
    "iterations_done",
    "infos",
)
"""The checkpoint entries a released model keeps (everything else is training state)."""
NOT_RECORDED = "not recorded (config.json holds every setting of the run)"


def release_run(
    run_dir: str | os.PathLike, out_dir: str | os.PathLike, command: str | None = None
) -> Path:
    """Write the released model directory of a run (module docstring); returns `out_dir`.

    Args:
      run_dir: a run directory with at least one intact checkpoint.
      out_dir: the released directory; it must not exist or be empty.
      command: the command (or commands, one per line) that made the run, for COMMAND and
        README.md (None: "not recorded").

    Raises:
      RunError: `run_dir` is not a run, has no intact checkpoint, or lacks versions.json;
        `out_dir` exists and is not empty, or cannot be written. Checked before anything is
        written.
    """
    run_dir, out = Path(run_dir), Path(out_dir)
    cfg = load_config(run_dir)
    if not (run_dir / VERSIONS_FILE).is_file():
        raise RunError(f"{run_dir} has no {VERSIONS_FILE}: it is not a complete run directory")
    check_dir_path(out, "the released directory")
    if out.is_dir() and any(out.iterdir()):
        raise RunError(f"{out} exists and is not empty: release into a new directory")
    found = load_checkpoint(run_dir)
    assert found is not None
    path, state = found
    released = released_checkpoint(state, cfg)
    evals = read_json(run_dir / EVAL_FILE) if (run_dir / EVAL_FILE).is_file() else None
    versions = read_json(run_dir / VERSIONS_FILE)

    # every file written (and flushed) into a temporary directory beside out_dir, which is
    # renamed into place once complete: a crash leaves no half-released directory
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
    tmp.mkdir()
    try:
        atomic_write(tmp / RELEASED_MODEL, lambda name: torch.save(released, name))
        write_json(tmp / CONFIG_FILE, config_to_dict(released_config(cfg)))
        write_json(tmp / VERSIONS_FILE, versions)
        if evals is not None:
            write_json(tmp / EVAL_FILE, evals)
        data = (tmp / RELEASED_MODEL).read_bytes()
        done = int(state.get("iterations_done", state["iter"] + 1))
        info = {
            "source_run": str(run_dir),
            "checkpoint": path.name,
            "iterations_done": done,
            "env_steps": done * cfg.ppo.num_steps_per_env * cfg.num_envs,
            "pretrained": cfg.pretrained,
            "command": command,
            "model_bytes": len(data),
            "model_sha256": hashlib.sha256(data).hexdigest(),
            "evaluated": sorted(evals) if isinstance(evals, dict) else [],
        }
        write_json(tmp / RELEASE_FILE, info)
        for name, text in (
            (COMMAND_FILE, (command.strip() if command else NOT_RECORDED) + "\n"),
            (README_FILE, release_readme(cfg, info, out)),
        ):
            atomic_write(tmp / name, lambda file, text=text: Path(file).write_text(text))
        os.replace(tmp, out)  # out_dir, if it exists, is empty: the rename replaces it
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return out


def released_checkpoint(state: dict[str, Any], cfg: TrainConfig) -> dict[str, Any]:
    """A checkpoint's entries without training state (`KEPT`; the dynamics learner's optimizer
    set to None). An oscar run whose checkpoint has no learner state (a model with nothing to
    train) gets its model as the run builds it, from its pretraining run."""
    released = {k: v for k, v in state.items() if k in KEPT}
    if cfg.controller == "oscar" and "dynamics_learner" not in released:
        released["dynamics_learner"] = _built_learner_state(cfg)
    if "dynamics_learner" in released:
        released["dynamics_learner"] = {**released["dynamics_learner"], "optimizer": None}
    return released


def _built_learner_state(cfg: TrainConfig) -> dict[str, Any]:
    """The learner state of the run's model as `build_dynamics` loads it (no optimizer)."""
    from oscar.dynamics.learner import DynamicsLearner
    from oscar.rl.phases import build_dynamics, learner_config

    if cfg.pretrained is not None and not Path(cfg.pretrained).is_dir():
        raise RunError(
            f"the run's checkpoints hold no dynamics model (nothing of it trains) and "
            f"its pretraining run {cfg.pretrained} is gone: it cannot be released"
        )
    model, _ = build_dynamics(cfg)
    assert model is not None
    return DynamicsLearner(model, learner_config(cfg)).state_dict()


def released_config(cfg: TrainConfig) -> TrainConfig:
    """The run's config as a released directory holds it: no pretraining run to load (the
    base is in model.pt) and no run directory."""
    return dataclasses.replace(cfg, pretrained=None, run_dir=None)


def release_readme(cfg: TrainConfig, info: dict[str, Any], out: Path) -> str:
    """The README.md of a released directory."""
    command = info["command"].strip() if info["command"] else NOT_RECORDED
    model = "the actor and critic with their observation normalizers" + (
        ", and the learned dynamics model (DeLaN base, residual, extrinsics encoder) "
        "with its learner's loss statistics"
        if cfg.controller == "oscar"
        else ""
    )
    where = shlex.quote(str(out))
    lines = [
        f"# {out.name}: {cfg.controller} on {cfg.task}",
        "",
        f"A released policy of oscar-mujoco: the {cfg.phase} run `{info['source_run']}` "
        f"({cfg.task}/{cfg.controller}, seed {cfg.seed}, {cfg.num_envs} envs) after "
        f"{info['iterations_done']} iterations ({info['env_steps']:,} env steps), "
        f"its checkpoint `{info['checkpoint']}`.",
        "",
        "Made by:",
        "",
        *[f"    {line}" for line in command.splitlines()],
        "",
        "Files:",
        "",
        f"- `model.pt` ({info['model_bytes'] / 1e6:.2f} MB): {model}. No optimizer, env or "
        "RNG state: it evaluates and finetunes, it does not resume.",
        "- `config.json`: the run's config"
        + (
            f"; `pretrained` is null (the base is in model.pt; the pretraining run was "
            f"`{info['pretrained']}`)"
            if info["pretrained"]
            else ""
        )
        + ".",
        "- `versions.json`: the packages and git commit it was trained with.",
        *(["- `eval.json`: the run's evaluations."] if info["evaluated"] else []),
        "- `release.json`: where it came from, model.pt's size and SHA-256.",
        "",
        "Use:",
        "",
        f"    oscar eval {where} --distribution zero_shot --episodes 40",
        f"    oscar finetune {where} --distribution finetune --run-dir runs/<new run>",
        "",
    ]
    return "\n".join(lines)


__all__ = [
    "COMMAND_FILE",
    "KEPT",
    "README_FILE",
    "RELEASE_FILE",
    "release_readme",
    "release_run",
    "released_checkpoint",
    "released_config",
]
