"""Training runs: rsl_rl's runner with atomic checkpoints, exact resume and per-iteration records.

`train(cfg)` builds a run (`build_run`: the env, and for oscar the dynamics model and learner
its phase says, `oscar.rl.phases`), writes its directory (`oscar.rl.runs`) and runs rsl_rl's
`OnPolicyRunner.learn` (rollout, returns, update, log, save: read it there) until the run's
total iteration count is done. `OscarRunner` hands the learner to rsl_rl's construction of the
algorithm (`OscarPPO.construct_algorithm`) and keeps one record per iteration (steps, losses,
reward, episode metrics, the dynamics model's errors against MuJoCo), written to
`metrics.json`, from what rsl_rl's logger sees (`oscar.rl.rsl_rl_compat.RecordingLogger`).

On the terminal a run prints one line per iteration (`oscar.rl.progress`) and its summary at the
end; what rsl_rl prints (the observation sets and model dumps as the runner is built, the
git-diff banner as learning starts, its block per iteration) only under `--verbose`
(`oscar.rl.progress.rsl_rl_block`). The run's scalars go where `TrainConfig.logger` says
(`oscar.rl.loggers`: TensorBoard by default, Weights & Biases, or nowhere else).

Iteration counts are totals: `iterations=100` trains until 100 iterations are done, also
across a resume. `--resume` restores everything a continuation needs from the latest
checkpoint: policy, critic, optimizer, adaptive learning rate, observation normalizers,
dynamics model with its optimizer, the env (simulator state, per-env parameters, episode
progress, goals, frame stacks, history) and the RNG states; on the CPU backend the resumed run
is bit for bit the run that was not interrupted, and so are its records (`metrics.json`, the
TensorBoard scalars: the logger's episode buffers and totals are in the checkpoint, and what
the killed process logged after its checkpoint is dropped).

Faults: `train` checks a request before it writes anything; one process at a time owns a run
directory (`oscar.rl.runs.RunLock`); `resume_run` continues a run from its newest intact
checkpoint, or from its beginning if it has none (a run is never a dead end), removes what a
killed save left, and keeps the run's own total unless it is given another. The first Ctrl-C
lets the iteration finish, saves it and raises `oscar.errors.Interrupted` with the command that
continues the run; a second one stops at once.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import resolve_callable

from oscar.dynamics.learner import DynamicsLearner, relative_frobenius
from oscar.dynamics.model import DynamicsModel
from oscar.errors import Interrupted, warn
from oscar.files import atomic_write, check_dir_path, write_json
from oscar.rl.config import TrainConfig, check_ranges, config_to_dict, get_field, to_rsl_rl_dict
from oscar.rl.loggers import check_logger
from oscar.rl.phases import build_dynamics, get_phase
from oscar.rl.ppo import LEARNER_KEY, OscarPPO
from oscar.rl.progress import print_progress, rsl_rl_block
from oscar.rl.rsl_rl_compat import (
    Iteration,
    StopLearning,
    check_version,
    install_logger,
    set_iterations_done,
)
from oscar.rl.runs import (
    CONFIG_FILE,
    METRICS_FILE,
    VERSIONS_FILE,
    RunError,
    RunLock,
    checkpoints,
    default_run_dir,
    is_fresh,
    load_checkpoint,
    load_config,
    read_checkpoint,
    read_records,
    remove_temporaries,
    resume_command,
    truncate_events,
    versions,
)
from oscar.sim.registry import backend_device
from oscar.tasks import (
    EnvConfig,
    TaskEnv,
    default_sample_state,
    make_env,
    task_config,
    task_metrics,
)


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
          one step per PPO minibatch (None: plain PPO); `OscarPPO.construct_algorithm` takes it
          from the runner config.
        """
        check_version()
        if dynamics_learner is not None:
            algorithm = resolve_callable(train_cfg["algorithm"]["class_name"])
            if not (isinstance(algorithm, type) and issubclass(algorithm, OscarPPO)):
                name = getattr(algorithm, "__name__", algorithm)
                raise RunError(f"a dynamics learner needs the algorithm OscarPPO, not {name}")
            train_cfg = {**train_cfg, LEARNER_KEY: dynamics_learner}
        with rsl_rl_block():  # its observation sets and model dumps only under --verbose
            super().__init__(env, train_cfg, log_dir, device)
        self.dynamics_learner = dynamics_learner
        self.records: list[dict[str, Any]] = []
        """One record per iteration (`_record`), also those before a resume (`load_state`)."""
        install_logger(self, self._record)  # the iterations' records (oscar.rl.rsl_rl_compat)
        self.iterations_done = 0
        """Completed iterations, also across resumes."""
        self.stop_requested = False
        """Set by the first Ctrl-C in `learn_until`: save and stop after this iteration."""

    def save(self, path: str, infos: dict | None = None) -> None:
        """Write a checkpoint of everything a continuation needs (atomically), after the
        TensorBoard events logged so far are on the disk."""
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["iterations_done"] = self.current_learning_iteration + 1
        saved["infos"] = infos
        saved["env"] = self.env.state_dict()
        saved["torch_rng"] = torch.get_rng_state()
        saved["logger"] = self.logger.state_dict()
        self.logger.flush()
        atomic_write(Path(path), lambda tmp: torch.save(saved, tmp))
        self.logger.save_model(path, self.current_learning_iteration)

    def load(
        self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None
    ) -> dict:
        """Load a checkpoint file (`load_state`; a RunError naming it if it is unreadable). It
        is read onto the CPU unless `map_location` says otherwise; the models copy it onto
        their device."""
        if map_location in (None, "cpu"):
            return self.load_state(read_checkpoint(path), load_cfg, strict)
        loaded = torch.load(path, weights_only=False, map_location=map_location)
        return self.load_state(loaded, load_cfg, strict)

    def load_weights(self, path: str, critic: bool = True) -> dict:
        """Load a checkpoint's networks and dynamics model only (the actor, the critic unless
        `critic` is False, the model): not its optimizer, iteration count, env or RNG states,
        as a finetuning, evaluation or study starts from a trained run. Read onto the CPU (a
        run trained on a GPU loads anywhere); the models copy it onto their device."""
        load_cfg = {
            "actor": True,
            "critic": critic,
            "optimizer": False,
            "iteration": False,
            "dynamics": True,
        }
        return self.load(path, load_cfg=load_cfg, map_location="cpu")

    def load_state(self, loaded: dict, load_cfg: dict | None = None, strict: bool = True) -> dict:
        """Load a checkpoint's contents; with the default `load_cfg` (everything) also the env,
        RNG, logger state and iteration count, so that `learn` continues the run exactly and
        its records are those of the run that was not interrupted (the run directory's records
        of the iterations done are kept, those after them dropped)."""
        resume = load_cfg is None
        load_iteration = self.alg.load(loaded, load_cfg, strict)
        if resume:
            self.env.load_state_dict(loaded["env"])
            torch.set_rng_state(loaded["torch_rng"])
            if "logger" in loaded:  # checkpoints before the field: the buffers start empty
                self.logger.load_state_dict(loaded["logger"])
        if load_iteration:
            self.iterations_done = int(loaded.get("iterations_done", loaded["iter"] + 1))
            set_iterations_done(self, self.iterations_done)
            if self.logger.log_dir is not None:
                self.records = read_records(self.logger.log_dir, self.iterations_done)
        return loaded.get("infos") or {}

    def learn_until(self, total_iterations: int) -> bool:
        """Train until `total_iterations` are done (counting those before a resume); False if
        a Ctrl-C stopped it first, after the iteration it came in (saved).

        A fresh run starts its envs at random points of their first episode (rsl_rl's
        `init_at_random_ep_len`), so that episodes, and their end-of-episode metrics, do not
        all fall on the same iteration; a resumed run keeps the restored progress.

        Ctrl-C (SIGINT, in the main thread): the first one lets the iteration finish, saves its
        checkpoint and returns False; a second one stops at once (KeyboardInterrupt), the
        latest checkpoint being the one to continue from.
        """
        remaining = total_iterations - self.iterations_done
        if remaining <= 0:
            return True
        self.stop_requested = False
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, self._on_sigint) if main else None
        try:
            self.learn(remaining, init_at_random_ep_len=self.iterations_done == 0)
        except StopLearning:
            self.iterations_done = self.current_learning_iteration + 1
            return False
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
            if self.logger.writer is not None and hasattr(self.logger.writer, "close"):
                self.logger.writer.close()
        self.iterations_done = total_iterations
        return True

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self.stop_requested:
            raise KeyboardInterrupt
        self.stop_requested = True
        print(
            "\noscar: stopping after this iteration, once its checkpoint is saved (Ctrl-C "
            "again to stop at once)",
            file=sys.stderr,
            flush=True,
        )

    def _record(self, logged: Iteration) -> None:
        """After rsl_rl logged an iteration: its record (`records`, all of them written to
        `<log_dir>/metrics.json`), its line on the terminal, and on a stop request its
        checkpoint and the end of `learn` (`StopLearning`)."""
        it = logged.it
        samples = self.cfg["num_steps_per_env"] * self.env.num_envs * self.gpu_world_size
        record: dict[str, Any] = {
            "iteration": it,
            "env_steps": (it + 1) * samples,
            "collect_s": logged.collect_s,
            "learn_s": logged.learn_s,
            "steps_per_s": samples / max(logged.collect_s + logged.learn_s, 1e-9),
            "learning_rate": logged.learning_rate,
        }
        record.update({f"loss/{k}": v for k, v in logged.losses.items()})
        if logged.mean_return is not None:
            record["mean_return"] = logged.mean_return
        record.update(logged.episode)
        record.update(self._model_errors())
        self.records.append(record)
        log_dir = self.logger.log_dir
        if log_dir is not None:
            write_json(Path(log_dir) / METRICS_FILE, self.records)
        if self.logger.writer is not None:  # where rsl_rl prints its block: the run's line instead
            name = Path(log_dir).name
            print_progress(record, self.records, logged.start_it, logged.total_it, name)
        if self.stop_requested and log_dir is not None:
            self.save(str(Path(log_dir) / f"model_{it}.pt"))
            raise StopLearning

    @torch.no_grad()
    def _model_errors(self) -> dict[str, float]:
        """The learned model against MuJoCo at the envs' current states: relative Frobenius
        error of H and mean absolute gravity error (N m); {} without a learner."""
        dynamics = self.env.dynamics  # the learned model as the controller reads it
        if self.dynamics_learner is None or dynamics is None:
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
        """rsl_rl's runner of the run, on the env's device, the learner attached to its
        algorithm."""
        return OscarRunner(
            self.env,
            to_rsl_rl_dict(cfg),
            log_dir,
            device=str(self.env.device),
            dynamics_learner=self.learner,
        )


