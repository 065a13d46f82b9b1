"""PPO with online dynamics learning: rsl_rl's PPO, and one dynamics step per minibatch.

The original OSCAR trains its DeLaN beside the policy on the same rollouts: after each PPO
minibatch step, one step of the dynamics learner (its own Adam) on that minibatch's samples.
The env's `dynamics` observation group (flat `oscar.dynamics.sample.DynamicsSample` rows) rides
along in the rollout storage with every transition. `OscarPPO` is rsl_rl's `PPO`, extended
where rsl_rl builds and runs it:

- construction: rsl_rl's runner calls `construct_algorithm` of the class its config names
  (`class_name`); `OscarPPO.construct_algorithm` is rsl_rl's, then gives the algorithm the
  learner that `oscar.rl.runner.OscarRunner` put in the runner config (`LEARNER_KEY`) and a
  `MinibatchStorage` in place of rsl_rl's storage (still empty; rsl_rl's construction has no
  option for another storage class);
- the minibatches: `MinibatchStorage` keeps only the observation groups the update reads (the
  actor's, the critic's, and the dynamics group only with a learner: its history windows are
  most of what a transition holds), and hands each minibatch of rsl_rl's own generator to the
  update's `DynamicsSteps`;
- the update: rsl_rl's `PPO.update` inside a `DynamicsSteps` context:

    for each of the num_learning_epochs x num_mini_batches minibatches (rsl_rl's generator):
        PPO's clipped-surrogate step on the batch        (rsl_rl's update)
        one `DynamicsLearner.update` on its samples      (`DynamicsSteps`, if a learner)
    update the observation normalizers on the whole rollout, clear the storage (rsl_rl's)

RND, symmetry augmentation and several GPUs are refused at construction (the dynamics step
takes the minibatch as PPO's update draws it, unaugmented, on one device).

With `dynamics_thread` the dynamics steps run on a worker thread, in minibatch order, while the
caller's thread takes PPO's steps: the two touch disjoint parameters, optimizers and random
generators (PPO's minibatch order is drawn before the first step; the learner's subsets come from
its own generator), so the result is the same bit for bit, and with one intra-op thread each the
two run on two cores.

Threads: the update runs while the simulator is idle, on `update_threads` torch threads (0:
every CPU this process may run on), and restores the caller's count after; the env steps run
torch on one thread (`TaskEnv.step`). The update's result depends on the thread count (the
reductions' partial sums), so a run is reproducible bit for bit for a given `update_threads`.

The learner's model is the one the env's oscar controller reads in the rollouts (under
no-grad). Its state is in every checkpoint (key "dynamics_learner"). Without a learner (the
baselines, or an all-frozen model) this is plain PPO. A recurrent actor or critic trains on
padded trajectory minibatches, not on samples: with a learner it is refused.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from oscar.dynamics.extrinsics import check_history_length
from oscar.dynamics.learner import DynamicsLearner
from oscar.dynamics.sample import DynamicsSample
from oscar.rl.rsl_rl_compat import loss_dict

DYNAMICS_GROUP = "dynamics"
"""The observation group of the flat dynamics samples."""

LEARNER_KEY = "dynamics_learner"
"""The runner-config key of the learner that `OscarPPO.construct_algorithm` takes out of the
config (at its top level: rsl_rl deep-copies the algorithm's section, and the config goes to
the log writers)."""


class DynamicsSteps:
    """The dynamics-learner steps of one update, one per minibatch on its dynamics samples
    (`MinibatchStorage` hands each minibatch over): after PPO's step on the minibatch, or with
    `threaded` on a worker thread beside it, in minibatch order.

    A context manager: leaving it waits for the worker's steps (an error in one is raised
    there); after an error in PPO's step, the queued steps are cancelled and the running one
    finished. `mean_losses` then has the steps' mean losses."""

    def __init__(self, step: Callable[[RolloutStorage.Batch], dict[str, float]], threaded: bool):
        """Args:
        step: one learner step on a minibatch (`OscarPPO.dynamics_step`); its losses.
        threaded: run the steps on one worker thread, on the caller's torch thread count.
        """
        self.step = step
        self.threaded = threaded
        self.losses: list[dict[str, float]] = []
        """The losses of the steps done, in minibatch order."""
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._queued: list[concurrent.futures.Future] = []

    def __enter__(self) -> DynamicsSteps:
        if self.threaded:
            self._pool = concurrent.futures.ThreadPoolExecutor(
                1,
                thread_name_prefix="dynamics",
                initializer=torch.set_num_threads,
                initargs=(torch.get_num_threads(),),
            )
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: Any) -> None:
        if self._pool is None:
            return
        self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)
        self._pool = None
        if exc_type is None:
            self.losses += [future.result() for future in self._queued]

    def taken(self, batch: RolloutStorage.Batch) -> None:
        """PPO takes `batch`: threaded, its dynamics step starts on the worker."""
        if self._pool is not None:
            self._queued.append(self._pool.submit(self.step, batch))

    def stepped(self, batch: RolloutStorage.Batch) -> None:
        """PPO has taken its step on `batch`: unthreaded, its dynamics step runs now."""
        if not self.threaded:
            self.losses.append(self.step(batch))

    def mean_losses(self) -> dict[str, float]:
        """{"dynamics_<loss>": the mean over the steps} (summed in minibatch order)."""
        sums: dict[str, float] = {}
        for step in self.losses:
            for key, value in step.items():
                sums[key] = sums.get(key, 0.0) + value
        return {f"dynamics_{k}": v / max(len(self.losses), 1) for k, v in sums.items()}


