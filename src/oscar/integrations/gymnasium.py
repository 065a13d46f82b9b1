"""Every task as a Gymnasium vector env: `gymnasium.make_vec("oscar/Trace-v0", ...)`.

Importing this module registers one id per task of `oscar.tasks.task_names()` (`env_ids()`):
`oscar/Pretrain-v0`, `oscar/Trace-v0`, `oscar/Push-v0` and `oscar/Pour-v0`. The distribution,
controller, seed, device, backend and dynamics source are keyword arguments of `make_vec`:

    import gymnasium
    import oscar.integrations.gymnasium  # registers the ids
    env = gymnasium.make_vec("oscar/Trace-v0", num_envs=64, distribution="zero_shot",
                             controller="osc", seed=0)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(actions)  # (64, 18) in [-1, 1]

(`gymnasium.make_vec("oscar.integrations.gymnasium:oscar/Trace-v0", ...)` imports the module
itself.) The ids have a `vector_entry_point` only: one `TaskEnv` steps the whole batch, so there
is no single-env `gymnasium.make` entry and Gymnasium's sync/async vectorizers do not apply.
Registration happens on import rather than through a `gymnasium.envs` entry point in the
package metadata: an entry point would import oscar (torch, MuJoCo, rsl_rl) whenever anything
installed beside it imports gymnasium.

`TaskVectorEnv` wraps the project's env (`oscar.tasks.make_env`): its step is `TaskEnv.step`,
unchanged, the same numbers as `oscar train` and `oscar eval` see for the same seed and actions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from oscar.controllers import controller_names
from oscar.errors import UserError
from oscar.tasks import EnvConfig, TaskEnv, distributions, make_env, task_names
from oscar.tasks.episodes import METRIC_PREFIX

ENTRY_POINT = f"{__name__}:TaskVectorEnv"
"""The `vector_entry_point` of every registered id."""

OBSERVATION_GROUPS = ("policy", "critic")
"""The `TaskEnv` observation groups an observation holds: the policy's (frame-stacked task
terms) and the critic's (the same plus the randomized parameters, when the env's
`privileged_critic`); the `dynamics` group (OSCAR's learner samples) is left out."""

_OWN_ARGUMENTS = ("num_envs", "controller", "seed", "device", "backend")
"""The `EnvConfig` fields that are keyword arguments of their own."""


def env_id(task: str) -> str:
    """The Gymnasium id of a task of `oscar.tasks.task_names()`: `oscar/<Task>-v0`."""
    _check_choice("task", task, task_names())
    return f"oscar/{task.capitalize()}-v0"


def env_ids() -> list[str]:
    """The Gymnasium ids of every task, in `task_names()` order."""
    return [env_id(task) for task in task_names()]


def register_envs() -> None:
    """Register every task's id with Gymnasium (ids already registered are left as they are)."""
    for task in task_names():
        if env_id(task) not in gymnasium.registry:
            gymnasium.register(env_id(task), vector_entry_point=ENTRY_POINT, kwargs={"task": task})


class TaskVectorEnv(VectorEnv):
    """A batch of one task's envs, one distribution and one controller, as a Gymnasium
    `VectorEnv` over the project's `TaskEnv` (built by `oscar.tasks.make_env`, kept as
    `task_env`).

    Tensors: observations, rewards, the terminated and truncated flags and the infos' values are
    torch tensors on the env's `device` (the backend's: the CPU, or the GPU with
    `backend="warp"`); nothing is copied to NumPy. Actions may be a tensor on any device or
    anything `torch.as_tensor` takes (a NumPy array from `action_space.sample()`).

    Spaces: `single_action_space` is `Box(-1, 1, (A,), float32)`, the controller's normalized
    command (A = 18 for the OSC family; the controller clips a command outside it);
    `single_observation_space` a `Dict` of float32 `Box`es
    in [-obs_clip, obs_clip], one per group of `OBSERVATION_GROUPS` (observations are clipped
    there by the env); `action_space` and `observation_space` are their batches of `num_envs`
    (`gymnasium.vector.utils.batch_space`).

    Auto-reset: same-step (`metadata["autoreset_mode"]` is `AutoresetMode.SAME_STEP`). An env
    whose episode ends in a step is reset inside that step (`TaskEnv` does it), and the step
    returns the first observation of its next episode with the reward and flags of the episode's
    last step. `terminated` is an env reset because its simulation diverged (its reward that
    step is 0); `truncated` is the time limit (`extras["time_outs"]`); never both.

    Infos, every step: `info["log"]`, the step's `extras["log"]` (mean reward terms, diverged
    count, dynamics-sample flags; `Metric/<name>` holds the finished episodes' metrics, one per
    finished env in index order). In a step where some env finished, also `info["final_info"]`
    with `info["_final_info"]` (N,) bool, the envs that finished: for every finished env its
    episode's `episode_return` (undiscounted sum of rewards), `episode_length` (steps) and the
    task's metrics (`tracking_error_mm`, ...), each (N,) with zeros where no episode ended and a
    mask `_<name>` as Gymnasium's vector infos have. There is no `info["final_obs"]`: `TaskEnv`
    forms a step's observations after resetting the finished envs, so an episode's last
    observation is never computed (rsl_rl bootstraps a time-out from the value of the step's own
    observation; skrl's `time_limit_bootstrap` from the reset one).

    Reset: the envs are reset when built, from `seed`; `reset()` returns those observations, as
    does `reset(seed=seed)` before any step. Any other `reset` rebuilds the task env with the
    given seed, or with the next draw of `np_random` (seeded by the last seed given) when there
    is none: `reset(seed=s)` then yields the episodes of `make_env(task, distribution,
    EnvConfig(seed=s, ...))`, geometry drawn at build time (push's puck sizes) included. A
    rebuilt env is a new `task_env`.

    Not here: OSCAR's online dynamics learning (the env runs the controller on the dynamics
    source it is given: MuJoCo's model for osc, a fixed learned model for oscar; training the
    model beside PPO is `oscar train`'s `OscarPPO`), and rendering (`oscar.sim.render`).
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        task: str,
        num_envs: int = 1,
        distribution: str = "train",
        controller: str = "osc",
        seed: int = 0,
        device: str | None = None,
        backend: str = "cpu",
        dynamics: Any = None,
        **env_options: Any,
    ):
        """Check every argument, then build the task env (`oscar.tasks.make_env`).

        Args:
          task: one of `oscar.tasks.task_names()` (each registered id passes its own).
          num_envs: parallel envs N.
          distribution: one of `oscar.tasks.distributions(task)`.
          controller: one of `oscar.controllers.controller_names()`.
          seed: the seed of the env's random draws (`EnvConfig.seed`) and of `np_random`.
          device: the backend's device ("cpu", "cuda", "cuda:<index>"), None for its default.
          backend: the simulator backend, "cpu" (threaded C MuJoCo) or "warp" (MuJoCo Warp).
          dynamics: the dynamics source of a controller that reads a model (oscar, osc_nominal):
            "oracle" (MuJoCo's true model), "nominal" (the bare Panda's), a learned
            `oscar.dynamics.DynamicsModel` on the env's device, or None for the controller's
            default (see `TaskEnv`).
          **env_options: any other `EnvConfig` field (substeps, frame_stack, nthread, ...).

        Raises:
          UserError: an unknown task, distribution, controller or option, naming the valid ones.
        """
        _check_choice("task", task, task_names())
        self._id = env_id(task)
        _check_choice("distribution", distribution, distributions(task), self._id)
        _check_choice("controller", controller, controller_names(), self._id)
        fields = [f.name for f in dataclasses.fields(EnvConfig) if f.name not in _OWN_ARGUMENTS]
        unknown = sorted(set(env_options) - set(fields))
        if unknown:
            raise UserError(
                f"unknown option {unknown[0]!r} of {self._id}; valid: task, num_envs, "
                f"distribution, controller, seed, device, backend, dynamics and the EnvConfig "
                f"fields {fields}"
            )
        self._task = task
        self._distribution = distribution
        self._dynamics = dynamics
        self._env_cfg = EnvConfig(
            num_envs=num_envs,
            controller=controller,
            seed=seed,
            device=device,
            backend=backend,
            **env_options,
        )
        self.task_env: TaskEnv = make_env(task, distribution, self._env_cfg, dynamics)
        """The project's env, which every step runs through (rebuilt by a seeded `reset`)."""
        self.num_envs = self.task_env.num_envs
        self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._start_episodes(seed)

        obs = self.task_env.get_observations()
        clip = self._env_cfg.obs_clip
        self.single_observation_space = spaces.Dict(
            {
                group: spaces.Box(-clip, clip, (obs[group].shape[1],), np.float32)
                for group in OBSERVATION_GROUPS
            }
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.task_env.num_actions,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def device(self) -> torch.device:
        """The device of every tensor the env takes and returns (the backend's)."""
        return self.task_env.device

    @property
    def episode_length(self) -> int:
        """Policy steps per episode: the time limit of the task's distribution."""
        return int(self.task_env.max_episode_length)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Reset every env (see the class docstring: a rebuild unless the envs are as built).

        Returns:
          The observations, a dict of (N, d) float32 tensors per group, and an empty info.

        Raises:
          UserError: any `options` (the env takes none).
        """
        if options:
            raise UserError(f"{self._id} takes no reset options, got {sorted(options)}")
        super().reset(seed=seed)  # seeds np_random
        if not (self._fresh and seed in (None, self._built_seed)):
            next_seed = seed if seed is not None else int(self.np_random.integers(2**31))
            self.task_env.close()
            cfg = dataclasses.replace(self._env_cfg, seed=next_seed)
            self.task_env = make_env(self._task, self._distribution, cfg, self._dynamics)
            self._start_episodes(next_seed)
        obs = self.task_env.get_observations()
        return {group: obs[group].clone() for group in OBSERVATION_GROUPS}, {}

    def step(
        self, actions: Any
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """One policy step of every env: `TaskEnv.step`, its outputs in Gymnasium's terms.

        Args:
          actions: (N, A) normalized commands in [-1, 1].

        Returns:
          observations (a dict of (N, d) float32 per group), rewards (N,) float32, terminated
          (N,) bool, truncated (N,) bool, infos (see the class docstring), all on `device`.
        """
        env = self.task_env
        actions = torch.as_tensor(actions, dtype=torch.float32, device=env.device)
        obs, reward, dones, extras = env.step(actions)
        self._fresh = False
        truncated = extras["time_outs"]
        terminated = dones & ~truncated
        self._returns += reward
        self._lengths += 1
        infos: dict[str, Any] = {"log": extras["log"]}
        done_ids = dones.nonzero().squeeze(-1)
        if done_ids.numel():
            infos["final_info"] = self._final_info(dones, done_ids, extras["log"])
            infos["_final_info"] = dones
            self._returns[done_ids] = 0.0
            self._lengths[done_ids] = 0
        return {g: obs[g] for g in OBSERVATION_GROUPS}, reward, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Close the task env."""
        self.task_env.close()

    def _start_episodes(self, seed: int) -> None:
        """Bookkeeping of a task env just built from `seed`: no step taken, no reward summed."""
        self._fresh = True
        self._built_seed = seed
        self._returns = torch.zeros(self.num_envs, device=self.device)
        self._lengths = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def _final_info(
        self, dones: torch.Tensor, done_ids: torch.Tensor, log: dict[str, Any]
    ) -> dict[str, torch.Tensor]:
        """The finished envs' episode return, length and metrics, each (N,) with its mask."""
        info = {
            "episode_return": torch.where(dones, self._returns, 0.0),
            "episode_length": torch.where(dones, self._lengths, 0),
        }
        for key, value in log.items():
            if key.startswith(METRIC_PREFIX):  # (n,) values of done_ids, in index order
                full = torch.zeros(self.num_envs, dtype=value.dtype, device=self.device)
                full[done_ids] = value
                info[key[len(METRIC_PREFIX) :]] = full
        return {**info, **{f"_{key}": dones for key in info}}


def _check_choice(what: str, value: Any, valid: Iterable[Any], where: str = "") -> None:
    """Raise a `UserError` naming `value` and the valid choices unless it is one of them."""
    valid = list(valid)
    if value not in valid:
        of = f" of {where}" if where else ""
        raise UserError(f"unknown {what} {value!r}{of}; valid: {valid}")


register_envs()
