"""The learned model as the controller's dynamics source (`ConditionedDynamics`) inside the
env's step: evaluated once per policy step, on the window the step's sample records."""

from __future__ import annotations

import pytest
import torch

from oscar.dynamics.model import DynamicsModel, model_variant
from oscar.tasks import EnvConfig, make_env


@pytest.mark.parametrize("sample_state", ["end", "midpoint"])
def test_an_oscar_step_evaluates_the_model_once_on_the_window_it_records(sample_state):
    """Per policy step the learned model runs once: one encoder pass over the history window
    (the buffer's own view, not a copy) and one pass for H, c and g, whose latent is the
    encoder's of the very window the step's dynamics sample stores, whichever state the sample
    holds (the controller's terms are of the step's start state; the learner evaluates the
    model afresh at the sample's own state)."""
    torch.manual_seed(0)
    model = DynamicsModel(model_variant("oscar"))
    cfg = EnvConfig(num_envs=4, controller="oscar", seed=0, sample_state=sample_state)
    env = make_env("trace", "train", cfg, model)
    calls: dict[str, list] = {"encode": [], "dynamics": []}
    encode, dynamics = model.encode, model.dynamics

    def counted_encode(history):
        calls["encode"].append((history.data_ptr(), history.clone()))
        return encode(history)

    def counted_dynamics(q, qd, z=None):
        calls["dynamics"].append(z.clone())
        return dynamics(q, qd, z)

    model.encode, model.dynamics = counted_encode, counted_dynamics
    policy = torch.zeros(4, env.num_actions)
    with torch.inference_mode():
        for step in range(6):
            env.step(policy)
            assert len(calls["encode"]) == len(calls["dynamics"]) == step + 1
            ptr, window = calls["encode"][-1]
            buffer = env.history._buf
            assert buffer.data_ptr() <= ptr < buffer.data_ptr() + buffer.numel() * 4  # a view
            torch.testing.assert_close(env.dynamics_sample.history, window, rtol=0, atol=0)
            torch.testing.assert_close(calls["dynamics"][-1], encode(window), rtol=0, atol=0)
