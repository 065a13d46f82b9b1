"""Cup pouring: configs, the resized cup's geometry and collisions, particle physics (holding,
bouncing, pouring, missing), the knocked-over cup, observations, rewards, metric, checkpoints."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers.rotations import orientation_error, quat_to_matrix
from oscar.tasks import EnvConfig, make_env, run_episodes, task_config
from oscar.tasks.pour import (
    TABLE_TOP,
    PourEnv,
    hold_expert,
    offset_expert,
    pour_config,
    pour_expert,
)
from oscar.tasks.pour.cup import CupIndex, add_cup, cup_fields, pack_balls
from oscar.tasks.scripted import osc_command

UP = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)


def make(distribution="train", n=2, seed=0, **env) -> PourEnv:
    return make_env("pour", distribution, EnvConfig(num_envs=n, controller="osc", seed=seed, **env))


def in_pitcher(env: PourEnv) -> torch.Tensor:
    """(N, B) whether each ball's centre is inside the pitcher's cylinder."""
    be, t = env.backend, env.task
    rot = quat_to_matrix(be.body_quat("pitcher"))
    local = torch.einsum(
        "nij,nbi->nbj", rot, env.ball_positions() - be.body_pos("pitcher")[:, None]
    )
    rho, z = local[..., :2].norm(dim=-1), local[..., 2]
    return (rho < t.pitcher_radius) & (z > -1e-3) & (z < t.pitcher_height)


def place(env: PourEnv, name: str, pos: torch.Tensor) -> None:
    env.backend.set_free_body(torch.arange(env.num_envs), name, pos, UP.expand(env.num_envs, 4))


def gravity_step(env: PourEnv, steps: int) -> list[torch.Tensor]:
    """Single physics steps with the arm's gravity compensated; ball positions after each."""
    out = []
    for _ in range(steps):
        env.backend.step(env.backend.gravity.clone(), substeps=1)
        out.append(env.ball_positions().clone())
    return out


# -- configs and packing ------------------------------------------------------------------------
def test_distributions_carry_the_original_numbers():
    train = task_config("pour", "train")
    assert train.episode_length == 150 and train.num_balls == 10 and train.ball_radius == 0.011
    assert (train.pitcher_radius, train.pitcher_height, train.pitcher_mass) == (0.05, 0.18, 0.5)
    assert (train.cup_radius.low, train.cup_radius.high, train.cup_radius.log) == (
        0.045,
        0.065,
        False,
    )
    assert (train.cup_height.low, train.cup_height.high) == (0.10, 0.20)
    assert (train.ball_density.low, train.ball_density.high, train.ball_density.log) == (
        1000,
        20000,
        True,
    )
    zs = pour_config("zero_shot")
    assert zs.num_balls == 20 and zs.ball_density.low == zs.ball_density.high == 20000
    assert (zs.cup_radius.high, zs.cup_height.high, zs.pitcher_radius, zs.pitcher_mass) == (
        0.05,
        0.10,
        0.06,
        0.75,
    )
    assert zs.joints.damping.low == 0.1
    ft = pour_config("finetune")
    assert (ft.num_balls, ft.ball_radius, ft.cup_height.low) == (100, 0.0075, 0.15)
    with pytest.raises(ValueError, match=r"valid: \['train', 'zero_shot', 'finetune'\]"):
        pour_config("ood")
    with pytest.raises(ValueError, match="unknown solver"):
        PourEnv(EnvConfig(num_envs=1), dataclasses.replace(train, solver="dantzig"))


@pytest.mark.parametrize(
    ("count", "ball", "pitcher"), [(10, 0.011, 0.05), (20, 0.011, 0.06), (100, 0.0075, 0.06)]
)
def test_balls_are_packed_apart_inside_the_pitcher(count, ball, pitcher):
    pos = pack_balls(count, ball, pitcher, 0.18)
    assert pos.shape == (count, 3)
    gaps = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(count)
    assert gaps.min() >= 2 * ball
    assert (np.linalg.norm(pos[:, :2], axis=1) + ball <= pitcher).all()
    assert (pos[:, 2] - ball > 0).all() and (pos[:, 2] + ball < 0.18).all()
    with pytest.raises(ValueError, match="need"):
        pack_balls(200, 0.011, 0.05, 0.18)


