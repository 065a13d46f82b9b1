"""The state a task env's dynamics samples hold (`EnvConfig.sample_state`): the step's end or
its midpoint, against MuJoCo's own rigid-body equation at that state."""

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from oscar.dynamics.learner import DynamicsLearner, LearnerConfig
from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.errors import UserError
from oscar.rl.config import (
    DynamicsTrainConfig,
    TrainConfig,
    check_ranges,
    config_from_dict,
    config_to_dict,
)
from oscar.rl.runner import build_run
from oscar.tasks import EnvConfig, default_sample_state, make_env, task_config


def rigid_body_residual(models: list[mujoco.MjModel], q, qd, qdd, tau) -> np.ndarray:
    """(B, 7) N m: tau + qfrc_passive - (M(q) qdd + qfrc_bias(q, qd)), each sample on its own
    env's model (its randomized armature, inertia and damping; the passive force carries the
    damping and any gravity compensation), MuJoCo's own M, bias and passive force."""
    out = np.zeros_like(tau)
    full = np.zeros((7, 7))
    for i, model in enumerate(models):
        data = mujoco.MjData(model)
        data.qpos[:7], data.qvel[:7] = q[i], qd[i]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        out[i] = tau[i] + data.qfrc_passive[:7] - full @ qdd[i] - data.qfrc_bias[:7]
    return out


def trace_envs(controller: str, n: int = 6, seed: int = 4, **kwargs) -> dict:
    """Trace envs of both sample states, the same seed: the train distribution's randomized
    joints, without the pitcher (whose free ball's contacts are forces on the arm that its
    rigid-body equation leaves out)."""
    task = dataclasses.replace(task_config("trace", "train"), payload=False)
    return {
        state: make_env(
            "trace",
            "train",
            EnvConfig(num_envs=n, controller=controller, seed=seed, nthread=1, sample_state=state),
            task_cfg=task,
            **kwargs,
        )
        for state in ("end", "midpoint")
    }


@pytest.mark.parametrize("controller", ["osc", "oscar"])
def test_midpoint_samples_meet_the_rigid_body_equation_better_than_end_samples(controller):
    """Two trace envs of one seed, one per sample state, stepped with the same random commands:
    the physics is the same bit for bit; the end env's sample holds the backend's state after
    the step, the midpoint env's the means of the step's start and end q and qd (in the sample
    and in PPO's observation); the rest of the samples agree. At the midpoint the step's
    finite-difference acceleration and held torque meet MuJoCo's rigid-body equation several
    times better than at the end state, on every joint (samples in a constraint left out)."""
    dynamics = "oracle" if controller == "oscar" else None  # MuJoCo's model through the oscar path
    envs = trace_envs(controller, dynamics=dynamics)
    end, mid = envs["end"], envs["midpoint"]
    models = [end.backend.env_model(i) for i in range(end.num_envs)]
    generator = torch.Generator().manual_seed(0)
    residuals: dict[str, list[np.ndarray]] = {"end": [], "midpoint": []}
    for step in range(25):
        actions = 2 * torch.rand(end.num_envs, end.num_actions, generator=generator) - 1
        q0, qd0 = end.backend.q.clone(), end.backend.qd.clone()
        obs = {state: env.step(actions)[0] for state, env in envs.items()}
        for name in ("q", "qd"):
            assert torch.equal(getattr(end.backend, name), getattr(mid.backend, name))
        s, m = end.dynamics_sample, mid.dynamics_sample
        assert torch.equal(s.q, end.backend.q.float()) and torch.equal(s.qd, end.backend.qd.float())
        assert torch.equal(m.q, (q0.float() + end.backend.q.float()) / 2)
        assert torch.equal(m.qd, (qd0.float() + end.backend.qd.float()) / 2)
        for name in ("qdd", "tau", "valid", "history", "joint_limit", "arm_world_contact"):
            assert torch.equal(getattr(s, name), getattr(m, name)), name
        for state, sample in (("end", s), ("midpoint", m)):
            assert torch.equal(obs[state]["dynamics"], sample.to_flat())
        keep = s.clean.numpy()
        if step < 1 or not keep.any():  # the first step's estimate starts from the reset
            continue
        kept = [models[i] for i in np.flatnonzero(keep)]
        qdd, tau = s.qdd.double().numpy()[keep], s.tau.double().numpy()[keep]
        for state, sample in (("end", s), ("midpoint", m)):
            q, qd = sample.q.double().numpy()[keep], sample.qd.double().numpy()[keep]
            residuals[state].append(rigid_body_residual(kept, q, qd, qdd, tau))
    end_rms, mid_rms = (np.sqrt((np.concatenate(residuals[k]) ** 2).mean(0)) for k in residuals)
    assert len(np.concatenate(residuals["end"])) > 50
    assert (mid_rms < 0.4 * end_rms).all(), (mid_rms, end_rms)


