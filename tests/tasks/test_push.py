"""Puck pushing: path sampling and geometry, per-env tiles, the progress rule, contact physics,
the reward, and the scripted OSC pusher."""

import math

import mujoco
import numpy as np
import pytest
import torch
from mujoco.batch import Batch

from oscar.tasks import EnvConfig, make_env, run_episodes
from oscar.tasks.push import (
    ARM_BODIES,
    TILE_HALF_HEIGHT,
    PushEnv,
    PushExpert,
    goal_platform_pos,
    push_config,
    sample_bend_paths,
    tile_centers,
)
from oscar.tasks.push.geometry import PATH_ORIGIN, PLATFORM_HALF, START_PLATFORM_POS
from oscar.tasks.rewards import reward_terms
from oscar.tasks.scripted import osc_command


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def make(distribution: str = "train", n: int = 2, seed: int = 0, controller: str = "osc"):
    return make_env("push", distribution, EnvConfig(num_envs=n, controller=controller, seed=seed))


def place_puck(env: PushEnv, pos: torch.Tensor, ids=None) -> None:
    """Put the puck at rest with its bottom on the surface under `pos` (n, 3: x, y, surface z)."""
    ids = torch.arange(env.num_envs) if ids is None else torch.as_tensor(ids)
    pos = pos.clone()
    pos[:, 2] += env.puck_half_height[ids] + 1e-4
    quat = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64).expand(len(ids), 4)
    env.backend.set_free_body(ids, "puck", pos, quat)


def on_tile(env: PushEnv, k: int) -> torch.Tensor:
    """(N, 3) the top centre of each env's path tile k."""
    top = env.tile_pos[:, k].clone()
    top[:, 2] += TILE_HALF_HEIGHT
    return top


def hold(env: PushEnv) -> torch.Tensor:
    """An OSC command that keeps the arm where it is."""
    n = env.num_envs
    return osc_command(
        env, torch.zeros(n, 3, dtype=torch.float64), torch.zeros(n, 3, dtype=torch.float64)
    )


def surface_under(env: PushEnv, xy: torch.Tensor) -> torch.Tensor:
    """(N,) m the height of the top surface under the points xy (N, 2): the start platform
    behind the path, a tile (the highest one whose square holds the point), the goal platform
    past the last tile, NaN where there is nothing."""
    t, half = env.task, env.task.path_width / 2 + 1e-9
    inside = ((env.tile_pos[..., :2] - xy[:, None]).abs() <= half).all(-1)  # (N, L)
    tops = torch.where(inside, env.tile_pos[..., 2] + TILE_HALF_HEIGHT, torch.nan)
    z = torch.where(inside.any(-1), tops.nan_to_num(-1.0).amax(-1), torch.nan)
    start_top = START_PLATFORM_POS[2] + PLATFORM_HALF[2]
    goal_top = goal_platform_pos(t)[2] + PLATFORM_HALF[2]
    z = torch.where(xy[:, 0] < PATH_ORIGIN[0], start_top, z)
    past = xy[:, 0] > env.tile_pos[:, -1, 0] + half
    return torch.where(past, goal_top, z)


def progress_reward(env: PushEnv) -> torch.Tensor:
    """(N,) the part of the push reward that pays for the puck's progress along the path:
    r_path completed + max(0.5 target r_path / tiles, r_goal goal), from the env's own terms."""
    t, v = env.task, reward_terms(env, env.reward_terms)
    shaping = 0.5 * v["target"] * t.r_path / t.num_tiles
    return t.r_path * v["completed"] + torch.maximum(shaping, t.r_goal * v["goal"])


