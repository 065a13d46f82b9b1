"""The batched task environment: the one place where a policy step happens.

`TaskEnv` owns the simulator backend, the controller, the observation, reward and reset logic,
and implements rsl_rl 5.5's `VecEnv` contract: `get_observations()` returns a TensorDict with the
groups `policy`, `critic` and `dynamics`; `step(actions)` returns (obs, rewards (N,), dones (N,),
extras) with `extras["time_outs"]` and `extras["log"]`; finished envs reset themselves inside
`step` (the runner never calls `reset`).

One policy step (`step`), as data:

1. The policy's normalized command (N, A) in [-1, 1] goes to the controller (`set_command`).
2. The controller returns joint torques (N, 7), or joint targets for the position-servo family,
   from the state and the dynamics source (MuJoCo's true model for the baselines, the learned
   model conditioned on the history window for OSCAR), once per policy step.
3. The backend steps `substeps` physics steps with them held (the original's timing).
4. The joint-acceleration estimate and the state-action history are updated; the task advances
   its own state (goals, bookkeeping) and computes named reward terms against the goal the
   action was chosen for.
5. Envs at their time limit (time-outs) or that diverged (terminations) record their episode
   metrics and are reset: arm pose with noise, joint-parameter randomization from the task's
   named distribution, the task's own reset, controller, history and frame stack.
6. Observations are assembled: per-frame task terms, frame-stacked (oldest first, zeros after a
   reset), clipped; the critic also sees privileged terms; the `dynamics` group carries the
   sample the dynamics learner trains on (q, qd, qdd estimate, applied torque, valid, the
   history window at the step's start, and whether an arm joint's limit or an arm-world
   contact acted in the step, the backend's validity flags: `oscar.dynamics.sample.
   DynamicsSample`, as its flat row), so PPO's storage keeps it with each transition; the
   step's log has the fractions of its samples with each flag (`masked_fractions`).

Subclasses (one per task) implement the scene and the task hooks marked below. The
constructor builds the controller, the scene (`_build_scene`), the backend and the dynamics
source, then calls `_allocate` (the task's buffers, with the backend at hand) and resets every
env. A checkpoint (`state_dict`) holds the attributes each part declares in its
`checkpoint_state` (`oscar.tasks.checkpoint`).
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, get_args

import mujoco
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from oscar.controllers import GRAVITY_MODELS, GravityModel, RobotState, make_controller
from oscar.controllers import default_config as default_controller_config
from oscar.controllers.base import Controller
from oscar.dynamics.acceleration import AccelerationEstimator
from oscar.dynamics.extrinsics import DEFAULT_HISTORY_LENGTH, HistoryBuffer
from oscar.dynamics.sample import DynamicsSample
from oscar.robot.panda import (
    DEFAULT_QPOS,
    JOINT_LOWER,
    JOINT_UPPER,
    TORQUE_LIMIT,
    PandaConfig,
    set_gravcomp,
)
from oscar.sim.backend import SimBackend
from oscar.sim.randomization import JointRandomization, apply_joint_randomization
from oscar.sim.registry import backend_device, make_backend
from oscar.tasks.checkpoint import load_state, save_state
from oscar.tasks.dynamics_source import (
    DynamicsRequest,
    StepDynamics,
    make_dynamics_source,
    resolve_dynamics_source,
)

SampleState = Literal["end", "midpoint"]
"""Which state a dynamics sample holds (`EnvConfig.sample_state`)."""
SAMPLE_STATES: tuple[str, ...] = get_args(SampleState)
"""The valid `EnvConfig.sample_state` values (`SampleState`'s)."""


@dataclass
class EnvConfig:
    """What every task env shares: size, controller, timing, observation processing."""

    num_envs: int = 64
    """Number of parallel envs N."""
    controller: str = "osc"
    """Controller name (`oscar.controllers.controller_names()`)."""
    controller_config: Any = None
    """The controller's config dataclass; the named variant's default (with the task's default
    pose as the OSC posture) if None."""
    substeps: int = 4
    """Physics steps per policy step (4 x 5 ms = 20 ms, 50 Hz)."""
    frame_stack: int = 3
    """Frames of task observations stacked for the policy (the original's 3)."""
    obs_clip: float = 5.0
    """Observations are clipped to +- this before the policy's normalizer (the original's 5)."""
    history_length: int = DEFAULT_HISTORY_LENGTH
    """Steps of [cos q, sin q, qd, tau / tau_max] in the dynamics history window."""
    accel_smoothing: float = 1.0
    """Weight of the new finite difference in the joint-acceleration estimate (the dynamics
    target): 1 is the plain difference (qd_t - qd_{t-1}) / dt, the exact mean acceleration over
    the held-torque step; the original's EMA is 0.5, whose lag raises the torque error floor a
    model can reach (docs/results/notes.md, "The acceleration target")."""
    reset_noise: float = 0.25
    """rad uniform noise on every joint of the default pose at reset (clipped to the limits)."""
    privileged_critic: bool = True
    """Give the critic the randomized parameters (log joint friction, damping, armature, inertia
    offset, and the task's own) on top of the policy observations."""
    seed: int = 0
    """Seed of every random draw of the env (resets, randomization, paths)."""
    backend: str = "cpu"
    """Simulator backend (`oscar.sim.backend_names()`): cpu (threaded C MuJoCo) or warp (MuJoCo
    Warp); the env's tensors, its controller and its history live on the backend's device."""
    device: str | None = None
    """Device of the backend ("cpu", "cuda", "cuda:<index>"; `oscar.sim.backend_device`); None:
    the backend's default (cpu: the CPU; warp: the GPU where there is one, else Warp's CPU
    device)."""
    nthread: int = 0
    """Physics threads of the cpu backend, 0 for all CPUs."""
    baseline_gravity: GravityModel = "links"
    """Whose gravity the torque baselines (osc, osc_fixed, joint_torque) compensate when the
    env builds their named variant (`controller_config` None): the arm's links alone, as the
    paper gives them, or MuJoCo's exact gravity of the arm and its payload
    (`oscar.controllers.GravityModel`)."""
    sample_state: SampleState = "end"
    """The joint state q, qd each dynamics sample holds beside the step's acceleration estimate
    and its held torque: "end", the state at the step's end, or "midpoint", the means of the
    step's start and end q and qd. With `accel_smoothing` 1 the estimate is the finite
    difference of qd over the step, its mean acceleration, which belongs to the midpoint (to
    second order in the step) rather than to the end, half a step later (docs/results/notes.md,
    "What limits the base's H error")."""
    flag_payload_contacts: bool = False
    """Count the scene's payloads (`Scene.payload_bodies`: the pitcher, the pusher weight) as
    the arm's for the dynamics samples' `arm_world_contact` flag, so that a step in which a
    payload touched the static world (the table, a platform, a tile) is flagged like one in
    which a link did: the surface's force is then in the applied torque, and no rigid-body
    model of the arm and its payload contains it. False: the payloads' contacts are the task's
    own and flag nothing (`oscar.sim.scene.validity_bodies`), as the original learns from every
    sample. Only which samples are flagged depends on it, not the physics."""


@dataclass
class TaskConfig:
    """What a task distribution sets; each task subclasses it with its own fields."""

    name: str = ""
    """Task name (registry key)."""
    distribution: str = "train"
    """Distribution name: "train", "zero_shot", "finetune" (or "pretrain")."""
    episode_length: int = 600
    """Policy steps per episode (time limit)."""
    default_qpos: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_QPOS["trace"]))
    """(7,) rad the task's default arm pose: reset centre and OSC posture."""
    joints: JointRandomization = field(default_factory=JointRandomization)
    """Ranges of the randomized joint parameters."""


