"""Training runs: one directory per run, rsl_rl's runner, atomic checkpoints, exact resume.

A run directory holds, written before training starts: `config.json` (the resolved
`TrainConfig`), `versions.json` (Python, packages, git commit and dirty state), and then
TensorBoard scalars and rsl_rl's `git/` diff, checkpoints `model_<i>.pt` (written to a temporary
file and renamed, so a crash never leaves a truncated one), and `metrics.json` (one record per
iteration: steps, losses, reward, episode metrics, dynamics-model errors against MuJoCo).

Iteration counts are totals: `iterations=100` trains until 100 iterations are done, also
across a resume. `--resume` restores everything a continuation needs from the latest
checkpoint: policy, critic, optimizer, adaptive learning rate, observation normalizers,
dynamics model with its optimizer, the env (simulator state, per-env parameters, episode
progress, goals, frame stacks, history) and the RNG states; on the CPU backend the resumed run
is bit for bit the run that was not interrupted.

The iteration loop itself is rsl_rl's `OnPolicyRunner.learn` (rollout, returns, update, log,
save): read it there.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig, relative_frobenius
from oscar.dynamics.model import DynamicsModel, DynamicsModelConfig
from oscar.rl.config import TrainConfig, config_from_dict, config_to_dict, to_rsl_rl_dict
from oscar.robot.panda import VELOCITY_LIMIT
from oscar.tasks import EnvConfig, TaskEnv, make_env, task_config

CONFIG_FILE, VERSIONS_FILE, METRICS_FILE = "config.json", "versions.json", "metrics.json"


class RunError(ValueError):
    """A run cannot be started as asked (bad directory, pretraining run, checkpoint...)."""


# -- files --------------------------------------------------------------------------------------
def atomic_write(path: Path, write) -> None:
    """Write through `write(tmp_path)` to a temporary file beside `path`, then rename it over."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: Path, data: Any) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=str)

    atomic_write(path, write)