# -- paths and geometry -------------------------------------------------------------------------
@pytest.mark.parametrize(("rows", "cols", "bend"), [(3, 6, 2), (3, 6, 3), (4, 7, 2)])
def test_bend1_paths_are_connected_in_the_grid_with_one_bend(rows, cols, bend):
    cells = sample_bend_paths(rows, cols, bend, 3000, gen())
    assert cells.shape == (3000, rows + bend, 2)
    assert (cells[..., 0] >= 0).all() and (cells[..., 0] < rows).all()
    assert (cells[..., 1] >= 0).all() and (cells[..., 1] < cols).all()
    steps = (cells[:, 1:] - cells[:, :-1]).abs().sum(-1)
    assert (steps == 1).all()  # 4-connected, no repeats
    assert (cells[:, 0, 0] == 0).all() and (cells[:, -1, 0] == rows - 1).all()
    moves_y = (cells[:, 1:, 1] != cells[:, :-1, 1]).sum(-1)
    assert (moves_y == bend).all()  # one run of `bend` sideways cells
    rows_of_sideways = torch.where(cells[:, 1:, 1] != cells[:, :-1, 1], cells[:, 1:, 0], -1)
    bend_row = rows_of_sideways.amax(-1)
    assert ((bend_row >= 1) & (bend_row <= rows - 2)).all()
    assert ((rows_of_sideways == bend_row[:, None]) | (rows_of_sideways == -1)).all()
    start = cells[:, 0, 1]
    assert not (start == cols // 2).any()  # the original skips the middle column
    for d in (-1, 1):  # both directions occur
        assert ((cells[:, -1, 1] - start) == d * bend).any()


def test_original_start_column_distribution_and_forced_directions():
    cells = sample_bend_paths(3, 6, 2, 6000, gen(1))
    start, d = cells[:, 0, 1], torch.sign(cells[:, -1, 1] - cells[:, 0, 1])
    freq = torch.bincount(start, minlength=6).double() / 6000
    torch.testing.assert_close(
        freq, torch.tensor([1, 1, 1, 0, 2, 1.0], dtype=torch.float64) / 6, atol=0.02, rtol=0
    )
    assert (d[start >= 4] == -1).all() and (d[start < 2] == 1).all()
    assert (cells[:, 1, 0] == 1).all() and (cells[:, 2, 0] == 1).all()  # bend row 1


def test_tile_centres_platforms_and_incline_follow_the_original_numbers():
    train = push_config("train")
    assert (train.rows, train.cols, train.num_tiles, train.episode_length) == (3, 6, 5, 300)
    cells = torch.tensor([[[0, 0], [1, 0], [1, 1], [1, 2], [2, 2]]])
    pos = tile_centers(train, cells)[0]
    torch.testing.assert_close(
        pos[0], torch.tensor([-0.105, -0.23, 1.025 - 0.025 - 0.0005], dtype=torch.float64)
    )
    torch.testing.assert_close(
        pos[4], torch.tensor([0.075, -0.05, 1.025 - 0.025 - 0.0025], dtype=torch.float64)
    )
    torch.testing.assert_close(
        torch.tensor(goal_platform_pos(train)), torch.tensor([0.22, 0.0, 0.9965])
    )
    fine = push_config("finetune")
    assert (fine.rows, fine.cols, fine.num_tiles, fine.path_width) == (3, 6, 6, 0.08)  # paper: 6
    cells = torch.tensor([[[0, 0], [1, 0], [1, 1], [1, 2], [1, 3], [2, 3]]])
    pos = tile_centers(fine, cells)[0]
    rise = pos[5, 2] - pos[4, 2]  # one row up the incline, 0.5 mm lower
    assert math.isclose(rise, 0.08 * math.sin(0.1) - 0.0005 * math.cos(0.1), abs_tol=1e-9)
    assert math.isclose(
        pos[5, 0] - pos[4, 0], 0.08 * math.cos(0.1) + 0.0005 * math.sin(0.1), abs_tol=1e-9
    )


def test_world_geoms_moved_through_geom_pos_do_not_collide_but_static_bodies_do():
    """Why the tiles are static bodies: the world body's bounding volume is fixed at compile
    time (from its geoms: here a floor and a platform, as in the scene), so a world geom moved
    per env is drawn there but never collides."""

    def scene(as_body: bool) -> mujoco.MjModel:
        spec = mujoco.MjSpec()
        world, box = spec.worldbody, mujoco.mjtGeom.mjGEOM_BOX
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
        world.add_geom(type=box, size=[0.1, 0.275, 0.025], pos=[-0.2, 0, 1])
        size = [0.045, 0.045, 0.025]
        if as_body:
            world.add_body(name="tile", pos=[0, 0, 1]).add_geom(type=box, size=size)
        else:
            world.add_geom(name="tile", type=box, size=size, pos=[0, 0, 1])
        puck = spec.worldbody.add_body(name="puck", pos=[0, 0, 1.04])
        puck.add_freejoint()
        puck.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.035, 0.014, 0], mass=0.3)
        return spec.compile()

    shift = np.array([0.5, 0.3, 0.2])
    final_z = {}
    for as_body in (False, True):
        m = scene(as_body)
        batch = Batch(m, 2, 1, persistent=True)
        if as_body:
            batch.expand("body_pos")[1, m.body("tile").id] += shift
        else:
            batch.expand("geom_pos")[1, m.geom("tile").id] += shift
        batch.reset()
        batch.bind("qpos")[1, :3] += shift
        batch.forward()
        batch.step(nstep=200)
        final_z[as_body] = batch.bind("qpos")[:, 2].copy()
    assert final_z[False][1] < 0.5  # fell through the moved world geom
    np.testing.assert_allclose(final_z[True], [1.039, 1.239], atol=1e-3)  # rests on the moved tile


