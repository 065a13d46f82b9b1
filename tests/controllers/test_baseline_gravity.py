"""The torque baselines' gravity compensation: the paper's (the arm's own links, the welded
pitcher excluded) by default in a task env, MuJoCo's exact one as the named alternative; the
difference is exactly the pitcher's gravity torque (MuJoCo's `mj_jacBodyCom` at its centre of
mass); configs saved before the choice existed keep the exact one."""

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import RobotState, make_controller, osc_config
from oscar.dynamics.nominal import NominalDynamics
from oscar.rl.config import TrainConfig, config_from_dict, config_to_dict
from oscar.rl.runs import load_config
from oscar.robot.panda import JOINT_LOWER, JOINT_UPPER
from oscar.tasks import EnvConfig, make_env, task_config

N = 4
RELEASED_OSC = "models/trace_osc"


def _env(controller: str, gravity: str):
    cfg = dataclasses.replace(task_config("trace", "train"), payload=True)
    env_cfg = EnvConfig(num_envs=N, controller=controller, seed=5, baseline_gravity=gravity)
    env = make_env("trace", "train", env_cfg, task_cfg=cfg)
    g = torch.Generator().manual_seed(2)
    low, high = torch.from_numpy(JOINT_LOWER), torch.from_numpy(JOINT_UPPER)
    q = low + (high - low) * torch.rand(N, 7, generator=g, dtype=torch.float64)
    env.backend.reset(torch.arange(N), q, 0.3 * torch.randn(N, 7, generator=g, dtype=torch.float64))
    return env


def _pitcher_gravity(env) -> np.ndarray:
    """(N, 7) N m the torque that holds the welded pitcher against gravity, -m Jp^T g_world."""
    out = np.zeros((N, 7))
    for i in range(N):
        model, data = env.backend.env_model(i), env.backend.env_data(i)
        mujoco.mj_forward(model, data)
        b = model.body("pitcher").id
        jp = np.zeros((3, model.nv))
        mujoco.mj_jacBodyCom(model, data, jp, None, b)
        out[i] = -model.body_mass[b] * jp[:, :7].T @ model.opt.gravity
    return out


def _torques(env, command: torch.Tensor) -> torch.Tensor:
    state = RobotState.from_backend(env.backend)
    env.controller.set_command(command, state)
    return env.controller.control(state, env.dynamics)


@pytest.mark.parametrize("controller", ["joint_torque", "osc_fixed", "osc"])
def test_links_gravity_leaves_out_exactly_the_pitcher(controller):
    envs = {gravity: _env(controller, gravity) for gravity in ("links", "exact")}
    links, exact = envs["links"], envs["exact"]
    assert isinstance(links.dynamics, NominalDynamics) and exact.dynamics is None
    assert links.controller.config.gravity == "links" and exact.controller.config.gravity == "exact"
    command = torch.zeros(N, links.num_actions, dtype=torch.float64)  # the law at rest on target
    if controller == "osc":
        command = 0.2 * torch.randn(N, 18, generator=torch.Generator().manual_seed(1)).double()
    pitcher = _pitcher_gravity(links)
    assert np.abs(pitcher).max() > 0.5  # the pitcher's weight matters at these poses
    torch.testing.assert_close(
        links.backend.gravity - links.dynamics.gravity(links.backend.q),
        torch.from_numpy(pitcher),
        rtol=0,
        atol=1e-9,
    )
    diff = _torques(exact, command) - _torques(links, command)
    torch.testing.assert_close(diff, torch.from_numpy(pitcher), rtol=0, atol=1e-8)
    if controller == "joint_torque":  # a zero command is the compensation alone
        torch.testing.assert_close(_torques(exact, command), exact.backend.gravity, rtol=0, atol=0)


def test_the_choice_is_a_run_setting_and_old_configs_keep_exact_gravity():
    assert TrainConfig().baseline_gravity == "links"
    cfg = TrainConfig(baseline_gravity="exact")
    assert config_from_dict(config_to_dict(cfg)) == cfg
    saved = config_to_dict(TrainConfig())
    del saved["baseline_gravity"]  # a config written before the field
    assert config_from_dict(saved).baseline_gravity == "exact"
    assert load_config(RELEASED_OSC).baseline_gravity == "exact"  # what it was trained with


def test_bad_choices_name_the_valid_ones():
    with pytest.raises(ValueError, match=r"baseline_gravity 'mass'.*'links', 'exact'"):
        _env("osc", "mass")
    with pytest.raises(ValueError, match=r"unknown gravity 'mass'.*'links', 'exact'"):
        make_controller("osc", osc_config(gravity="mass"))
    ctrl = make_controller("osc", osc_config(gravity="links"))
    assert ctrl.uses_dynamics_model
    env = _env("osc", "exact")
    state = RobotState.from_backend(env.backend)
    ctrl = make_controller("osc", osc_config(gravity="links"), N)
    ctrl.reset(torch.arange(N), state)
    ctrl.set_command(torch.zeros(N, 18, dtype=torch.float64), state)
    with pytest.raises(ValueError, match="links' gravity from a dynamics source"):
        ctrl.control(state)


def test_oscar_train_takes_baseline_gravity_and_a_resume_keeps_it(tmp_path, capsys, tiny_train):
    """`oscar train --baseline-gravity exact` trains with it (saved in the config, built into
    the env's controller); links without it; a resume refuses the other choice."""
    from oscar.cli import main
    from oscar.rl.runner import build_run

    for flags, expected in (([], "links"), (["--baseline-gravity", "exact"], "exact")):
        run = tmp_path / expected
        tiny_train(run, "joint_torque", *flags)
        cfg = load_config(run)
        assert cfg.baseline_gravity == expected
        assert build_run(cfg, num_envs=2).env.controller.config.gravity == expected
    with pytest.raises(SystemExit):
        main(
            [
                "train",
                "--resume",
                "--run-dir",
                str(tmp_path / "exact"),
                "--iterations",
                "2",
                "--baseline-gravity",
                "links",
            ]
        )
    assert "not --baseline-gravity links (the run's baseline_gravity is 'exact')" in (
        capsys.readouterr().err
    )
