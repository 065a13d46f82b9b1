"""Training runs: rsl_rl's runner with atomic checkpoints, exact resume and per-iteration records.

`train(cfg)` builds a run (`build_run`: the env, and for oscar the dynamics model and learner
its phase says, `oscar.rl.phases`), writes its directory (`oscar.rl.runs`) and runs rsl_rl's
`OnPolicyRunner.learn` (rollout, returns, update, log, save: read it there) until the run's
total iteration count is done. `OscarRunner` gives the learner to the algorithm explicitly
(`OscarPPO.attach_dynamics_learner`) and logs through `RecordingLogger`, which keeps one record
per iteration (steps, losses, reward, episode metrics, the dynamics model's errors against
MuJoCo) and writes them to `metrics.json`.

Iteration counts are totals: `iterations=100` trains until 100 iterations are done, also
across a resume. `--resume` restores everything a continuation needs from the latest
checkpoint: policy, critic, optimizer, adaptive learning rate, observation normalizers,
dynamics model with its optimizer, the env (simulator state, per-env parameters, episode
progress, goals, frame stacks, history) and the RNG states; on the CPU backend the resumed run
is bit for bit the run that was not interrupted.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from oscar.dynamics.learner import DynamicsLearner, relative_frobenius
from oscar.dynamics.model import DynamicsModel
from oscar.files import atomic_write, write_json
from oscar.rl.config import TrainConfig, config_to_dict, to_rsl_rl_dict
from oscar.rl.phases import build_dynamics, get_phase
from oscar.rl.ppo import OscarPPO
from oscar.rl.runs import (
    CONFIG_FILE,
    METRICS_FILE,
    VERSIONS_FILE,
    RunError,
    checkpoints,
    default_run_dir,
    latest_checkpoint,
    load_config,
    read_records,
    versions,
)
from oscar.tasks import EnvConfig, TaskEnv, make_env, task_config


# -- logging --------------------------------------------------------------------------------------
class RecordingLogger(Logger):
    """rsl_rl's logger that also keeps one record per iteration (`records`) and writes them
    all to `<log_dir>/metrics.json` after each iteration, before rsl_rl's own logging."""

    def __init__(self, *args: Any, extra: Callable[[], dict[str, float]] | None = None, **kw: Any):
        """rsl_rl's `Logger` arguments; `extra()` adds its entries to every record."""
        super().__init__(*args, **kw)
        self.records: list[dict[str, Any]] = []
        """One dict per iteration, also those before a resume (`OscarRunner.load`)."""
        self.extra = extra

    def log(self, *, it: int, collect_time: float, learn_time: float, loss_dict: dict,
            learning_rate: float, **rest: Any) -> None:  # fmt: skip
        """Record iteration `it`, then log it as rsl_rl does (which clears the episode
        buffers the record reads)."""
        samples = self.cfg["num_steps_per_env"] * self.num_envs * self.gpu_world_size
        record: dict[str, Any] = {
            "iteration": it,
            "env_steps": (it + 1) * samples,
            "collect_s": collect_time,
            "learn_s": learn_time,
            "steps_per_s": samples / max(collect_time + learn_time, 1e-9),
            "learning_rate": learning_rate,
        }
        record.update({f"loss/{k}": v for k, v in loss_dict.items()})
        if self.rewbuffer:
            record["mean_return"] = sum(self.rewbuffer) / len(self.rewbuffer)
        for key in dict.fromkeys(k for info in self.ep_extras for k in info):
            values = [torch.as_tensor(info[key]).reshape(-1).float()
                      for info in self.ep_extras if key in info]  # fmt: skip
            if values:
                record[key] = torch.cat(values).mean().item()
        if self.extra is not None:
            record.update(self.extra())
        self.records.append(record)
        if self.log_dir is not None:
            write_json(Path(self.log_dir) / METRICS_FILE, self.records)
        super().log(it=it, collect_time=collect_time, learn_time=learn_time, loss_dict=loss_dict,
                    learning_rate=learning_rate, **rest)  # fmt: skip