def build_run(
    cfg: TrainConfig, num_envs: int | None = None, distribution: str | None = None
) -> RunSetup:
    """The env of a run, and for oscar the dynamics model and learner of its phase (model
    first: its initialization draws from torch's global generator before the env and PPO), all
    on the device of the run's backend (`oscar.sim.backend_device`: a bad backend or device is a
    ValueError naming the valid ones, raised before anything is built)."""
    device = backend_device(cfg.backend, cfg.device)
    model, learner = build_dynamics(cfg, device)
    dist = distribution or cfg.distribution
    sample_state = cfg.dynamics.sample_state or default_sample_state(cfg.task, dist)
    env_cfg = EnvConfig(
        num_envs=num_envs or cfg.num_envs,
        controller=cfg.controller,
        seed=cfg.seed,
        backend=cfg.backend,
        device=str(device),
        baseline_gravity=cfg.baseline_gravity,
        sample_state=sample_state,
        flag_payload_contacts=cfg.mask_payload_contacts,
    )
    env = make_env(
        cfg.task,
        dist,
        env_cfg,
        dynamics=model,
        task_cfg=task_config(cfg.task, dist),
    )
    return RunSetup(env, model, learner)


def check_config(cfg: TrainConfig) -> None:
    """A UserError for an rsl-rl-lib release oscar does not run on, a logger the run cannot use
    or a field out of its range (`oscar.rl.config.check_ranges`), checked before anything is
    built or written."""
    check_version()
    check_logger(cfg.logger)
    check_ranges(cfg)