def test_an_unknown_sample_state_is_refused_before_the_env_is_built(monkeypatch):
    """A bad sample state is a ValueError naming the valid ones, raised before the scene is
    built."""
    built = []
    monkeypatch.setattr(
        "oscar.tasks.trace.env.TraceEnv._build_scene", lambda self, panda: built.append(panda)
    )
    with pytest.raises(ValueError, match=r"sample_state 'start'; valid: \['end', 'midpoint'\]"):
        make_env("trace", "train", EnvConfig(num_envs=2, sample_state="start"))
    assert not built


def test_the_distributions_sample_states():
    """The pretraining task's arm distribution records midpoint samples, every other
    distribution end samples; an env built without a config takes its distribution's."""
    assert default_sample_state("pretrain", "arm") == "midpoint"
    for task, dist in (
        ("pretrain", "train"),
        ("pretrain", "workspace"),
        ("trace", "train"),
        ("push", "zero_shot"),
        ("pour", "finetune"),
    ):
        assert default_sample_state(task, dist) == "end"
    with pytest.raises(ValueError, match="unknown distribution 'arm' of task 'trace'"):
        default_sample_state("trace", "arm")
    assert EnvConfig().sample_state == "end"


def test_the_online_learner_fits_the_model_at_the_samples_state():
    """The learner's prediction is the model's at the sample's own state: its inverse-dynamics
    loss on a midpoint sample is the model's H qdd + c + g at the sample's q, qd (evaluated
    afresh, not the controller's terms of the step's start state), and differs from the loss at
    the end state."""
    torch.manual_seed(0)
    model = DynamicsModel(model_variant("oscar"))
    envs = trace_envs("oscar", n=4, dynamics=model)
    generator = torch.Generator().manual_seed(1)
    for _ in range(3):
        actions = 2 * torch.rand(4, envs["end"].num_actions, generator=generator) - 1
        with torch.inference_mode():
            for env in envs.values():
                env.step(actions)
    learner = DynamicsLearner(model, LearnerConfig())
    losses = {}
    for state, env in envs.items():
        s = env.dynamics_sample
        with torch.no_grad():
            z = model.encode(s.history.to(model.dtype))
            terms = model.dynamics(s.q.to(model.dtype), s.qd.to(model.dtype), z)
        tau_hat = (terms.H @ s.qdd.to(model.dtype).unsqueeze(-1)).squeeze(-1) + terms.c + terms.g
        expected = ((tau_hat - s.tau.to(model.dtype)) ** 2).sum(-1)[s.clean].mean()
        losses[state] = learner.losses(s)["inverse"].item()
        assert losses[state] == pytest.approx(expected.item(), rel=1e-5)
    assert losses["midpoint"] != pytest.approx(losses["end"], rel=1e-3)


def test_a_runs_sample_state_is_its_configs_else_its_distributions():
    """A run's env takes `dynamics.sample_state` where the config names one, else its
    distribution's (a saved config without the field loads None: the state it ran with); a
    value not among the choices stops the run's check, naming them."""
    saved = config_to_dict(TrainConfig())
    del saved["dynamics"]["sample_state"]
    assert config_from_dict(saved).dynamics.sample_state is None
    cases = {
        ("trace", "train", None): "end",
        ("pretrain", "arm", None): "midpoint",
        ("pretrain", "workspace", None): "end",
        ("trace", "train", "midpoint"): "midpoint",
        ("pretrain", "arm", "end"): "end",
    }
    for (task, dist, state), expected in cases.items():
        cfg = TrainConfig(
            task=task,
            distribution=dist,
            controller="osc",
            num_envs=2,
            dynamics=DynamicsTrainConfig(sample_state=state),
        )
        check_ranges(cfg)
        assert build_run(cfg).env.cfg.sample_state == expected, (task, dist, state)
    bad = TrainConfig(dynamics=DynamicsTrainConfig(sample_state="start"))
    with pytest.raises(UserError, match=r"sample_state must be one of \['end', 'midpoint', None\]"):
        check_ranges(bad)