class MinibatchStorage(RolloutStorage):
    """rsl_rl's rollout storage of only the observation groups `groups`, whose feedforward
    minibatches (rsl_rl's `mini_batch_generator`: the same shuffle, drawn from torch's generator
    at the start, the same minibatches in the same order) also go to `steps` while it is set."""

    def __init__(
        self,
        training_type: str,
        num_envs: int,
        num_transitions_per_env: int,
        obs: TensorDict,
        actions_shape: tuple[int, ...] | list[int],
        device: str = "cpu",
        groups: Sequence[str] | None = None,
    ) -> None:
        """rsl_rl's `RolloutStorage` arguments; `groups`: the observation groups kept (None:
        all of `obs`'s)."""
        self.groups = tuple(obs.keys()) if groups is None else tuple(dict.fromkeys(groups))
        """The observation groups stored."""
        missing = [g for g in self.groups if g not in obs.keys()]
        if missing:
            raise ValueError(
                f"the observations have no groups {missing}; they have {list(obs.keys())}"
            )
        super().__init__(
            training_type,
            num_envs,
            num_transitions_per_env,
            obs.select(*self.groups),
            actions_shape,
            device,
        )
        self.steps: DynamicsSteps | None = None
        """The dynamics steps the minibatches go to (`OscarPPO.update` sets it), or None."""

    @classmethod
    def like(cls, storage: RolloutStorage, groups: Sequence[str]) -> MinibatchStorage:
        """An empty storage of `storage`'s layout (training type, sizes, device, observation
        shapes and dtypes), holding `groups`."""
        return cls(
            storage.training_type,
            storage.num_envs,
            storage.num_transitions_per_env,
            storage.observations[0],
            storage.actions_shape,
            storage.device,
            groups,
        )

    def add_transition(self, transition: RolloutStorage.Transition) -> None:
        """rsl_rl's, storing the groups kept."""
        transition.observations = transition.observations.select(*self.groups)
        super().add_transition(transition)

    def mini_batch_generator(
        self, num_mini_batches: int, num_epochs: int = 8
    ) -> Iterator[RolloutStorage.Batch]:
        """rsl_rl's minibatches, each also handed to `steps` as PPO takes it and once PPO's
        step on it is done."""
        for batch in super().mini_batch_generator(num_mini_batches, num_epochs):
            steps = self.steps
            if steps is not None:
                steps.taken(batch)
            yield batch
            if steps is not None:
                steps.stepped(batch)