# -- the resized cup ----------------------------------------------------------------------------
def _compiled_cup(radius, height):
    spec = mujoco.MjSpec()
    add_cup(spec, radius, height)
    return spec.compile()


@pytest.mark.parametrize(("radius", "height"), [(0.05, 0.13), (0.065, 0.2), (0.045, 0.1)])
def test_cup_fields_match_a_cup_compiled_at_that_size(radius, height):
    ref = _compiled_cup(0.055, 0.15)  # the layout the fields are written into
    index = CupIndex.from_model(ref, 32)
    fields = cup_fields(np.array([radius]), np.array([height]), 0.005, 1.0, 32, index)
    m = _compiled_cup(radius, height)
    for key in ("geom_size", "geom_pos", "geom_rbound", "geom_aabb"):
        np.testing.assert_allclose(fields[key][0], getattr(m, key)[index.geoms], atol=1e-12)
    np.testing.assert_allclose(fields["body_ipos"][0], m.body_ipos[index.body], atol=1e-12)

    # the same inertia tensor (the compiler may order the principal axes differently)
    def tensor(inertia, quat):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        return rot @ np.diag(inertia) @ rot.T

    np.testing.assert_allclose(
        tensor(fields["body_inertia"][0], fields["body_iquat"][0]),
        tensor(m.body_inertia[index.body], m.body_iquat[index.body]),
        atol=1e-10,
    )
    if np.allclose(m.body_iquat[index.body], [1, 0, 0, 0]):  # same frame: the same tree boxes
        adr, num = index.bvh_adr, index.bvh_child.shape[0]
        np.testing.assert_allclose(fields["bvh_aabb"][0], m.bvh_aabb[adr : adr + num], atol=1e-12)


def test_a_resized_cup_collides_at_its_new_size():
    env = make(n=2, reset_noise=0.0)
    t = env.task
    radius = torch.tensor([0.045, 0.065], dtype=torch.float64)
    height = torch.tensor([0.10, 0.20], dtype=torch.float64)
    env.set_cup_size(torch.arange(2), radius, height)
    cup = env.cup_pose()[0].clone()
    # ball0 over each env's own wall (+x), ball1 over the other env's wall (-x), 5 cm above
    for name, rho in (("ball0", radius), ("ball1", -radius.flip(0))):
        pos = cup.clone()
        pos[:, 0] += rho + rho.sign() * t.cup_wall / 2
        pos[:, 2] += height + t.ball_radius + 0.05
        place(env, name, pos)
    track = torch.stack(gravity_step(env, 70)) - cup[None, :, None, :]  # (T, N, B, 3)
    z = track[..., 2]
    first_bounce = torch.stack([z[:-1, e, 0][torch.diff(z[:, e, 0]) > 0][0] for e in range(2)])
    # on its own cup the ball lands on the rim (within the soft contact's penetration)
    torch.testing.assert_close(first_bounce, height + t.ball_radius, atol=4e-3, rtol=0)
    # over the small cup's wall radius the big cup is open: down to its floor; over the big
    # one's the small cup is not there: down beside it to the table (its surface is -wall/2)
    lowest = z[:, :, 1].min(dim=0).values
    assert lowest[1] < t.cup_wall / 2 + t.ball_radius + 2e-3 and lowest[0] < t.ball_radius
    rho = track[-1, :, 1, :2].norm(dim=-1)
    assert rho[1] < radius[1] and rho[0] > radius[0] + t.cup_wall