def train(cfg: TrainConfig, resume: bool = False) -> Path:
    """Start a new training run; returns its directory. With `resume`, continue the run in
    `cfg.run_dir` up to `cfg.iterations` instead (`resume_run`; its task, controller, seed and
    envs must be `cfg`'s).

    Everything a request can get wrong is checked before anything is written: the sizes, the
    phase's requirements, the run directory (new or empty, and writable), the pretrained base
    or finetune source (loaded). Then the run takes its directory (`RunLock`), writes
    config.json and versions.json, and trains. A run stopped before its first checkpoint is
    continued from its beginning by `resume_run`; Ctrl-C saves the iteration it came in and
    raises `Interrupted` with the command that continues the run."""
    if resume:
        if cfg.run_dir is None:
            raise RunError("--resume needs the run directory (--run-dir)")
        expect = {
            k: (f"{k}={getattr(cfg, k)!r}", getattr(cfg, k))
            for k in ("task", "controller", "seed", "num_envs")
        }
        return resume_run(cfg.run_dir, cfg.iterations, expect=expect)
    check_config(cfg)
    phase = get_phase(cfg.phase)
    phase.check(cfg)
    run_dir = Path(cfg.run_dir) if cfg.run_dir else default_run_dir(cfg)
    check_dir_path(run_dir, "--run-dir")
    cfg = dataclasses.replace(cfg, run_dir=str(run_dir))
    _check_fresh(cfg, run_dir)
    runner = _build(cfg)
    phase.start(runner, cfg)  # loads a finetune run's source: it fails before anything is written
    with RunLock(run_dir):
        _check_fresh(cfg, run_dir)  # another process may have started a run there meanwhile
        write_json(run_dir / CONFIG_FILE, config_to_dict(cfg))
        write_json(run_dir / VERSIONS_FILE, versions())
        return _learn(cfg, runner, run_dir)