class OscarPPO(PPO):
    """rsl_rl PPO that also trains a dynamics model on every minibatch (module docstring)."""

    def __init__(
        self,
        *args: Any,
        update_threads: int | None = None,
        dynamics_thread: bool = False,
        **kwargs: Any,
    ):
        """rsl_rl's `PPO` arguments (rsl_rl's `construct_algorithm` builds it from the runner
        config); without RND, symmetry augmentation or several GPUs. `update_threads`: torch
        threads of `update` (0: every CPU of this process; None: the caller's setting).
        `dynamics_thread`: run the dynamics steps on a thread of their own beside PPO's."""
        super().__init__(*args, **kwargs)
        if update_threads is not None and update_threads < 0:
            raise ValueError(f"update_threads must be >= 0 or None, got {update_threads}")
        self.update_threads = update_threads
        """Torch threads of `update` (0: every CPU; None: the caller's setting)."""
        self.dynamics_thread = dynamics_thread
        """Run the dynamics steps on a second Python thread, concurrently with PPO's steps (the
        module docstring); the same results bit for bit."""
        if self.rnd is not None or self.symmetry is not None or self.is_multi_gpu:
            raise ValueError(
                "OscarPPO supports neither RND, symmetry augmentation nor several "
                "GPUs (rsl_rl's PPO does)"
            )
        self.dynamics_learner: DynamicsLearner | None = None
        """The learner of the dynamics step (given by `construct_algorithm`), or None."""
        self.history_length: int | None = None
        """T of the samples' history windows (the env's), with a learner."""

    @staticmethod
    def construct_algorithm(obs: TensorDict, env: Any, cfg: dict, device: str) -> OscarPPO:
        """rsl_rl's construction (`PPO.construct_algorithm`: the models, the storage, the
        algorithm of `cfg["algorithm"]`), then the learner of `cfg[LEARNER_KEY]` (taken out of
        `cfg`; None or absent: plain PPO), trained on samples with the history windows of the
        env's `cfg.history_length`, and a `MinibatchStorage` of the groups the update reads.

        Raises a ValueError for a recurrent actor or critic with a learner, a model whose
        encoder reads another window length, or observations without the dynamics group of
        that layout."""
        learner = cfg.pop(LEARNER_KEY, None)
        alg = PPO.construct_algorithm(obs, env, cfg, device)
        if not isinstance(alg, OscarPPO):
            raise ValueError(
                f"OscarPPO.construct_algorithm builds OscarPPO (or a subclass), "
                f"not {type(alg).__name__}: set the algorithm's class_name"
            )
        groups = [*alg.actor.obs_groups, *alg.critic.obs_groups]
        if learner is not None:
            alg._check_learner(learner, env.cfg.history_length)
            alg.dynamics_learner, alg.history_length = learner, env.cfg.history_length
            groups.append(DYNAMICS_GROUP)
        alg.storage = MinibatchStorage.like(alg.storage, groups)
        return alg

    def _check_learner(self, learner: DynamicsLearner, history_length: int) -> None:
        if self.actor.is_recurrent or self.critic.is_recurrent:
            raise ValueError(
                "a recurrent actor or critic trains on padded trajectory minibatches, which the "
                "dynamics step does not take: use a feedforward model (MLPModel) with a dynamics "
                "learner"
            )
        check_history_length(learner.model.encoder, history_length, "the env")
        if DYNAMICS_GROUP not in self.storage.observations.keys():
            raise ValueError(f"the env's observations have no {DYNAMICS_GROUP!r} group")
        width = self.storage.observations[DYNAMICS_GROUP].shape[-1]
        expected = DynamicsSample.width(history_length, learner.model.n)
        if width != expected:
            raise ValueError(
                f"the env's {DYNAMICS_GROUP!r} observations have {width} columns; samples of "
                f"{learner.model.n} joints with history_length {history_length} have {expected}"
            )

    # -- the update -------------------------------------------------------------------------
    def update(self) -> dict[str, float] | tuple[dict[str, float], dict[str, float]]:
        """rsl_rl's update (module docstring), on `update_threads` torch threads, with the
        dynamics steps; rsl_rl's result, its losses with the steps' mean losses added
        ("dynamics_<loss>")."""
        with _torch_threads(self.update_threads), self._dynamics_steps() as steps:
            result = super().update()
        if steps is not None:
            loss_dict(result).update(steps.mean_losses())
        return result

    @contextlib.contextmanager
    def _dynamics_steps(self) -> Iterator[DynamicsSteps | None]:
        """The update's `DynamicsSteps`, which the storage's minibatches go to (None without a
        learner)."""
        if self.dynamics_learner is None:
            yield None
            return
        if not isinstance(self.storage, MinibatchStorage):
            raise RuntimeError(
                "a dynamics learner needs OscarPPO's MinibatchStorage "
                "(OscarPPO.construct_algorithm)"
            )
        with DynamicsSteps(self.dynamics_step, self.dynamics_thread) as steps:
            self.storage.steps = steps
            try:
                yield steps
            finally:
                self.storage.steps = None

    def dynamics_step(self, batch: RolloutStorage.Batch) -> dict[str, float]:
        """One dynamics-learner step on a minibatch's flat dynamics samples; its losses."""
        if self.dynamics_learner is None or self.history_length is None:
            raise RuntimeError("no dynamics learner (OscarPPO.construct_algorithm gives it)")
        flat = batch.observations[DYNAMICS_GROUP]
        with torch.inference_mode(False), torch.enable_grad():
            # a minibatch gathered under inference mode stays one: the learner copies what it
            # trains on (its subset) out of it
            sample = DynamicsSample.from_flat(
                flat, self.history_length, self.dynamics_learner.model.n
            )
            return self.dynamics_learner.update(sample)

    # -- checkpoints ------------------------------------------------------------------------
    def save(self) -> dict:
        saved = super().save()
        if self.dynamics_learner is not None:
            saved["dynamics_learner"] = self.dynamics_learner.state_dict()
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl_rl's load, and the dynamics learner's state where the checkpoint has one and
        `load_cfg` (None: everything) does not say "dynamics": False."""
        iteration = super().load(loaded_dict, load_cfg, strict)
        learner_state = loaded_dict.get("dynamics_learner")
        if self.dynamics_learner is not None and learner_state is not None:
            if load_cfg is None or load_cfg.get("dynamics", True):
                self.dynamics_learner.load_state_dict(learner_state)
        return iteration


@contextlib.contextmanager
def _torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block on `threads` torch threads (0: every CPU this process may run on; None:
    leave the setting), restoring the caller's count after."""
    if threads is None:
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(threads or len(os.sched_getaffinity(0)))
    try:
        yield
    finally:
        torch.set_num_threads(previous)
