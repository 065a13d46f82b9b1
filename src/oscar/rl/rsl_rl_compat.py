"""What OSCAR needs of rsl_rl that its extension points do not give, for each supported release.

OSCAR's PPO goes through rsl_rl's extension points (`oscar.rl.ppo`: the algorithm class the
runner config names, its `construct_algorithm`, the rollout storage's minibatch generator). The
rest is here, in one place, for the releases of `SUPPORTED` (`check_version`):

- the logger: `OnPolicyRunner.__init__` builds rsl_rl's `Logger` by name, with no option for
  another class, and the logger is the one object that sees each iteration's times and
  losses. `install_logger` replaces the runner's logger, once the runner is built, by a
  `RecordingLogger` built with the same arguments: rsl_rl's logging, and then the iteration
  handed to a callback as an `Iteration` (the same fields on every release). Its
  `state_dict` (what the records of the iterations to come depend on) has one layout on
  every release, so that a checkpoint resumes on another.
- stopping: rsl_rl's `learn` has no way to end before its count of iterations; the callback
  raises `StopLearning` to leave it (`oscar.rl.runner.OscarRunner` catches it).
- printing: rsl_rl prints its block per iteration and its git-diff banner from the logger;
  `RecordingLogger` passes them to the terminal only under --verbose
  (`oscar.rl.progress.rsl_rl_block`, also around the runner's construction, which prints the
  observation sets and model dumps).

What differs between the releases (read here only):

    rsl_rl 5.5                                 rsl_rl 6.1
    Logger.log(..., learning_rate=, ...)       Logger.log(..., stats_dict=)
    rewbuffer, lenbuffer, cur_reward_sum       step_buffers, length_buffer, cur_step_sums
    PPO.update() -> losses                     PPO.update() -> (losses, statistics)
    current_learning_iteration: the next       the last one done (None before the first)
      iteration `learn` runs
    losses["entropy"]: the mean entropy        the entropy loss (the mean entropy's negative)
"""

from __future__ import annotations

import importlib.metadata
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from rsl_rl.utils.logger import Logger

from oscar.errors import UserError
from oscar.rl.progress import rsl_rl_block

SUPPORTED = ">=5.5.1,<6.2"
"""The rsl-rl-lib releases OSCAR runs on (pyproject.toml's requirement): those its tests pass on,
5.5.1 to 6.1.0. 5.5.0's W&B writer passes wandb a setting that wandb 0.31 refuses; 5.4 and
older update the observation normalizers at every env step, not once per update (another
algorithm)."""

_LOWEST, _BELOW = (5, 5, 1), (6, 2)
"""`SUPPORTED` as release tuples: the lowest supported, the first one above."""

_REWARD = "Training/mean_reward"
"""rsl_rl 6's step-statistic key of the reward (its episode returns)."""


def installed_version() -> str:
    """The installed rsl-rl-lib's version string."""
    return importlib.metadata.version("rsl-rl-lib")


def _release(version: str) -> tuple[int, ...]:
    """The numeric release of a version string ("6.1.0rc1" -> (6, 1, 0))."""
    match = re.match(r"\d+(\.\d+)*", version)
    return tuple(int(p) for p in match.group(0).split(".")) if match else ()


def check_version(version: str | None = None) -> None:
    """A UserError unless `version` (None: the installed rsl-rl-lib's) is in `SUPPORTED`."""
    version = installed_version() if version is None else version
    if not _LOWEST <= _release(version) < _BELOW:
        raise UserError(
            f"rsl-rl-lib {version} is installed; oscar runs on rsl-rl-lib{SUPPORTED}: "
            f"pip install 'rsl-rl-lib{SUPPORTED}'"
        )


def _since_6(version: str | None = None) -> bool:
    """Whether `version` (None: the installed rsl-rl-lib's) is a 6.x release."""
    return _release(installed_version() if version is None else version) >= (6,)


def mean_entropy(logged: float, version: str) -> float:
    """The policy's mean entropy H (nats, summed over the action's dims) from a record's
    `loss/entropy` as rsl_rl `version` logged it (a run's versions.json): 5.5 logs H itself,
    6.x the entropy loss -H (the module docstring)."""
    return -logged if _since_6(version) else logged


def loss_dict(result: dict[str, float] | tuple[dict[str, float], dict[str, float]]) -> dict:
    """The losses of what `PPO.update` returns (the dict itself, which a caller may extend)."""
    return result if isinstance(result, dict) else result[0]


def set_iterations_done(runner: Any, done: int) -> None:
    """Make the runner's next `learn` start at iteration `done` (0: the first)."""
    if _since_6():
        runner.current_learning_iteration = done - 1 if done > 0 else None
    else:
        runner.current_learning_iteration = done


class StopLearning(Exception):
    """Raised from the logger's callback to leave rsl_rl's `learn` after an iteration."""


@dataclass
class Iteration:
    """One iteration as rsl_rl's runner logs it."""

    it: int
    """The iteration (from 0, counted over the whole run)."""
    start_it: int
    """The first iteration of this `learn`."""
    total_it: int
    """The iteration this `learn` stops before."""
    collect_s: float
    """Seconds of the rollout."""
    learn_s: float
    """Seconds of the returns and the update."""
    losses: dict[str, float]
    """The update's mean losses (`PPO.update`'s)."""
    learning_rate: float
    """PPO's learning rate after the update."""
    episode: dict[str, float]
    """Each episode metric (the env's extras["episode"] or ["log"]) averaged over this
    iteration's reports (only while the logger has a writer)."""
    mean_return: float | None
    """The mean return of the last 100 episodes ended, None before the first (only while the
    logger has a writer)."""