def test_cup_sizes_and_ball_densities_are_drawn_fresh_at_every_reset():
    cfg = dataclasses.replace(pour_config("train"), episode_length=3)
    env = make_env("pour", task_cfg=cfg, env=EnvConfig(num_envs=6, controller="osc", seed=2))
    t, be = env.task, env.backend
    first = (env.cup_radius.clone(), env.cup_height.clone(), env.ball_density.clone())
    for _ in range(3):
        env.step(torch.zeros(6, env.num_actions))
    for before, now, rng in zip(
        first,
        (env.cup_radius, env.cup_height, env.ball_density),
        (t.cup_radius, t.cup_height, t.ball_density),
        strict=True,
    ):
        assert rng.contains(now) and now.unique().numel() == 6 and not torch.equal(before, now)
    wall0 = be.model.geom("cup_wall0").id
    torch.testing.assert_close(
        be.model_field("geom_pos")[:, wall0, 0].clone(),
        env.cup_radius + t.cup_wall / 2,
    )
    mass = env.ball_density * 4 / 3 * math.pi * t.ball_radius**3
    torch.testing.assert_close(be.body_mass("ball3"), mass)
    cup, quat = env.cup_pose()
    assert (cup[:, 2] - TABLE_TOP - t.cup_wall / 2).abs().max() < 2e-3 and (
        quat[:, 0] > 0.999
    ).all()
    assert (
        (cup[:, :2] - torch.tensor(t.cup_center, dtype=torch.float64)).abs() <= t.cup_xy_range
    ).all()


# -- particle physics ---------------------------------------------------------------------------
def test_balls_bounce_with_a_restitution_of_about_one_half():
    env = make(n=3, reset_noise=0.0)
    drop = torch.tensor([0.05, 0.1, 0.2], dtype=torch.float64)
    pos = torch.tensor([[-0.2, 0.22, TABLE_TOP + env.task.ball_radius]] * 3, dtype=torch.float64)
    pos[:, 2] += drop
    place(env, "ball0", pos)
    z = torch.stack(gravity_step(env, 120))[:, :, 0, 2] - TABLE_TOP - env.task.ball_radius
    restitution = []
    for e in range(3):
        impact = int(torch.argmin(z[:60, e]))
        restitution.append(math.sqrt(z[impact:, e].max().item() / drop[e].item()))
    assert all(0.4 < r < 0.7 for r in restitution), restitution
    assert 0.45 < sum(restitution) / 3 < 0.65, restitution


@pytest.mark.parametrize(
    ("distribution", "noise"), [("train", 0.25), ("zero_shot", 0.0), ("finetune", 0.0)]
)
def test_no_ball_leaves_the_held_pitcher_in_three_seconds(distribution, noise):
    env = make(distribution, n=3 if distribution == "train" else 1, reset_noise=noise)
    assert in_pitcher(env).all()
    for _ in range(env.max_episode_length - 1):
        env.step(hold_expert(env))
        assert in_pitcher(env).all()
    assert (env.miss == 0).all() and (env.fill == 0).all()


def test_scripted_pour_fills_the_train_cup():
    fill = run_episodes(make(n=6, seed=1), pour_expert).metrics["fill_fraction"]
    assert fill.mean() > 0.6, fill


def test_pouring_20_cm_beside_the_cup_fills_nothing_and_misses_the_balls():
    env = make(n=6, seed=1)
    for _ in range(env.max_episode_length):
        _, _, dones, extras = env.step(offset_expert(env))
    end = {k: extras["log"][f"Metric/{k}"] for k in ("fill_fraction", "miss_fraction")}
    assert dones.all()
    assert (end["fill_fraction"] == 0).all() and end["miss_fraction"].mean() > 0.9, end