def versions() -> dict[str, Any]:
    """Python, package versions and the git state of the source tree."""
    import mujoco
    import numpy
    import rsl_rl

    import oscar

    out: dict[str, Any] = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "oscar": oscar.__version__,
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "rsl_rl": getattr(rsl_rl, "__version__", "5.5.1"),
        "time": datetime.datetime.now().isoformat(timespec="seconds"),
    }
    src = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=10
        )
        status = subprocess.run(
            ["git", "status", "--porcelain"], cwd=src, capture_output=True, text=True, timeout=10
        )
        out["git_commit"] = commit.stdout.strip() or None
        out["git_dirty"] = bool(status.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        out["git_commit"], out["git_dirty"] = None, None
    return out


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoints, oldest first."""
    found = [p for p in Path(run_dir).glob("model_*.pt") if p.stem.split("_")[-1].isdigit()]
    return sorted(found, key=lambda p: int(p.stem.split("_")[-1]))


def latest_checkpoint(run_dir: Path) -> Path:
    found = checkpoints(run_dir)
    if not found:
        raise RunError(f"no checkpoint (model_*.pt) in {run_dir}")
    return found[-1]


def load_config(run_dir: Path) -> TrainConfig:
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise RunError(f"{run_dir} is not a run directory: it has no {CONFIG_FILE}")
    return config_from_dict(json.loads(path.read_text()))


# -- the runner ---------------------------------------------------------------------------------
class OscarRunner(OnPolicyRunner):
    """rsl_rl's runner with atomic checkpoints that also hold the env and RNG states, total
    iteration counts, and a per-iteration `metrics.json`."""

    def __init__(self, env: TaskEnv, train_cfg: dict, log_dir: str | None, device: str = "cpu"):
        super().__init__(env, train_cfg, log_dir, device)
        self.iterations_done = 0
        """Completed iterations, also across resumes."""
        self.records: list[dict[str, Any]] = []
        self._log = self.logger.log
        self.logger.log = self._log_and_record  # type: ignore[method-assign]

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["iterations_done"] = self.current_learning_iteration + 1
        saved["infos"] = infos
        saved["env"] = self.env.state_dict()
        saved["torch_rng"] = torch.get_rng_state()
        atomic_write(Path(path), lambda tmp: torch.save(saved, tmp))
        self.logger.save_model(path, self.current_learning_iteration)

    def load(
        self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None
    ) -> dict:
        """Load a checkpoint; with the default `load_cfg` (everything) also the env, RNG and
        iteration count, so that `learn` continues the run exactly."""
        loaded = torch.load(path, weights_only=False, map_location=map_location)
        resume = load_cfg is None
        load_iteration = self.alg.load(loaded, load_cfg, strict)
        if resume:
            self.env.load_state_dict(loaded["env"])
            torch.set_rng_state(loaded["torch_rng"])
        if load_iteration:
            self.iterations_done = int(loaded.get("iterations_done", loaded["iter"] + 1))
            self.current_learning_iteration = self.iterations_done
            self.records = _read_records(Path(path).parent, self.iterations_done)
        return loaded.get("infos") or {}

    def learn_until(self, total_iterations: int) -> None:
        """Train until `total_iterations` are done (counting those before a resume).

        A fresh run starts its envs at random points of their first episode (rsl_rl's
        `init_at_random_ep_len`), so that episodes, and their end-of-episode metrics, do not
        all fall on the same iteration; a resumed run keeps the restored progress.
        """
        remaining = total_iterations - self.iterations_done
        if remaining > 0:
            self.learn(remaining, init_at_random_ep_len=self.iterations_done == 0)
            self.iterations_done = total_iterations

    # -- per-iteration record -------------------------------------------------------------------
    def _log_and_record(self, **kwargs: Any) -> None:
        logger = self.logger
        record: dict[str, Any] = {
            "iteration": kwargs["it"],
            "env_steps": logger.tot_timesteps + self.cfg["num_steps_per_env"] * self.env.num_envs,
            "collect_s": kwargs["collect_time"],
            "learn_s": kwargs["learn_time"],
            "steps_per_s": self.cfg["num_steps_per_env"]
            * self.env.num_envs
            / max(kwargs["collect_time"] + kwargs["learn_time"], 1e-9),
            "learning_rate": kwargs["learning_rate"],
        }
        record.update({f"loss/{k}": v for k, v in kwargs["loss_dict"].items()})
        if logger.rewbuffer:
            record["mean_return"] = sum(logger.rewbuffer) / len(logger.rewbuffer)
        keys = dict.fromkeys(k for info in logger.ep_extras for k in info)
        for key in keys:
            values = [
                torch.as_tensor(info[key]).reshape(-1).float()
                for info in logger.ep_extras
                if key in info
            ]
            if values:
                record[key] = torch.cat(values).mean().item()
        record.update(self._model_errors())
        self.records.append(record)
        if logger.log_dir is not None:
            write_json(Path(logger.log_dir) / METRICS_FILE, self.records)
        self._log(**kwargs)

    @torch.no_grad()
    def _model_errors(self) -> dict[str, float]:
        """The learned model against MuJoCo at the envs' current states: relative Frobenius
        error of H and mean absolute gravity error (N m)."""
        learner = getattr(self.env, "dynamics_learner", None)
        dynamics = getattr(self.env, "dynamics", None)
        if learner is None or dynamics is None or not hasattr(dynamics, "condition"):
            return {}
        be = self.env.backend
        dynamics.condition(self.env.history.window)
        mass = dynamics.mass_matrix(be.q.clone())
        grav = dynamics.gravity(be.q.clone())
        return {
            "model/H_rel_err": relative_frobenius(mass, be.mass_matrix),
            "model/gravity_err_nm": (grav - be.gravity).abs().mean().item(),
        }


def _read_records(run_dir: Path, upto: int) -> list[dict[str, Any]]:
    path = run_dir / METRICS_FILE
    if not path.is_file():
        return []
    return [r for r in json.loads(path.read_text()) if r["iteration"] < upto]


# -- building a run -----------------------------------------------------------------------------
def dynamics_model_config(cfg: TrainConfig) -> DynamicsModelConfig:
    """The dynamics model a run trains: the base alone in pretraining; base + residual (+
    extrinsics) in task training, the pretrained base frozen unless the ablation says otherwise.
    Without a pretrained base (the "no pretraining" ablation) the base trains from scratch: a
    frozen random base would be no model at all."""
    d = cfg.dynamics
    if cfg.phase == "pretrain":
        return DynamicsModelConfig()
    freeze = d.freeze_base and (cfg.pretrained is not None or cfg.phase == "finetune")
    if d.residual == "none":
        return DynamicsModelConfig(freeze_base=freeze)
    return DynamicsModelConfig(
        use_residual=True,
        residual=d.residual,
        use_extrinsics=d.extrinsics,
        freeze_base=freeze,
    )


def pretrained_base(run: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The base model's weights of an `oscar pretrain` run (its latest checkpoint)."""
    run_dir = Path(run)
    cfg = load_config(run_dir)
    if cfg.phase != "pretrain":
        raise RunError(f"--pretrained {run_dir} is a {cfg.phase!r} run ({cfg.task}/{cfg.controller}), "
                       "not an `oscar pretrain` run")  # fmt: skip
    state = torch.load(latest_checkpoint(run_dir), weights_only=False)
    if "dynamics_learner" not in state:
        raise RunError(f"{run_dir} has no dynamics model in its checkpoints")
    return state["dynamics_learner"]["model"]


def build_env(cfg: TrainConfig, num_envs: int | None = None, distribution: str | None = None):
    """The env of a run (and its dynamics model and learner for oscar)."""
    model = learner = None
    if cfg.controller == "oscar":
        model = DynamicsModel(dynamics_model_config(cfg))
        if cfg.pretrained is not None:
            model.load_base(pretrained_base(cfg.pretrained))
        if model.trainable_parameters():
            limit = tuple(cfg.dynamics.velocity_mask_scale * v for v in VELOCITY_LIMIT.tolist())
            lcfg = LearnerConfig(lr=cfg.dynamics.lr, normalize_joints=cfg.dynamics.normalize_joints,
                                 max_samples=cfg.dynamics.max_samples, velocity_limit=limit)  # fmt: skip
            learner = DynamicsLearner(model, lcfg)
    dist = distribution or cfg.distribution
    env = make_env(
        cfg.task,
        dist,
        EnvConfig(num_envs=num_envs or cfg.num_envs, controller=cfg.controller, seed=cfg.seed),
        dynamics=model,
        task_cfg=task_config(cfg.task, dist),
    )
    env.dynamics_learner = learner
    env.dynamics_model = model
    return env


def default_run_dir(cfg: TrainConfig) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.phase}_{cfg.task}_{cfg.controller}_s{cfg.seed}_{stamp}"