def resume_run(
    run_dir: str | Path,
    iterations: int | None = None,
    *,
    phases: tuple[str, ...] | None = None,
    expect: dict[str, tuple[str, Any]] | None = None,
    override: dict[str, Any] | None = None,
) -> Path:
    """Continue the run in `run_dir` where it stopped, up to its own total iteration count
    unless `iterations` gives another; returns the directory.

    The run restarts from its newest intact checkpoint (an unreadable newer one is named and
    skipped; without any, from its beginning, as a fresh run of its config would), and what a
    killed process left after that checkpoint is removed first: temporary files of a save,
    records and TensorBoard events of later iterations. config.json is rewritten only once the
    checkpoint has loaded, and only if the total or an `override` changed it.

    Args:
      run_dir: the run directory.
      iterations: the run's new total (None: its own).
      phases: the phases the caller continues (None: any); a RunError names the command of
        another phase's run.
      expect: settings the caller gave, {config field (dotted: "dynamics.residual"): (how it
        was given, e.g. "--task push"; value)}; a RunError if one differs from the run's (a
        resumed run keeps its settings).
      override: config fields (dotted) the continuation changes, {field: value}: settings that
        do not define the run (torch threads, checkpoint interval).
    """
    run_dir = Path(run_dir)
    saved = load_config(run_dir)
    if phases is not None and saved.phase not in phases:
        raise RunError(
            f"{run_dir} is a {saved.phase} run ({saved.task}/{saved.controller}): "
            f"continue it with `{resume_command(saved, run_dir)}`"
        )
    conflicts = [
        f"{given} (the run's {field} is {get_field(saved, field)!r})"
        for field, (given, value) in (expect or {}).items()
        if not _same(field, value, get_field(saved, field))
    ]
    if conflicts:
        raise RunError(
            f"{run_dir} continues with its own settings, not {'; '.join(conflicts)}: "
            "drop them, or start a new run in another --run-dir"
        )
    wanted = saved.iterations if iterations is None else iterations
    moved = saved.run_dir is None or not _same("init_from", str(run_dir), saved.run_dir)
    cfg = dataclasses.replace(
        saved, iterations=wanted, run_dir=str(run_dir) if moved else saved.run_dir
    )
    for field, value in (override or {}).items():
        cfg = _with_field(cfg, field, value)
    check_config(cfg)
    phase = get_phase(cfg.phase)
    phase.check(cfg)
    with RunLock(run_dir):
        for path in remove_temporaries(run_dir):
            warn(f"removed {path}, a file that a killed save left half-written")
        found = load_checkpoint(run_dir, required=False)
        done = int(found[1].get("iterations_done", found[1]["iter"] + 1)) if found else 0
        if cfg.iterations < done:
            raise RunError(
                f"--iterations {cfg.iterations}: the run in {run_dir} has done {done} "
                "iterations already"
            )
        truncate_events(run_dir, done)  # what was logged after the checkpoint
        if (run_dir / METRICS_FILE).exists():
            write_json(run_dir / METRICS_FILE, read_records(run_dir, done))
        total = f"{cfg.iterations} iterations"
        if cfg.iterations != saved.iterations:
            total += f" (--iterations; its own total was {saved.iterations})"
        if done == cfg.iterations:
            if config_to_dict(cfg) != config_to_dict(saved):
                write_json(run_dir / CONFIG_FILE, config_to_dict(cfg))
            print(
                f"{run_dir} has done all its {total}: nothing to train (--iterations N "
                "continues it to a total of N)"
            )
            return run_dir
        runner = _build(cfg)
        if found is not None:
            runner.load_state(found[1])
            print(f"resuming {run_dir} after {done} of {total}, from {found[0].name}")
        else:
            phase.start(runner, cfg)
            why = (
                "none of its checkpoints is intact"
                if checkpoints(run_dir)
                else "it has no checkpoint yet"
            )
            print(f"resuming {run_dir}: {why}, so it starts from its beginning (0 of {total})")
        if config_to_dict(cfg) != config_to_dict(saved):
            write_json(run_dir / CONFIG_FILE, config_to_dict(cfg))
        if not (run_dir / VERSIONS_FILE).exists():
            write_json(run_dir / VERSIONS_FILE, versions())
        return _learn(cfg, runner, run_dir)