def test_puck_at_rest_on_each_envs_moved_tiles_stays_there_with_several_contacts():
    env = make(n=3, seed=3)
    assert not (env.backend.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    assert not torch.equal(env.tile_pos[0], env.tile_pos[1]) or not torch.equal(
        env.tile_pos[1], env.tile_pos[2]
    )
    for k in range(env.task.num_tiles):  # the tile bodies are where each env's path says
        torch.testing.assert_close(env.backend.body_pos(f"tile{k}"), env.tile_pos[:, k])
    place_puck(env, on_tile(env, 2))
    start = env.backend.body_pos("puck").clone()
    for _ in range(50):
        env.step(hold(env))
    moved = (env.backend.body_pos("puck") - start).norm(dim=-1)
    assert (moved < 1e-3).all(), moved
    force = env.backend.contact_force("puck")
    torch.testing.assert_close(force[:, 2], 9.81 * env.puck_mass, rtol=0.02, atol=0.0)  # held up
    model = env.backend.model
    puck, tile = model.geom("puck_geom").id, model.geom("tile2_geom").id
    for i in range(3):
        data = env.backend.env_data(i)
        pairs = [{c.geom[0], c.geom[1]} for c in data.contact[: data.ncon]]
        assert pairs.count({puck, tile}) >= 3  # multi-CCD: a face contact, not one point


# -- progress, goal, reward -------------------------------------------------------------------
def test_progress_advances_tile_by_tile_and_goal_needs_the_goal_platform():
    env = make(n=2, seed=5)
    t = env.task
    place_puck(env, on_tile(env, 1))  # skipping tile 0 does not count
    env.step(hold(env))
    assert (env.tile_index == 0).all()
    for k in range(t.num_tiles):
        place_puck(env, on_tile(env, k))
        _, reward, _, extras = env.step(hold(env))
        assert (env.tile_index == k + 1).all()
        torch.testing.assert_close(
            extras["log"]["Reward/completed"],
            torch.tensor((k + 1) / t.num_tiles, dtype=torch.float64),
        )
    assert not env.goal_reached().any()  # on the last tile, not past it
    beyond = env.current_target()
    torch.testing.assert_close(
        beyond, env.tile_pos[:, -1] + torch.tensor([t.path_width, 0, 0], dtype=torch.float64)
    )
    goal_top = torch.tensor(goal_platform_pos(t), dtype=torch.float64) + torch.tensor(
        [0, 0, 0.025], dtype=torch.float64
    )
    spot = goal_top.expand(2, 3).clone()
    spot[:, 0] = beyond[:, 0] + 0.03
    spot[:, 1] = beyond[:, 1]
    place_puck(env, spot)
    _, reward, _, extras = env.step(hold(env))
    assert env.goal_reached().all()
    torch.testing.assert_close(reward, torch.full((2,), 5.0 + 10.0))  # 5 completed + 10 goal
    # a puck below the path never advances
    env2 = make(n=2, seed=5)
    low = on_tile(env2, 0)
    low[:, 2] -= 0.3
    place_puck(env2, low)
    env2.step(hold(env2))
    assert (env2.tile_index == 0).all() and env2.fell().all()


def test_progress_reward_rises_as_the_puck_moves_along_the_path_and_falls_off_it():
    """Ground truth: the sampled path. The puck, placed at rest every 1 cm along the line
    through the tile centres (from the start platform to the goal platform), must be paid more
    at every step (`completed` at each tile, the target term in between) and end with the goal;
    moved sideways off the path from its first tile it must be paid less at every step, with no
    tile gained."""
    env = make(n=3, seed=2)
    t, w = env.task, env.task.path_width
    x = torch.tensor([1.0, 0.0], dtype=torch.float64)
    first, last = env.tile_pos[:, 0, :2], env.tile_pos[:, -1, :2]
    waypoints = [first - 0.08 * x, *env.tile_pos[:, :, :2].unbind(1), last + (w + 0.05) * x]
    points = []
    for a, b in zip(waypoints[:-1], waypoints[1:], strict=False):
        steps = round(float((b - a).norm(dim=-1).max()) / 0.01)
        points += [a + (b - a) * k / steps for k in range(steps)]
    points.append(waypoints[-1])
    paid, index, goal = [], [], []
    for xy in points:
        place_puck(env, torch.cat((xy, surface_under(env, xy)[:, None]), dim=-1))
        env.step(hold(env))
        paid.append(progress_reward(env))
        index.append(env.tile_index.clone())
        goal.append(env.goal_reached())
    paid, index, goal = torch.stack(paid), torch.stack(index), torch.stack(goal)
    assert (index.diff(dim=0) >= 0).all() and (index.diff(dim=0) <= 1).all()
    assert (index[-1] == t.num_tiles).all() and goal[-1].all()
    for e in range(env.num_envs):  # more at every step until the goal, then the goal's pay
        first_goal = int(goal[:, e].nonzero()[0])
        assert (paid[: first_goal + 1, e].diff() > 0).all(), paid[:, e].diff()
        assert goal[first_goal:, e].all()
        torch.testing.assert_close(
            paid[first_goal:, e], torch.full_like(paid[first_goal:, e], t.r_path + t.r_goal)
        )
    # off the path: sideways from the first tile, away from the bend (no tile there)
    env = make(n=3, seed=2)
    place_puck(env, torch.cat((first, surface_under(env, first)[:, None]), dim=-1))
    env.step(hold(env))
    assert (env.tile_index == 1).all()
    away = -torch.sign(env.tile_pos[:, -1, 1] - env.tile_pos[:, 0, 1])
    off = []
    for k in range(1, 8):
        xy = first + torch.stack((torch.zeros(3, dtype=torch.float64), 0.01 * k * away), -1)
        place_puck(env, torch.cat((xy, env.tile_pos[:, 0, 2:] + TILE_HALF_HEIGHT), dim=-1))
        env.step(hold(env))
        off.append(progress_reward(env))
    off = torch.stack(off)
    assert (off.diff(dim=0) < 0).all() and (env.tile_index == 1).all()


def test_observations_and_privileged_terms():
    env = make(n=3)
    assert env.observation_terms == [
        "ee_pos",
        "ee_quat",
        "puck_tilt",
        "puck_pos",
        "puck_to_target",
        "completed",
    ]
    obs = env.get_observations()
    assert obs["policy"].shape == (3, 45)  # 15 per frame x 3, as the original
    assert obs["critic"].shape == (3, 45 + 22 + 5)
    frame = obs["policy"][:, 30:]
    torch.testing.assert_close(frame[:, 7], torch.ones(3))  # upright puck
    puck = env.backend.body_pos("puck")
    torch.testing.assert_close(frame[:, 11:14], (env.tile_pos[:, 0] - puck).float())


def test_randomization_per_env_resampled_at_reset_and_ood_values():
    env = make(n=6, seed=2)
    t, be = env.task, env.backend
    radius = env.puck_radius
    torch.testing.assert_close(
        radius.sort().values, 0.5 * torch.linspace(0.065, 0.075, 6, dtype=torch.float64)
    )
    m = be.model
    size = be.model_field("geom_size")[:, m.geom("puck_geom").id]
    np.testing.assert_allclose(size[:, :2], torch.stack((radius, 0.2 * env.puck_size), -1).numpy())
    torch.testing.assert_close(be.body_mass("puck"), env.puck_mass)
    torch.testing.assert_close(be.body_mass("weight"), env.weight_mass)
    assert t.weight_mass.contains(env.weight_mass) and t.puck_friction.contains(env.puck_mu)
    density = env.puck_mass / (math.pi * radius**2 * 0.4 * env.puck_size)
    assert t.puck_density.contains(density)
    friction = be.model_field("geom_friction")
    np.testing.assert_allclose(friction[:, m.geom("puck_geom").id, 0], env.puck_mu.numpy())
    np.testing.assert_allclose(
        friction[:, m.geom("tile3_geom").id, 0], (0.5 * (env.puck_mu + env.path_mu)).numpy()
    )
    before = (env.puck_mass.clone(), env.path_mu.clone(), env.tile_pos.clone())
    env._reset_envs(torch.arange(6))
    assert not torch.equal(env.puck_mass, before[0]) and not torch.equal(env.path_mu, before[1])
    torch.testing.assert_close(env.puck_radius, radius)  # the size is the env's for life
    ood = make("zero_shot", n=2)
    assert (ood.puck_radius == 0.0375).all() and (ood.weight_mass == 2.0).all()
    assert (ood.path_mu == 4.0).all() and (ood.puck_mu == 2.5).all()
    torch.testing.assert_close(
        ood.puck_mass, 20000 * math.pi * 0.0375**2 * 0.03 * torch.ones(2, dtype=torch.float64)
    )
    assert (ood.joint_params["damping"] == 0.1).all() and ood.task.r_goal == 5.0
    fine = make("finetune", n=2)
    assert fine.task.incline == 0.1 and fine.tile_pos.shape == (2, 6, 3)


# -- pushing physics with the scripted pusher -------------------------------------------------
@pytest.fixture(scope="module")
def first_segment():
    """The scripted pusher for 200 steps on 3 envs, with the contact readings of every step."""
    env = make(n=3, seed=11)
    rec = {"index": [], "weight": [], "arm": [], "contact": [], "mode": [], "command": []}
    expert = PushExpert(env)
    kp = torch.full((3, 6), expert.config.kp, dtype=torch.float64)
    for _ in range(200):
        delta, rot = expert.pose_delta(env)  # the physical command, before the policy's clip
        rec["command"].append(torch.cat((delta, rot, kp, torch.ones_like(kp)), dim=-1))
        _, _, _, extras = env.step(osc_command(env, delta, rot, kp=expert.config.kp))
        rec["index"].append(env.tile_index.clone())
        rec["weight"].append(env.backend.contact_force("weight").norm(dim=-1))
        rec["arm"].append(env.arm_contact_force())
        rec["contact"].append(extras["log"]["Reward/contact"])
        rec["mode"].append(expert.mode.clone())
    return env, {k: torch.stack(v) for k, v in rec.items()}


def test_scripted_pusher_advances_the_tile_index_along_the_first_segment(first_segment):
    env, rec = first_segment
    assert (rec["index"][-1] >= 2).all(), rec["index"][-1]  # tile (0, s) and the bend row's
    assert (rec["index"].diff(dim=0) >= 0).all()  # never goes back
    assert not env.fell().any()


def test_scripted_pusher_commands_lie_within_the_policys_action_bounds(first_segment):
    """The pusher advances the tiles through the policy's own interface (the clipped
    normalized command): its position deltas and gains never leave the controller's ranges, so
    a policy can express them; only a rare large turn of the weight is clipped."""
    env, rec = first_segment
    command, ctrl = rec["command"], env.controller  # (T, N, 18) physical
    low, high = ctrl.command_low.double(), ctrl.command_high.double()
    inside = (command >= low - 1e-9) & (command <= high + 1e-9)
    assert inside[..., :3].all() and inside[..., 6:].all()
    assert inside[..., 3:6].double().mean() > 0.99
    assert (command[..., :3].norm(dim=-1) > 0.05).any()  # the deltas are not all small


def test_contact_forces_nonzero_on_the_weight_while_pushing_zero_on_the_arm(first_segment):
    _, rec = first_segment
    pushing = rec["mode"] == 2
    assert (rec["weight"] * pushing).amax(dim=0).min() > 1.0  # N, every env pushed
    assert (rec["weight"][:5] == 0).all()  # in the air before the first push
    assert (rec["arm"] == 0).all()  # only the weight touches the puck
    assert rec["contact"].max() > 0  # the contact reward fires while pushing


class _SidewaysExpert(PushExpert):
    """Turns the wrong way at the bend: pushes the puck sideways where there is no tile."""

    def legs(self, env):
        ends, dirs = super().legs(env)
        corner = ends[:, 1]
        dirs[:, 2] = -dirs[:, 2]
        ends[:, 2] = corner + 0.3 * dirs[:, 2]
        return ends, dirs


def test_puck_pushed_sideways_off_the_path_falls_and_progress_stops():
    env = make(n=2, seed=11)
    expert = _SidewaysExpert(env)
    index_at_fall = torch.full((2,), -1)
    after = 0
    for _ in range(290):
        env.step(expert(env))
        falling = (env.backend.body_pos("puck")[:, 2] < env.tile_pos[:, 0, 2] - 0.02) & (
            index_at_fall < 0
        )
        index_at_fall[falling] = env.tile_index[falling]
        after += bool((index_at_fall >= 0).all())
        if after > 40:  # time to reach the floor
            break
    assert env.fell().all()
    assert (env.backend.body_pos("puck")[:, 2] < 0.5).all()  # on the floor
    assert (index_at_fall == 2).all() and (env.tile_index == 2).all()  # no progress after it


def test_pressing_down_on_the_puck_is_seen_by_the_pair_sensor_not_by_the_net_force():
    env = make(n=2, seed=4)
    spot = torch.tensor([[-0.22, 0.0, 1.025]], dtype=torch.float64).expand(2, 3)
    place_puck(env, spot)
    be = env.backend
    down = torch.tensor([0.0, 0.0, 1.0, 0.0], dtype=torch.float64).expand(2, 4)
    from oscar.controllers.rotations import orientation_error

    def goal_cmd(goal):
        return osc_command(
            env, (goal - be.ee_pos).clamp(-0.08, 0.08), orientation_error(down, be.ee_quat)
        )

    above = be.body_pos("puck") + torch.tensor([0.0, 0.0, 0.08], dtype=torch.float64)
    for _ in range(60):
        env.step(goal_cmd(above))
    assert (env.press_force() == 0).all()
    into = be.body_pos("puck") + torch.tensor([0.0, 0.0, 0.01], dtype=torch.float64)
    press, net = [], []
    for step in range(20):
        env.step(goal_cmd(into))
        if step >= 10:  # pressed by now; the weight's contact on the light puck chatters, so
            press.append(env.press_force())  # the checks take medians over 10 steps
            net.append(be.contact_force("puck")[:, 2])
    assert (torch.stack(press).median(dim=0).values > 10.0).all()
    # the puck's net contact force is still about its weight: the platform holds up both
    torch.testing.assert_close(
        torch.stack(net).median(dim=0).values, 9.81 * env.puck_mass, rtol=0.1, atol=0.3
    )


def test_scripted_pusher_completes_most_of_the_train_path_and_less_zero_shot():
    n = 6
    env = make(n=n, seed=1)
    train = run_episodes(env, PushExpert(env)).metrics["completed"]
    assert train.mean() >= 0.6, train
    env = make("zero_shot", n=n, seed=1)
    ood = run_episodes(env, PushExpert(env)).metrics["completed"]
    assert ood.mean() < train.mean()


def test_checkpoint_resumes_bit_for_bit_with_the_paths_and_puck_sizes():
    actions = [2 * torch.rand(2, 18, generator=gen(k)) - 1 for k in range(20)]
    a = make(n=2, seed=0)
    for k in range(8):
        a.step(actions[k])
    state = a.state_dict()
    ref = [a.step(actions[k])[0]["policy"] for k in range(8, 20)]
    b = make(n=2, seed=9)  # other paths and sizes until the state is loaded
    b.load_state_dict(state)
    assert torch.equal(b.tile_pos, a.tile_pos) and torch.equal(b.puck_size, a.puck_size)
    for k, expected in zip(range(8, 20), ref, strict=True):
        assert torch.equal(b.step(actions[k])[0]["policy"], expected)


def test_bad_names_list_the_valid_choices():
    with pytest.raises(ValueError, match=r"valid: \['train', 'zero_shot', 'finetune'\]"):
        push_config("ood")
    with pytest.raises(ValueError, match="bend_size"):
        sample_bend_paths(3, 3, 2, 1, gen())
    with pytest.raises(KeyError, match="no sensor named"):
        make(n=1).backend.sensor("nope")
    assert len(ARM_BODIES) == 8