@dataclass
class Scene:
    """What a task's scene builder returns."""

    spec: mujoco.MjSpec
    """The scene (the Panda built by `build_panda` plus the task's bodies)."""
    ee_site: str
    """The end-effector site the controller drives and the task measures."""
    contact_bodies: tuple[str, ...] = ()
    """Bodies whose contact forces the task reads."""
    payload_bodies: tuple[str, ...] = ()
    """Bodies welded to the arm that belong to the task (the pitcher, the pusher weight): their
    contacts do not flag the dynamics samples (`oscar.sim.scene.validity_bodies`) unless the
    env's `EnvConfig.flag_payload_contacts` says so."""


def env_device(cfg: EnvConfig) -> torch.device:
    """The device an env of `cfg` lives on: its backend's (`oscar.sim.backend_device`), known
    before the env is built (a learned model is moved there first).

    Raises:
      ValueError: an unknown backend or device, or a device the backend cannot run on.
    """
    return backend_device(cfg.backend, cfg.device)


class TaskEnv(VecEnv, abc.ABC):
    """Batched env of one task and distribution, with one controller (rsl_rl `VecEnv`).

    Every tensor of the env lives on `device`, the backend's: a step copies no buffer to the
    host. It reads back only a few flags (whether any env finished and which, to reset them;
    whether the controller has envs to initialize; the warp backend's divergence flag). Random
    draws are made on the CPU, from `generator`, and moved to the device, so that an env draws
    the same numbers on every backend and device (those of resets, at resets only)."""

    checkpoint_state: ClassVar[tuple[str, ...]] = (
        "num_envs",
        "max_episode_length",
        "episode_length_buf",
        "default_qpos",
        "num_actions",
        "policy_dt",
        "torque_limit",
        "_frames",
        "joint_params",
        "num_diverged",
        "_obs",
    )
    """The env's attributes a checkpoint holds (`state_dict`): episode progress, the joint
    parameters drawn, the frame stack and last observations, and the sizes and constants fixed
    at construction. Each task extends it with its own (goals, draws, bookkeeping)."""

    def __init__(self, cfg: EnvConfig, task: TaskConfig, dynamics: DynamicsRequest = None):
        """Build the controller, the scene, the backend and the dynamics source, allocate the
        task's buffers (`_allocate`) and reset every env.

        Args:
          cfg: env options.
          task: the task distribution (a subclass's config).
          dynamics: the dynamics source of a controller that reads a model (oscar,
            osc_nominal): a learned model (`oscar.dynamics.DynamicsModel`), "oracle" for MuJoCo's
            true values, "nominal" for the bare Panda's (`oscar.dynamics.nominal`), or None for
            the controller's default (osc_nominal: "nominal"; an error for oscar). Ignored by the
            other controllers (`oscar.tasks.dynamics_source`).

        Raises:
          ValueError: a bad size, sample state, gravity model or dynamics source (naming the
            valid ones), checked before the scene is built.
        """
        if cfg.num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {cfg.num_envs}")
        if cfg.frame_stack < 1 or cfg.substeps < 1 or task.episode_length < 2:
            raise ValueError("frame_stack and substeps must be >= 1 and episode_length >= 2")
        if cfg.sample_state not in SAMPLE_STATES:
            raise ValueError(
                f"unknown sample_state {cfg.sample_state!r}; valid: {list(SAMPLE_STATES)}"
            )
        self.cfg = cfg
        self.task = task
        self.num_envs = cfg.num_envs
        self.max_episode_length = task.episode_length
        self.device = dev = env_device(cfg)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=dev)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        """The env's random numbers: a CPU generator, whose draws are moved to `device`."""
        self.default_qpos = torch.tensor(task.default_qpos, dtype=torch.float64, device=dev)

        ctrl_cfg = cfg.controller_config
        if ctrl_cfg is None:  # the named variant, its posture at the task's default pose
            ctrl_cfg = default_controller_config(cfg.controller)
            fields = {f.name for f in dataclasses.fields(ctrl_cfg)}
            if "rest_qpos" in fields:
                ctrl_cfg = dataclasses.replace(ctrl_cfg, rest_qpos=tuple(task.default_qpos))
            if cfg.baseline_gravity not in GRAVITY_MODELS:
                raise ValueError(
                    f"unknown baseline_gravity {cfg.baseline_gravity!r}; valid: "
                    f"{list(GRAVITY_MODELS)}"
                )
            if "gravity" in fields:
                ctrl_cfg = dataclasses.replace(ctrl_cfg, gravity=cfg.baseline_gravity)
        self.controller: Controller = make_controller(
            cfg.controller, ctrl_cfg, self.num_envs, device=dev
        )
        self.num_actions = self.controller.command_dim
        source = resolve_dynamics_source(
            cfg.controller, self.controller.uses_dynamics_model, dynamics, dev
        )

        panda = PandaConfig(
            actuation="torque" if self.controller.output == "torque" else "position",
            gravcomp=self.controller.gravcomp,
        )
        scene = self._build_scene(panda)
        if self.controller.gravcomp:
            set_gravcomp(scene.spec)
        self.backend: SimBackend = make_backend(
            cfg.backend,
            scene.spec,
            self.num_envs,
            device=dev,
            ee_site=scene.ee_site,
            contact_bodies=scene.contact_bodies,
            payload_bodies=() if cfg.flag_payload_contacts else scene.payload_bodies,
            home_qpos=np.asarray(task.default_qpos),
            nthread=cfg.nthread,
        )
        self.policy_dt = cfg.substeps * self.backend.timestep
        self.dynamics: StepDynamics | None = None
        """The source of the M, c and g the controller reads (None: it reads none)."""
        if source is not None:
            self.dynamics = make_dynamics_source(
                source, self.backend, cfg.history_length, nthread=cfg.nthread
            )
        self.torque_limit = torch.from_numpy(TORQUE_LIMIT).to(dev)
        self.history = HistoryBuffer(self.num_envs, cfg.history_length, TORQUE_LIMIT, device=dev)
        self.accel = AccelerationEstimator(
            self.num_envs, 7, dt=self.policy_dt, smoothing=cfg.accel_smoothing, device=dev
        )
        self._frames: torch.Tensor | None = None  # (N, F, D) stacked task observations
        self.joint_params = {
            "friction": torch.zeros(self.num_envs, 7, dtype=torch.float64, device=dev),
            "damping": torch.zeros(self.num_envs, 7, dtype=torch.float64, device=dev),
            "armature": torch.zeros(self.num_envs, 7, dtype=torch.float64, device=dev),
            "inertia_offset": torch.zeros(self.num_envs, dtype=torch.float64, device=dev),
        }
        self.dynamics_sample = DynamicsSample.zeros(
            self.num_envs, cfg.history_length, 7, device=self.device
        )
        """The last step's dynamics sample (all zeros, invalid, before the first step)."""
        self.num_diverged = 0
        """Envs reset because their simulation diverged, since construction."""
        self._allocate()
        self._reset_envs(torch.arange(self.num_envs, device=dev))
        self._obs = self._observations()

    # -- task hooks ---------------------------------------------------------------------------
    @abc.abstractmethod
    def _build_scene(self, panda: PandaConfig) -> Scene:
        """The task's scene, on a Panda built with `panda` (actuation matching the controller;
        the builder leaves it as it is)."""

    @abc.abstractmethod
    def _allocate(self) -> None:
        """Create the task's buffers on `device` and read what it needs from the backend's model
        (ids, addresses); called once by the constructor, after the backend, the controller and
        the base's buffers exist and before the first reset."""

    @abc.abstractmethod
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        """Sample the task's parameters for `env_ids` and place its objects; the arm is already
        reset (its views are current) and the joint randomization committed. A task that writes
        model parameters calls `self.backend.commit_model(env_ids)` after its writes, before it
        calls the backend's `forward`, `set_free_body` or `reset` (the backend's ordering rule)."""

    @abc.abstractmethod
    def _advance(self) -> None:
        """Called after physics, before rewards: update the task's state (e.g. goals)."""

    @abc.abstractmethod
    def _task_observations(self) -> dict[str, torch.Tensor]:
        """Named per-frame observation terms, each (N, d), in a fixed order."""

    def _privileged_observations(self) -> dict[str, torch.Tensor]:
        """Named terms only the critic sees, each (N, d); the task's randomized parameters."""
        return {}

    @abc.abstractmethod
    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(N,) reward of the step and its named terms (N,) each, for logging."""

    @abc.abstractmethod
    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """Metrics of the episodes of `env_ids` that just ended, (n,) each, logged at the end."""

    def episode_parameters(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """The parameters drawn for the episodes now under way in `env_ids` (n,), by name,
        (n, ...) each, copies on `device`: the randomized joint parameters (`joint_params`:
        friction (n, 7) N m, damping (n, 7) N m s/rad, armature (n, 7) kg m^2, inertia_offset
        (n,) kg m^2), and what the task draws at its reset (each task extends this).

        A reset inside `step` redraws them, so a caller that records an episode's parameters
        reads them before the step that ends it (`oscar.tasks.episodes.run_episodes`)."""
        return {key: value[env_ids] for key, value in self.joint_params.items()}

    # -- the policy step ----------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """One policy step for all envs (see the module docstring).

        Torch runs single-threaded inside the step: its tensors are small, and its OpenMP
        workers would otherwise spin on the cores MuJoCo's batch threads are stepping on
        (docs/results/notes.md, "Torch threads on a shared CPU"). The caller's thread count is
        restored after.
        """
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._step(actions)
        finally:
            torch.set_num_threads(threads)

    def _step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if actions.shape != (self.num_envs, self.num_actions):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {self.num_actions}), got {tuple(actions.shape)}"
            )
        be = self.backend
        # 1-2. command, then the controller's output from the state at the step's start
        state = RobotState.from_backend(be, clone=False)
        window = self.history.window.clone()  # the history the step's model sees
        q0, qd0 = be.q.clone(), be.qd.clone()
        self.controller.set_command(actions, state)
        if self.dynamics is not None:
            self.dynamics.condition(self.history.window)
        ctrl = self.controller.control(state, self.dynamics)
        if self.controller.output == "torque":
            ctrl = torch.clamp(ctrl, -self.torque_limit, self.torque_limit)
        # 3. physics, torques held
        be.step(ctrl.to(torch.float64), self.cfg.substeps)
        # 4. estimates, history, task state, rewards
        tau = be.applied_torque.clone()
        qdd = self.accel.update(be.qd)
        self.history.push(q0, qd0, tau)
        q, qd = be.q.float(), be.qd.float()  # the step's end state
        if self.cfg.sample_state == "midpoint":
            q, qd = (q0.float() + q) / 2, (qd0.float() + qd) / 2
        self.dynamics_sample = DynamicsSample(
            q=q,
            qd=qd,
            qdd=qdd.float(),
            tau=tau.float(),
            valid=~be.diverged,  # a diverged step's sample is garbage
            history=window.float(),
            joint_limit=be.arm_limit_hit.clone(),
            arm_world_contact=be.arm_world_contact.clone(),
        )
        self.episode_length_buf += 1
        self._advance()
        reward, terms = self._rewards()
        diverged = be.diverged.clone()
        reward = torch.where(diverged, torch.zeros_like(reward), reward)
        # 5. episode ends and resets
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = time_outs | diverged
        log: dict[str, Any] = {f"Reward/{k}": v.mean() for k, v in terms.items()}
        log["Env/diverged"] = diverged.sum().float()
        log.update(masked_fractions(self.dynamics_sample))
        done_ids = dones.nonzero().squeeze(-1)
        if done_ids.numel():
            for key, value in self._episode_metrics(done_ids).items():
                log[f"Metric/{key}"] = value.float()
            self.num_diverged += int(diverged.sum())
            self._reset_envs(done_ids)
        # 6. observations
        self._obs = self._observations()
        extras = {"time_outs": time_outs & ~diverged, "log": log}
        return self._obs, reward.float(), dones, extras

    # -- resets -------------------------------------------------------------------------------
    def _reset_envs(self, env_ids: torch.Tensor) -> None:
        n = env_ids.numel()
        noise = self.cfg.reset_noise * (
            2 * torch.rand(n, 7, generator=self.generator, dtype=torch.float64) - 1
        )
        noise = noise.to(self.device)
        lower, upper = (torch.from_numpy(x).to(self.device) for x in (JOINT_LOWER, JOINT_UPPER))
        q = torch.clamp(self.default_qpos + noise, lower, upper)
        sampled = apply_joint_randomization(self.backend, env_ids, self.task.joints, self.generator)
        for key, value in sampled.items():
            self.joint_params[key][env_ids] = value.to(self.device)
        self.backend.commit_model(env_ids)
        self.backend.reset(env_ids, q)
        self._reset_task(env_ids)
        self.episode_length_buf[env_ids] = 0
        self.history.reset(env_ids)
        self.accel.reset(env_ids, self.backend.qd[env_ids])
        state = RobotState.from_backend(self.backend, clone=False)
        self.controller.reset(env_ids, state)
        if self._frames is not None:
            self._frames[env_ids] = 0.0

    # -- observations -------------------------------------------------------------------------
    def _stack(self, frame: torch.Tensor) -> torch.Tensor:
        if self._frames is None:
            self._frames = torch.zeros(
                self.num_envs, self.cfg.frame_stack, frame.shape[1], device=self.device
            )
        self._frames = torch.roll(self._frames, -1, dims=1)
        self._frames[:, -1] = frame
        return self._frames.flatten(1)

    def _observations(self) -> TensorDict:
        terms = self._task_observations()
        frame = torch.cat([t.float() for t in terms.values()], dim=-1)
        policy = self._stack(frame).clamp(-self.cfg.obs_clip, self.cfg.obs_clip)
        critic = policy
        if self.cfg.privileged_critic:
            priv = {**self._joint_observations(), **self._privileged_observations()}
            extra = torch.cat([t.float() for t in priv.values()], dim=-1)
            critic = torch.cat((policy, extra.clamp(-self.cfg.obs_clip, self.cfg.obs_clip)), dim=-1)
        dynamics = self.dynamics_sample.to_flat()
        return TensorDict(
            {"policy": policy, "critic": critic, "dynamics": dynamics}, batch_size=[self.num_envs]
        )

    def _joint_observations(self) -> dict[str, torch.Tensor]:
        """The randomized joint parameters, as log10 (order one after normalization)."""
        p = self.joint_params
        return {
            "log_friction": torch.log10(p["friction"]),
            "log_damping": torch.log10(p["damping"]),
            "log_armature": torch.log10(p["armature"]),
            "log_inertia_offset": torch.log10(p["inertia_offset"])[:, None],
        }

    @property
    def observation_terms(self) -> list[str]:
        """Names of the per-frame policy terms, in order."""
        return list(self._task_observations())

    # -- checkpointing ------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue bit for bit: the simulator's state and
        per-env parameters, the declared state (`checkpoint_state`) of the env, its controller,
        history buffer and acceleration estimator (episode progress, goals, frame stack), and
        the RNG."""
        return {
            "backend": self.backend.state_dict(),
            "env": save_state(self),
            "controller": save_state(self.controller),
            "history": save_state(self.history),
            "accel": save_state(self.accel),
            "generator": self.generator.get_state(),
            "num_diverged": self.num_diverged,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict` of an env built with the same configuration (its seed may
        differ: what the seed drew is restored).

        Raises:
          ValueError: a state of another number of envs.
        """
        saved_envs = state["env"].get("num_envs", self.num_envs)
        if saved_envs != self.num_envs:
            raise ValueError(f"the state is of {saved_envs} envs, this env has {self.num_envs}")
        self.backend.load_state_dict(state["backend"])
        params = state["env"].get("joint_params", {})
        if "min_inertia" in params:  # checkpoints before the field's rename
            params["inertia_offset"] = params.pop("min_inertia")
        obs = state["env"].get("_obs")
        if obs is not None and "dynamics" in obs.keys():  # older checkpoints: an earlier layout
            obs = obs.clone(recurse=False)  # the caller's state stays as it is
            obs["dynamics"] = DynamicsSample.pad_flat(obs["dynamics"], self.cfg.history_length, 7)
            state = {**state, "env": {**state["env"], "_obs": obs}}
        for obj, key in (
            (self, "env"),
            (self.controller, "controller"),
            (self.history, "history"),
            (self.accel, "accel"),
        ):
            load_state(obj, state[key], self.device)
        self.generator.set_state(state["generator"].cpu())
        self.num_diverged = state["num_diverged"]

    def close(self) -> None:
        """Nothing to release on the CPU backend; kept for API symmetry."""


def masked_fractions(sample: DynamicsSample) -> dict[str, torch.Tensor]:
    """The fractions of a step's samples that the learner's mask drops, per reason (a sample
    may have several), as the step's `extras["log"]` entries: `dynamics/masked_diverged` (not
    valid), `dynamics/masked_joint_limit`, `dynamics/masked_arm_world_contact`, and
    `dynamics/masked` (any of them; the learner's velocity limit comes on top)."""
    reasons = {
        "diverged": ~sample.valid,
        "joint_limit": sample.joint_limit,
        "arm_world_contact": sample.arm_world_contact,
    }
    out = {f"dynamics/masked_{k}": v.float().mean() for k, v in reasons.items()}
    out["dynamics/masked"] = (~sample.clean).float().mean()
    return out
