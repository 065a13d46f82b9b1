"""PPO with online dynamics learning: rsl_rl 5.5.1's PPO and one dynamics step per minibatch.

The original OSCAR trains its DeLaN beside the policy on the same rollouts: after each PPO
minibatch step, one step of the dynamics learner (its own Adam) on that minibatch's samples.
The env's `dynamics` observation group (flat `oscar.dynamics.sample.DynamicsSample` rows)
rides along in rsl_rl's rollout storage with every transition, and `OscarPPO.update` is the one
update loop:

    for each of the num_learning_epochs x num_mini_batches minibatches (rsl_rl's generator):
        ppo_step(batch)         the clipped-surrogate PPO step
        dynamics_step(batch)    one `DynamicsLearner.update` on the batch's samples (if attached)
    update the observation normalizers on the whole rollout, clear the storage

`ppo_step` is the body of rsl_rl 5.5.1's `PPO.update` loop without the extensions OSCAR does
not use (RND, symmetry augmentation, several GPUs: refused at construction);
tests/rl/test_ppo.py checks that without a learner `OscarPPO.update` is rsl_rl's, bit for bit.
The minibatches are rsl_rl's (`RolloutStorage.mini_batch_generator`: the same shuffle, drawn
from torch's generator at the start), gathered from the storage with only the observation
groups the update reads: the actor's and the critic's, and the dynamics group only with a
learner (its history windows are most of what a minibatch would copy).

With `dynamics_thread` the dynamics steps run on a worker thread, in minibatch order, while the
caller's thread takes PPO's steps: the two touch disjoint parameters, optimizers and random
generators (PPO's minibatch order is drawn before the first step; the learner's subsets come from
its own generator), so the result is the same bit for bit, and with one intra-op thread each the
two run on two cores.

Threads: the update runs while the simulator is idle, on `update_threads` torch threads (0:
every CPU this process may run on), and restores the caller's count after; the env steps run
torch on one thread (`TaskEnv.step`). The update's result depends on the thread count (the
reductions' partial sums), so a run is reproducible bit for bit for a given `update_threads`
(docs/results/notes.md, "Torch threads on a shared CPU", has the speeds).

The learner is given to the algorithm explicitly (`attach_dynamics_learner`, by `OscarRunner`);
its model is the one the env's oscar controller reads in the rollouts (under no-grad). Its
state is in every checkpoint (key "dynamics_learner"). Without a learner (the baselines, or an
all-frozen model) this is plain PPO. A recurrent actor or critic trains on padded trajectory
minibatches, not on samples: with a learner it is refused.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
from collections.abc import Iterator

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from torch import nn

from oscar.dynamics.extrinsics import check_history_length
from oscar.dynamics.learner import DynamicsLearner
from oscar.dynamics.sample import DynamicsSample

DYNAMICS_GROUP = "dynamics"
"""The observation group of the flat dynamics samples."""


class OscarPPO(PPO):
    """rsl_rl PPO that also trains a dynamics model on every minibatch (module docstring)."""

    def __init__(self, *args, update_threads: int | None = None,
                 dynamics_thread: bool = False, **kwargs):  # fmt: skip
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
            raise ValueError("OscarPPO's update supports neither RND, symmetry augmentation nor "
                             "several GPUs (rsl_rl's PPO does)")  # fmt: skip
        self.dynamics_learner: DynamicsLearner | None = None
        """The learner of the dynamics step (`attach_dynamics_learner`), or None."""
        self.history_length: int | None = None
        """T of the samples' history windows (the env's), with a learner."""

    def attach_dynamics_learner(self, learner: DynamicsLearner, history_length: int) -> None:
        """Train `learner` one step per PPO minibatch on the minibatch's dynamics samples,
        recorded with history windows of `history_length` steps (the env's).

        Raises a ValueError for a recurrent actor or critic, a model whose encoder reads
        another window length, or storage without the dynamics group of that layout."""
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
        self.dynamics_learner, self.history_length = learner, history_length

    # -- the update -------------------------------------------------------------------------
    def update(self) -> dict[str, float]:
        """One pass of the update loop (module docstring), on `update_threads` torch threads;
        the mean losses of its steps."""
        with _torch_threads(self.update_threads):
            return self._update()

    def _update(self) -> dict[str, float]:
        totals = {"value": 0.0, "surrogate": 0.0, "entropy": 0.0}
        learner = self.dynamics_learner is not None
        with _dynamics_worker(self.dynamics_thread and learner) as worker:
            dynamics: list[dict[str, float]] = []
            queued: list[concurrent.futures.Future] = []
            for batch in self._minibatches():
                if worker is not None:  # the dynamics step beside PPO's, on the worker
                    queued.append(worker.submit(self.dynamics_step, batch))
                for key, value in self.ppo_step(batch).items():
                    totals[key] += value
                if learner and worker is None:
                    dynamics.append(self.dynamics_step(batch))
            dynamics += [future.result() for future in queued]
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        num_updates = self.num_learning_epochs * self.num_mini_batches
        losses = {key: value / num_updates for key, value in totals.items()}
        sums: dict[str, float] = {}
        for step in dynamics:
            for key, value in step.items():
                sums[key] = sums.get(key, 0.0) + value
        losses.update({f"dynamics_{k}": v / max(len(dynamics), 1) for k, v in sums.items()})
        self.storage.clear()
        return losses

    def _minibatches(self) -> Iterator[RolloutStorage.Batch]:
        if self.actor.is_recurrent or self.critic.is_recurrent:
            return self.storage.recurrent_mini_batch_generator(
                self.num_mini_batches, self.num_learning_epochs
            )
        return self._flat_minibatches()

    def _flat_minibatches(self) -> Iterator[RolloutStorage.Batch]:
        """rsl_rl 5.5.1's `mini_batch_generator` (the same draw of the shuffle, the same
        minibatches in the same order), with only the observation groups the update reads."""
        s = self.storage
        mini = s.num_envs * s.num_transitions_per_env // self.num_mini_batches
        indices = torch.randperm(self.num_mini_batches * mini, requires_grad=False, device=s.device)
        groups = [*self.actor.obs_groups, *self.critic.obs_groups]
        if self.dynamics_learner is not None:
            groups.append(DYNAMICS_GROUP)
        observations = s.observations.select(*dict.fromkeys(groups)).flatten(0, 1)
        actions = s.actions.flatten(0, 1)
        values = s.values.flatten(0, 1)
        returns = s.returns.flatten(0, 1)
        old_log_prob = s.actions_log_prob.flatten(0, 1)
        advantages = s.advantages.flatten(0, 1)
        old_params = tuple(p.flatten(0, 1) for p in s.distribution_params)
        for _ in range(self.num_learning_epochs):
            for i in range(self.num_mini_batches):
                idx = indices[i * mini : (i + 1) * mini]
                yield RolloutStorage.Batch(
                    observations=observations[idx],
                    actions=actions[idx],
                    values=values[idx],
                    advantages=advantages[idx],
                    returns=returns[idx],
                    old_actions_log_prob=old_log_prob[idx],
                    old_distribution_params=tuple(p[idx] for p in old_params),
                )

    def ppo_step(self, batch: RolloutStorage.Batch) -> dict[str, float]:
        """One PPO step on a minibatch (rsl_rl 5.5.1's): the clipped surrogate and value
        losses, the KL-adaptive learning rate, one Adam step on gradients clipped per model.
        Returns the step's value loss, surrogate loss and entropy."""
        if self.normalize_advantage_per_mini_batch:
            with torch.no_grad():
                batch.advantages = (batch.advantages - batch.advantages.mean()) / (
                    batch.advantages.std() + 1e-8
                )
        device_type = torch.device(self.device).type
        with torch.amp.autocast(
            device_type=device_type, enabled=self.use_mixed_precision, dtype=torch.bfloat16
        ):
            # the current policy's log-probabilities, entropy and values on the batch
            self.actor(batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[0],
                       stochastic_output=True)  # fmt: skip
            actions_log_prob = self.actor.get_output_log_prob(batch.actions)
            values = self.critic(
                batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[1]
            )
            distribution_params = self.actor.output_distribution_params
            entropy = self.actor.output_entropy
            if self.desired_kl is not None and self.schedule == "adaptive":
                with torch.inference_mode():
                    kl = self.actor.get_kl_divergence(batch.old_distribution_params,
                                                      distribution_params)  # fmt: skip
                    kl_mean = torch.mean(kl)
                    if kl_mean > self.desired_kl * 2.0:
                        self.learning_rate = max(1e-5, self.learning_rate / 1.5)
                    elif kl_mean < self.desired_kl / 2.0 and kl_mean > 0.0:
                        self.learning_rate = min(1e-2, self.learning_rate * 1.5)
                    for param_group in self.optimizer.param_groups:
                        param_group["lr"] = self.learning_rate
            ratio = torch.exp(actions_log_prob - torch.squeeze(batch.old_actions_log_prob))
            surrogate = -torch.squeeze(batch.advantages) * ratio
            surrogate_clipped = -torch.squeeze(batch.advantages) * torch.clamp(
                ratio, 1.0 - self.clip_param, 1.0 + self.clip_param
            )
            surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
            if self.use_clipped_value_loss:
                value_clipped = batch.values + (values - batch.values).clamp(
                    -self.clip_param, self.clip_param
                )
                value_losses = (values - batch.returns).pow(2)
                value_losses_clipped = (value_clipped - batch.returns).pow(2)
                value_loss = torch.max(value_losses, value_losses_clipped).mean()
            else:
                value_loss = (batch.returns - values).pow(2).mean()
            loss = (
                surrogate_loss
                + self.value_loss_coef * value_loss
                - self.entropy_coef * entropy.mean()
            )
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        return {
            "value": value_loss.item(),
            "surrogate": surrogate_loss.item(),
            "entropy": entropy.mean().item(),
        }

    def dynamics_step(self, batch: RolloutStorage.Batch) -> dict[str, float]:
        """One dynamics-learner step on a minibatch's flat dynamics samples; its losses."""
        if self.dynamics_learner is None or self.history_length is None:
            raise RuntimeError("no dynamics learner attached (attach_dynamics_learner)")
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
def _dynamics_worker(threaded: bool) -> Iterator[concurrent.futures.ThreadPoolExecutor | None]:
    """With `threaded`, one worker thread whose tasks run in the order submitted, on the
    caller's torch thread count; None without. With one intra-op torch thread, PPO's step on
    the caller's thread and the dynamics step on the worker run on two cores (torch releases
    the GIL inside its kernels). On leaving, queued steps are cancelled and the running one
    finished (an error in PPO's step)."""
    if not threaded:
        yield None
        return
    threads = torch.get_num_threads()
    with concurrent.futures.ThreadPoolExecutor(
        1, thread_name_prefix="dynamics", initializer=torch.set_num_threads, initargs=(threads,)
    ) as pool:
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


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
