"""OscarPPO's update: without a learner it is rsl_rl's PPO on rsl_rl's own storage, bit for
bit; its storage keeps only the groups the update reads; with a learner, the dynamics step runs
once per minibatch, on exactly that minibatch's samples, threaded or not; what it cannot do (a
recurrent policy with a learner, a window length the model does not read, a learner without
OscarPPO) it refuses when the runner is built."""

import copy
import dataclasses

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage

from oscar.dynamics.extrinsics import ExtrinsicsConfig
from oscar.dynamics.learner import DynamicsLearner
from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.dynamics.sample import DynamicsSample
from oscar.rl.config import PPOConfig, TrainConfig, to_rsl_rl_dict
from oscar.rl.ppo import DYNAMICS_GROUP
from oscar.rl.rsl_rl_compat import loss_dict
from oscar.rl.runner import OscarRunner, build_run
from oscar.rl.runs import RunError
from oscar.tasks import EnvConfig, make_env, task_config

TINY = PPOConfig(num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=2)


def config(controller: str) -> TrainConfig:
    return TrainConfig(task="trace", controller=controller, num_envs=4, ppo=TINY, seed=0)


def filled_runner(controller: str, rsl_rl_ppo: bool = False):
    """A run's setup and runner whose storage holds one rollout and its returns, as
    `OnPolicyRunner.learn` leaves it before `update`; with `rsl_rl_ppo`, of rsl_rl's own PPO
    (its own storage, of every observation group)."""
    cfg = config(controller)
    torch.manual_seed(cfg.seed)
    setup = build_run(cfg)
    if rsl_rl_ppo:
        train_cfg = to_rsl_rl_dict(cfg, algorithm="PPO")
        del train_cfg["algorithm"]["dynamics_thread"]  # OscarPPO's own argument
        runner = OscarRunner(setup.env, train_cfg, None)
    else:
        runner = setup.runner(cfg, log_dir=None)
    alg, env = runner.alg, runner.env
    obs = env.get_observations()
    alg.train_mode()
    with torch.inference_mode():
        for _ in range(TINY.num_steps_per_env):
            obs, rewards, dones, extras = env.step(alg.act(obs))
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    return setup, runner


def states_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_without_a_learner_the_update_is_rsl_rls_ppo():
    _, runner = filled_runner("osc")
    _, twin_runner = filled_runner("osc", rsl_rl_ppo=True)  # the same seed: the same rollout
    twin = twin_runner.alg
    assert type(twin) is PPO and type(twin.storage) is RolloutStorage
    assert DYNAMICS_GROUP in twin.storage.observations.keys()
    rng = torch.get_rng_state()
    ours = runner.alg.update()
    torch.set_rng_state(rng)  # the same minibatch order and action samples
    theirs = twin.update()
    assert ours == theirs
    assert states_equal(runner.alg.actor.state_dict(), twin.actor.state_dict())
    assert states_equal(runner.alg.critic.state_dict(), twin.critic.state_dict())
    assert runner.alg.learning_rate == twin.learning_rate


def test_the_storage_keeps_the_groups_the_update_reads():
    """The actor's and the critic's, and the dynamics samples only for a learner."""
    _, osc = filled_runner("osc")
    assert set(osc.alg.storage.observations.keys()) == {"policy", "critic"}
    assert DYNAMICS_GROUP in osc.env.get_observations().keys()  # the env has it either way
    _, oscar = filled_runner("oscar")
    assert set(oscar.alg.storage.observations.keys()) == {"policy", "critic", DYNAMICS_GROUP}


def test_a_learner_needs_oscar_ppo():
    cfg = config("oscar")
    setup = build_run(cfg)
    train_cfg = to_rsl_rl_dict(cfg, algorithm="PPO")
    with pytest.raises(RunError, match="needs the algorithm OscarPPO, not PPO"):
        OscarRunner(setup.env, train_cfg, None, dynamics_learner=setup.learner)


