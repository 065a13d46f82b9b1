"""Declared checkpoint state: an env restored from its state runs on exactly as it would have,
across episode ends, and the save and load of declared attributes copy what they declare."""

import dataclasses
from typing import ClassVar

import pytest
import torch

from oscar.robot.panda import PandaConfig
from oscar.tasks import EnvConfig, make_env, task_config
from oscar.tasks.checkpoint import load_state, save_state
from oscar.tasks.pour.config import pour_config
from oscar.tasks.pour.scene import build_pour_scene
from oscar.tasks.push.config import push_config
from oscar.tasks.push.scene import build_push_scene
from oscar.tasks.trace.config import trace_config
from oscar.tasks.trace.scene import build_trace_scene

CASES = [
    ("trace", "train", "osc"),  # payload, circles
    ("trace", "zero_shot", "joint_velocity"),  # squares, a controller with limits and targets
    ("pretrain", "arm", "oscar"),  # start poses drawn anywhere at resets, the oracle model
]


def _env(task: str, distribution: str, controller: str, seed: int, num_envs: int = 2):
    cfg = dataclasses.replace(task_config(task, distribution), episode_length=10)
    env_cfg = EnvConfig(num_envs=num_envs, controller=controller, seed=seed, nthread=1)
    dynamics = "oracle" if controller == "oscar" else None
    return make_env(task, distribution, env_cfg, dynamics, cfg)


def _actions(env, k: int) -> torch.Tensor:
    return (
        2 * torch.rand(env.num_envs, env.num_actions, generator=torch.Generator().manual_seed(k))
        - 1
    )


@pytest.mark.parametrize(("task", "distribution", "controller"), CASES)
def test_an_env_restored_from_its_state_runs_on_as_the_env_itself(task, distribution, controller):
    a = _env(task, distribution, controller, seed=0)
    for k in range(6):
        a.step(_actions(a, k))
    state = a.state_dict()
    reference = []
    for k in range(6, 16):  # through the episodes' end at step 10 and the resets after it
        obs, reward, dones, _ = a.step(_actions(a, k))
        reference.append((obs, reward, dones))
    assert any(dones.any() for _, _, dones in reference)
    b = _env(task, distribution, controller, seed=7)  # other draws until the state is loaded
    b.load_state_dict(state)
    for k, (obs, reward, dones) in zip(range(6, 16), reference, strict=True):
        obs_b, reward_b, dones_b, _ = b.step(_actions(b, k))
        for group in ("policy", "critic", "dynamics"):
            assert torch.equal(obs_b[group], obs[group]), (k, group)
        assert torch.equal(reward_b, reward) and torch.equal(dones_b, dones)


def test_a_state_of_another_number_of_envs_is_refused():
    state = _env("trace", "train", "osc", seed=0).state_dict()
    with pytest.raises(ValueError, match="the state is of 2 envs, this env has 3"):
        _env("trace", "train", "osc", seed=0, num_envs=3).load_state_dict(state)


class _Counter:
    checkpoint_state: ClassVar[tuple[str, ...]] = ("values", "parts", "steps", "note")

    def __init__(self):
        self.values = torch.zeros(3)
        self.parts = {"a": torch.ones(2)}
        self.steps = 0
        self.note = None  # not drawn yet: left out
        self.scratch = torch.ones(1)  # not declared: neither saved nor loaded


def test_save_and_load_copy_the_declared_attributes_only():
    obj = _Counter()
    obj.values += 1
    obj.steps = 4
    saved = save_state(obj)
    assert set(saved) == {"values", "parts", "steps"}
    obj.values += 1  # the saved copy does not move with the object
    obj.parts["a"] += 1
    other = _Counter()
    load_state(other, {**saved, "scratch": torch.zeros(1)}, torch.device("cpu"))
    assert torch.equal(other.values, torch.ones(3)) and other.steps == 4
    assert torch.equal(other.parts["a"], torch.ones(2)) and torch.equal(
        other.scratch, torch.ones(1)
    )
    other.values += 1
    assert torch.equal(saved["values"], torch.ones(3))  # loading copied it too
    load_state(other, {}, torch.device("cpu"))  # a state from before an attribute: it stays
    assert other.steps == 4
    obj.note = "text"
    with pytest.raises(TypeError, match="_Counter.note is a str"):
        save_state(obj)


@pytest.mark.parametrize(
    ("build", "task", "base"),
    [
        (build_trace_scene, trace_config(), (-0.45, 0.0, 1.425)),
        (build_push_scene, push_config(), (-0.55, 0.0, 0.925)),
        (build_pour_scene, pour_config(), (-0.45, 0.0, 1.275)),
    ],
)
def test_scene_builders_place_the_base_and_leave_the_callers_config(build, task, base):
    panda = PandaConfig(actuation="position")
    built = build(task, panda)
    scene = built[0] if isinstance(built, tuple) else built
    assert panda == PandaConfig(actuation="position")
    model = scene.spec.compile()
    assert tuple(model.body("link0").pos) == pytest.approx(base, abs=0)
    assert model.nu == 7 and model.actuator_biastype[0] != 0  # the caller's actuation: servos