def _build(cfg: TrainConfig) -> OscarRunner:
    """The run's runner, built in the order a fresh run builds it (seed, model, env, PPO)."""
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    return build_run(cfg).runner(cfg, log_dir=str(cfg.run_dir))


def _learn(cfg: TrainConfig, runner: OscarRunner, run_dir: Path) -> Path:
    """Train to the run's total; print the summary; on Ctrl-C, an `Interrupted` that says how
    to continue."""
    start = time.time()
    again = resume_command(cfg, run_dir)
    try:
        finished = runner.learn_until(cfg.iterations)
    except KeyboardInterrupt:
        saved = checkpoints(run_dir)
        kept = (
            f"the latest checkpoint is {saved[-1]}"
            if saved
            else "no checkpoint yet, the run starts again from its beginning"
        )
        raise Interrupted(
            f"interrupted during iteration {runner.current_learning_iteration}: "
            f"{kept}; continue with: {again}"
        ) from None
    summarize(run_dir, runner, time.time() - start)
    if not finished:
        last = runner.iterations_done - 1
        raise Interrupted(
            f"stopped after iteration {last} (saved: {run_dir / f'model_{last}.pt'}); "
            f"continue with: {again}"
        )
    return run_dir


def _check_fresh(cfg: TrainConfig, run_dir: Path) -> None:
    """A RunError unless a new run may start in `run_dir` (`is_fresh`), naming the command
    that continues the run there."""
    if is_fresh(run_dir):
        return
    if not (run_dir / CONFIG_FILE).is_file():
        raise RunError(
            f"run directory {run_dir} exists and is not a run directory: pass another --run-dir"
        )
    try:
        existing = load_config(run_dir)
    except RunError:
        existing = cfg
    raise RunError(
        f"run directory {run_dir} exists: pass --resume to continue it "
        f"(`{resume_command(existing, run_dir)}`), or another --run-dir"
    )


def _with_field(cfg: Any, field: str, value: Any) -> Any:
    """A copy of a config with the dotted field set to `value`."""
    head, _, rest = field.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: _with_field(getattr(cfg, head), rest, value)})


def _same(field: str, given: Any, have: Any) -> bool:
    """Whether a given setting is the run's (paths compared as the files they name)."""
    if field in ("pretrained", "init_from") and given is not None and have is not None:
        return os.path.realpath(given) == os.path.realpath(have)
    return given == have


def summarize(run_dir: Path, runner: OscarRunner, seconds: float) -> dict[str, Any]:
    """Print and return the end-of-run summary (the last iteration's record)."""
    last = runner.records[-1] if runner.records else {}
    lines = [
        f"run {run_dir}: {runner.iterations_done} iterations, {seconds / 60:.1f} min this session"
    ]
    metrics = [m.record_key for m in task_metrics().values()]  # every task's headline metric
    for key in (
        "env_steps",
        "mean_return",
        *metrics,
        "model/H_rel_err",
        "model/gravity_err_nm",
        "steps_per_s",
    ):
        if key in last:
            lines.append(f"  {key:>28}: {last[key]:.4g}")
    saved = checkpoints(run_dir)
    lines.append(f"  checkpoint: {saved[-1] if saved else 'none'}")
    print("\n".join(lines))
    return last


__all__ = [
    "OscarRunner",
    "RunSetup",
    "build_run",
    "check_config",
    "resume_run",
    "summarize",
    "train",
]