def test_a_cup_knocked_over_by_the_pitcher_is_tilted_and_gates_the_reward():
    env = make(n=1, reset_noise=0.0)
    be = env.backend
    env.set_cup_size(torch.tensor([0]), torch.tensor([0.05]), torch.tensor([0.2]))
    place(
        env,
        "cup",
        torch.tensor([[0.22, 0.0, TABLE_TOP + env.task.cup_wall / 2]], dtype=torch.float64),
    )
    start, quat = env.pitcher_start_pos.clone(), env.pitcher_start_quat.clone()
    low = start.clone()
    low[:, 0], low[:, 2] = -0.02, TABLE_TOP + 0.12  # down beside the cup, then sweep through it
    far = low.clone()
    far[:, 0] = 0.40
    tilts, rewards = [], []
    for k in range(120):
        s, s2 = min(k / 40, 1.0), min(max((k - 50) / 50, 0.0), 1.0)
        goal = start + s * (low - start) + s2 * (far - low)
        cmd = osc_command(env, goal - be.ee_pos, orientation_error(quat, be.ee_quat), kp=300.0)
        _, reward, *_ = env.step(cmd)
        tilts.append(env.get_observations()["policy"][0, -1].item())  # the cup tilt term
        rewards.append(reward.item())
    assert tilts[40] > 0.99 and min(tilts[-20:]) < 0.5 and max(tilts[-20:]) < 0.95
    assert max(rewards[-20:]) == 0.0  # the upright gate closes the reward
    assert env._episode_metrics(torch.tensor([0]))["cup_upright"].item() == 0.0


# -- observations, reward, metric ---------------------------------------------------------------
def test_observations_reward_and_fill_bookkeeping():
    env = make(n=2, reset_noise=0.0)
    t = env.task
    obs = env.get_observations()
    assert obs["policy"].shape == (2, 54) and env.observation_terms[-3:] == [
        "fill_fraction",
        "miss_fraction",
        "cup_tilt",
    ]
    assert obs["critic"].shape == (2, 54 + 22 + 1)
    # the pour pose's pitcher: axis forward and 30 deg up; the cup upright
    frame = obs["policy"][:, 36:]
    assert 0.45 < frame[0, 9] < 0.55 and frame[0, 3] > 0.8 and (frame[:, -1] > 0.999).all()
    # put 3 balls in env 0's cup, 2 on the table beside it, keep the rest in the pitcher
    cup = env.cup_pose()[0].clone()
    inside = cup.clone()
    inside[:, 2] += t.cup_wall / 2 + t.ball_radius + 1e-3
    for k, dy in enumerate((-0.024, 0.0, 0.024)):
        pos = inside.clone()
        pos[:, 1] += dy
        place(env, f"ball{k}", pos)
    for k, dy in ((3, 0.12), (4, -0.12)):
        pos = cup.clone()
        pos[:, 1] += dy
        pos[:, 2] = TABLE_TOP + t.ball_radius + 1e-3
        place(env, f"ball{k}", pos)
    env._advance()
    torch.testing.assert_close(env.fill, torch.full((2,), 0.3, dtype=torch.float64))
    torch.testing.assert_close(env.miss, torch.full((2,), 0.2, dtype=torch.float64))
    reward, terms = env._rewards()
    dxy = (env.ball_positions()[..., :2] - cup[:, None, :2]).norm(dim=-1)
    dist = (1 - torch.tanh(5 * dxy)).mean(dim=1)
    torch.testing.assert_close(reward, 1.0 * dist * 0.7 * 0.8 + 9.0 * 0.3)
    torch.testing.assert_close(terms["fill"], env.fill)


def test_checkpoint_resumes_bit_for_bit_with_the_cup_sizes():
    actions = [
        2 * torch.rand(2, 18, generator=torch.Generator().manual_seed(k)) - 1 for k in range(16)
    ]
    a = make(n=2, seed=0)
    for k in range(6):
        a.step(actions[k])
    state = a.state_dict()
    ref = [a.step(actions[k])[0]["policy"] for k in range(6, 16)]
    b = make(n=2, seed=5)  # other cups until the state is loaded
    b.load_state_dict(state)
    assert torch.equal(b.cup_radius, a.cup_radius) and torch.equal(b.cup_height, a.cup_height)
    for k, expected in zip(range(6, 16), ref, strict=True):
        assert torch.equal(b.step(actions[k])[0]["policy"], expected)