class RecordingLogger(Logger):
    """rsl_rl's logger, which after logging an iteration as rsl_rl does hands it to
    `on_iteration`; what rsl_rl prints only under --verbose (the module docstring)."""

    def __init__(self, *args: Any, on_iteration: Callable[[Iteration], None], **kwargs: Any):
        """rsl_rl's `Logger` arguments; `on_iteration(iteration)` after each iteration's log."""
        super().__init__(*args, **kwargs)
        self.on_iteration = on_iteration

    def init_logging_writer(self) -> None:
        """rsl_rl's: build the writer and store the git state (`git/<repo>.diff`)."""
        with rsl_rl_block():
            super().init_logging_writer()

    def log(self, **kwargs: Any) -> None:
        """rsl_rl's log of an iteration (its arguments), then `on_iteration`."""
        episode = self._episode_means()  # before rsl_rl's log, which clears the reports
        with rsl_rl_block():  # its block on the terminal only under --verbose
            super().log(**kwargs)
        returns = self._buffers()[0]
        if "learning_rate" in kwargs:  # 5.5
            lr = kwargs["learning_rate"]
        else:  # 6.1
            lr = kwargs["stats_dict"]["Optimizer/learning_rate"]
        self.on_iteration(
            Iteration(
                it=kwargs["it"],
                start_it=kwargs["start_it"],
                total_it=kwargs["total_it"],
                collect_s=kwargs["collect_time"],
                learn_s=kwargs["learn_time"],
                losses=kwargs["loss_dict"],
                learning_rate=lr,
                episode=episode,
                mean_return=sum(returns) / len(returns) if returns else None,
            )
        )

    def flush(self) -> None:
        """Write the events logged so far to the disk."""
        if self.writer is not None and hasattr(self.writer, "flush"):
            self.writer.flush()

    def state_dict(self) -> dict[str, Any]:
        """What the records of the iterations to come depend on: the returns and lengths of
        the last episodes, the running episodes' sums, the step and time totals (5.5's
        names on every release)."""
        returns, lengths, running = self._buffers()
        return {
            "rewbuffer": list(returns),
            "lenbuffer": list(lengths),
            "cur_reward_sum": running.clone(),
            "cur_episode_length": self.cur_episode_length.clone(),
            "tot_timesteps": self.tot_timesteps,
            "tot_time": self.tot_time,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict` (of a logger of as many envs)."""
        returns, lengths, running = self._buffers()
        for buffer, values in ((returns, state["rewbuffer"]), (lengths, state["lenbuffer"])):
            buffer.clear()
            buffer.extend(values)
        running.copy_(state["cur_reward_sum"])
        self.cur_episode_length.copy_(state["cur_episode_length"])
        self.tot_timesteps, self.tot_time = state["tot_timesteps"], state["tot_time"]

    def _buffers(self) -> tuple[deque, deque, torch.Tensor]:
        """The returns and lengths of the last episodes ended, and the running episodes'
        return sums (num_envs,)."""
        if not hasattr(self, "step_buffers"):  # 5.5
            return self.rewbuffer, self.lenbuffer, self.cur_reward_sum
        self._flush_pending_sums()  # 6.1 moves ended episodes to the buffers when it logs
        if _REWARD not in self.cur_step_sums:  # 6.1 makes them at the first env step
            with torch.inference_mode(False):
                self.cur_step_sums[_REWARD] = torch.zeros(self.num_envs, device=self.device)
            self.step_buffers[_REWARD] = deque(maxlen=100)
        return self.step_buffers[_REWARD], self.length_buffer, self.cur_step_sums[_REWARD]

    def _episode_means(self) -> dict[str, float]:
        means: dict[str, float] = {}
        for key in dict.fromkeys(k for info in self.ep_extras for k in info):
            values = [
                torch.as_tensor(info[key]).reshape(-1).float()
                for info in self.ep_extras
                if key in info
            ]
            if values:
                means[key] = torch.cat(values).mean().item()
        return means


def install_logger(runner: Any, on_iteration: Callable[[Iteration], None]) -> RecordingLogger:
    """Replace a just-built `OnPolicyRunner`'s logger by a `RecordingLogger` built with the same
    arguments as rsl_rl builds its own (the module docstring); returns it."""
    runner.logger = RecordingLogger(
        log_dir=runner.logger.log_dir,
        cfg=runner.cfg,
        env_cfg=runner.env.cfg,
        num_envs=runner.env.num_envs,
        is_distributed=runner.is_distributed,
        gpu_world_size=runner.gpu_world_size,
        gpu_global_rank=runner.gpu_global_rank,
        device=runner.device,
        on_iteration=on_iteration,
    )
    return runner.logger


__all__ = [
    "SUPPORTED",
    "Iteration",
    "RecordingLogger",
    "StopLearning",
    "check_version",
    "install_logger",
    "installed_version",
    "loss_dict",
    "set_iterations_done",
]