def train(cfg: TrainConfig, resume: bool = False) -> Path:
    """Run (or resume) a training run; returns its directory."""
    if resume:
        if cfg.run_dir is None:
            raise RunError("--resume needs the run directory (--run-dir)")
        run_dir = Path(cfg.run_dir)
        saved = load_config(run_dir)
        cfg = dataclasses.replace(saved, iterations=max(cfg.iterations, saved.iterations))
    else:
        run_dir = Path(cfg.run_dir) if cfg.run_dir else default_run_dir(cfg)
        if run_dir.exists() and any(run_dir.iterdir()):
            raise RunError(
                f"run directory {run_dir} exists: pass --resume to continue it, or another --run-dir"
            )
    cfg = dataclasses.replace(cfg, run_dir=str(run_dir))
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    env = build_env(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / CONFIG_FILE, config_to_dict(cfg))
    if not resume:
        write_json(run_dir / VERSIONS_FILE, versions())
    runner = OscarRunner(env, to_rsl_rl_dict(cfg), log_dir=str(run_dir))
    if resume:
        runner.load(str(latest_checkpoint(run_dir)))
        print(f"resuming {run_dir} after {runner.iterations_done} of {cfg.iterations} iterations")
    elif cfg.init_from is not None:
        init_from_checkpoint(runner, cfg)
    start = time.time()
    runner.learn_until(cfg.iterations)
    summarize(run_dir, runner, time.time() - start)
    return run_dir


def init_from_checkpoint(runner: OscarRunner, cfg: TrainConfig) -> None:
    """Start a finetune run from a trained run's policy, normalizers and dynamics model (fresh
    optimizers and iteration count, as the original)."""
    source = Path(cfg.init_from)
    path = latest_checkpoint(source) if source.is_dir() else source
    if source.is_dir():
        src_cfg = load_config(source)
        if (src_cfg.task, src_cfg.controller) != (cfg.task, cfg.controller):
            raise RunError(f"{source} is a {src_cfg.task}/{src_cfg.controller} run; this run is "
                           f"{cfg.task}/{cfg.controller}")  # fmt: skip
    runner.load(str(path), load_cfg={"actor": True, "critic": True, "optimizer": False,
                                     "iteration": False, "dynamics": True})  # fmt: skip


def summarize(run_dir: Path, runner: OscarRunner, seconds: float) -> dict[str, Any]:
    """Print and return the end-of-run summary (the last iteration's record)."""
    last = runner.records[-1] if runner.records else {}
    lines = [
        f"run {run_dir}: {runner.iterations_done} iterations, {seconds / 60:.1f} min this session"
    ]
    for key in ("env_steps", "mean_return", "Metric/tracking_error_mm", "Metric/fill_fraction",
                "Metric/completed", "model/H_rel_err", "model/gravity_err_nm", "steps_per_s"):  # fmt: skip
        if key in last:
            lines.append(f"  {key:>28}: {last[key]:.4g}")
    lines.append(f"  checkpoint: {latest_checkpoint(run_dir) if checkpoints(run_dir) else 'none'}")
    print("\n".join(lines))
    return last