def test_the_dynamics_step_runs_once_per_minibatch_on_its_samples():
    setup, runner = filled_runner("oscar")
    learner = setup.learner
    assert runner.alg.dynamics_learner is learner and learner.model is setup.model
    twin = DynamicsLearner(copy.deepcopy(learner.model), learner.config)
    twin.load_state_dict(copy.deepcopy(learner.state_dict()))
    before = copy.deepcopy(learner.model.state_dict())
    rng = torch.get_rng_state()
    losses = loss_dict(runner.alg.update())
    steps = TINY.num_learning_epochs * TINY.num_mini_batches
    assert learner.updates == steps and {"dynamics_loss", "dynamics_valid"} <= set(losses)
    # replay: rsl_rl draws the minibatch order once, from the global generator, at its start
    torch.set_rng_state(rng)
    T = runner.env.cfg.history_length
    for batch in runner.alg.storage.mini_batch_generator(
        TINY.num_mini_batches, TINY.num_learning_epochs
    ):
        twin.update(DynamicsSample.from_flat(batch.observations[DYNAMICS_GROUP].clone(), T, 7))
    after = learner.model.state_dict()
    assert not states_equal(after, before)  # the step ran, and moved the model ...
    assert states_equal(after, twin.model.state_dict())  # ... by exactly the learner's updates
    assert twin.updates == steps


def test_the_dynamics_thread_gives_the_sequential_update_bit_for_bit():
    """The dynamics steps on their own thread beside PPO's: the same policy, critic, model,
    learner state and losses as one after the other, and PPO's own result unchanged."""
    setup, runner = filled_runner("oscar")
    threaded = copy.deepcopy(runner.alg)
    threaded.dynamics_thread = True
    rng = torch.get_rng_state()
    ours = runner.alg.update()
    torch.set_rng_state(rng)
    theirs = threaded.update()
    assert ours == theirs and "dynamics_loss" in loss_dict(ours)
    assert states_equal(runner.alg.actor.state_dict(), threaded.actor.state_dict())
    assert states_equal(runner.alg.critic.state_dict(), threaded.critic.state_dict())
    a, b = runner.alg.dynamics_learner, threaded.dynamics_learner
    assert a is not b and a.updates == b.updates == 4
    assert states_equal(a.model.state_dict(), b.model.state_dict())


def test_an_error_in_the_threaded_dynamics_step_reaches_the_caller():
    _, runner = filled_runner("oscar")
    runner.alg.dynamics_thread = True

    def broken(batch):
        raise RuntimeError("dynamics step failed")

    runner.alg.dynamics_step = broken
    with pytest.raises(RuntimeError, match="dynamics step failed"):
        runner.alg.update()


def test_a_recurrent_policy_with_a_learner_is_refused():
    cfg = config("oscar")
    setup = build_run(cfg)
    train_cfg = to_rsl_rl_dict(cfg)
    train_cfg["actor"]["class_name"] = "RNNModel"
    with pytest.raises(ValueError, match="recurrent actor or critic"):
        OscarRunner(setup.env, train_cfg, None, dynamics_learner=setup.learner)


def test_a_window_length_mismatch_is_an_error_at_construction():
    short = model_variant("oscar", extrinsics=ExtrinsicsConfig(history_length=10))
    env_cfg = EnvConfig(num_envs=2, controller="oscar")
    T = env_cfg.history_length
    assert T != 10
    with pytest.raises(ValueError, match=f"windows of {T} steps, but .* reads 10"):
        make_env(
            "trace",
            "train",
            env_cfg,
            dynamics=DynamicsModel(short),
            task_cfg=task_config("trace", "train"),
        )
    cfg = config("oscar")
    setup = build_run(cfg)  # an env of T steps, its model reading T ...
    learner = DynamicsLearner(DynamicsModel(short))  # ... and a learner reading 10
    with pytest.raises(ValueError, match=f"windows of {T} steps, but .* reads 10"):
        OscarRunner(setup.env, to_rsl_rl_dict(cfg), None, dynamics_learner=learner)


def test_the_update_runs_on_its_own_thread_count_and_restores_the_callers():
    cfg = dataclasses.replace(config("osc"), update_threads=1)
    assert to_rsl_rl_dict(cfg)["algorithm"]["update_threads"] == 1
    assert "update_threads" not in to_rsl_rl_dict(config("osc"))["algorithm"]  # rsl_rl's PPO too
    _, runner = filled_runner("osc")
    runner.alg.update_threads = 1
    seen = []
    step = runner.alg.optimizer.step  # PPO's, once per minibatch
    runner.alg.optimizer.step = lambda: seen.append(torch.get_num_threads()) or step()
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        runner.alg.update()
        assert set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
    with pytest.raises(ValueError, match="update_threads"):
        OscarRunner(
            runner.env,
            {
                **to_rsl_rl_dict(cfg),
                "algorithm": {**to_rsl_rl_dict(cfg)["algorithm"], "update_threads": -1},
            },
            None,
        )