# -- the runner -----------------------------------------------------------------------------------
class OscarRunner(OnPolicyRunner):
    """rsl_rl's runner with the dynamics learner given to the algorithm, atomic checkpoints
    that also hold the env and RNG states, total iteration counts, and per-iteration records."""

    def __init__(
        self,
        env: TaskEnv,
        train_cfg: dict,
        log_dir: str | None,
        device: str = "cpu",
        dynamics_learner: DynamicsLearner | None = None,
    ):
        """Args:
        env: the run's env.
        train_cfg: rsl_rl's runner config (`to_rsl_rl_dict`); its algorithm `OscarPPO` for a
          learner.
        log_dir: the run directory (None: no files written).
        device: torch device of the learning.
        dynamics_learner: the learner of the dynamics model the env's controller reads, trained
          one step per PPO minibatch (None: plain PPO).
        """
        super().__init__(env, train_cfg, log_dir, device)
        if dynamics_learner is not None:
            if not isinstance(self.alg, OscarPPO):
                raise RunError(f"a dynamics learner needs the algorithm OscarPPO, not "
                               f"{type(self.alg).__name__}")  # fmt: skip
            self.alg.attach_dynamics_learner(dynamics_learner, env.cfg.history_length)
        self.dynamics_learner = dynamics_learner
        # rsl_rl's logger, built with the same arguments as OnPolicyRunner builds it
        self.logger = RecordingLogger(
            log_dir=log_dir,
            cfg=self.cfg,
            env_cfg=self.env.cfg,
            num_envs=self.env.num_envs,
            is_distributed=self.is_distributed,
            gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank,
            device=self.device,
            extra=self._model_errors,
        )
        self.iterations_done = 0
        """Completed iterations, also across resumes."""

    @property
    def records(self) -> list[dict[str, Any]]:
        """The per-iteration records (`RecordingLogger.records`)."""
        return self.logger.records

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
            self.logger.records = read_records(Path(path).parent, self.iterations_done)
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

    @torch.no_grad()
    def _model_errors(self) -> dict[str, float]:
        """The learned model against MuJoCo at the envs' current states: relative Frobenius
        error of H and mean absolute gravity error (N m); {} without a learner."""
        dynamics = self.env.dynamics  # the learned model as the controller reads it
        if self.dynamics_learner is None or not hasattr(dynamics, "condition"):
            return {}
        be = self.env.backend
        dynamics.condition(self.env.history.window)
        mass = dynamics.mass_matrix(be.q.clone())
        grav = dynamics.gravity(be.q.clone())
        return {
            "model/H_rel_err": relative_frobenius(mass, be.mass_matrix),
            "model/gravity_err_nm": (grav - be.gravity).abs().mean().item(),
        }


# -- building a run -------------------------------------------------------------------------------
@dataclass
class RunSetup:
    """What a run is made of."""

    env: TaskEnv
    """The run's env; for oscar its controller reads `model`."""
    model: DynamicsModel | None = None
    """The learned dynamics model (oscar), or None."""
    learner: DynamicsLearner | None = None
    """The model's online learner, or None (no model, or every parameter frozen)."""

    def runner(self, cfg: TrainConfig, log_dir: str | None) -> OscarRunner:
        """rsl_rl's runner of the run, the learner attached to its algorithm."""
        return OscarRunner(self.env, to_rsl_rl_dict(cfg), log_dir, dynamics_learner=self.learner)


def build_run(
    cfg: TrainConfig, num_envs: int | None = None, distribution: str | None = None
) -> RunSetup:
    """The env of a run, and for oscar the dynamics model and learner of its phase (model
    first: its initialization draws from torch's global generator before the env and PPO)."""
    model, learner = build_dynamics(cfg)
    dist = distribution or cfg.distribution
    env = make_env(
        cfg.task,
        dist,
        EnvConfig(num_envs=num_envs or cfg.num_envs, controller=cfg.controller, seed=cfg.seed),
        dynamics=model,
        task_cfg=task_config(cfg.task, dist),
    )
    return RunSetup(env, model, learner)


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
    phase = get_phase(cfg.phase)
    phase.check(cfg)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / CONFIG_FILE, config_to_dict(cfg))
    if not resume:
        write_json(run_dir / VERSIONS_FILE, versions())
    runner = setup.runner(cfg, log_dir=str(run_dir))
    if resume:
        runner.load(str(latest_checkpoint(run_dir)))
        print(f"resuming {run_dir} after {runner.iterations_done} of {cfg.iterations} iterations")
    else:
        phase.start(runner, cfg)
    start = time.time()
    runner.learn_until(cfg.iterations)
    summarize(run_dir, runner, time.time() - start)
    return run_dir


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


__all__ = ["OscarRunner", "RecordingLogger", "RunSetup", "build_run", "summarize", "train"]
