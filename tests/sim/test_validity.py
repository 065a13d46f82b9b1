"""The validity flags of a step (`arm_limit_hit`, `arm_world_contact`) on the CPU backend, in
scenes built for the test: which bodies count (`validity_bodies`), a joint-limit hit in a
substep the last one no longer sees, an arm-table contact flagged while the ball in the
declared pitcher is not (nor the pitcher on a shelf), the flags against a substep-by-substep
MuJoCo loop, and checkpoints without the sensors' history buffers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from oscar.robot.panda import DEFAULT_QPOS, JOINT_UPPER, LINK_NAMES, build_panda
from oscar.robot.payloads import attach_pitcher, attach_weight
from oscar.sim.mujoco_cpu import VALIDITY_SAMPLES, MujocoCpuBackend
from oscar.sim.scene import add_validity_sensors, validity_bodies

HOME = np.asarray(DEFAULT_QPOS["trace"])
J4 = 3  # joint4, whose upper limit is the one the tests press against
ENV = dict(contype=1, conaffinity=3)  # the world objects' collision class (oscar.robot.panda)
BOX = mujoco.mjtGeom.mjGEOM_BOX


def poses(n: int) -> torch.Tensor:
    return torch.from_numpy(np.tile(HOME, (n, 1)))


def hold(be: MujocoCpuBackend, target: torch.Tensor, steps: int) -> list[tuple[list, list]]:
    """Hold `target` for `steps` policy steps (gravity compensation and a computed-torque PD);
    the flags of each step."""
    flags = []
    for _ in range(steps):
        acc = 100.0 * (target - be.q) - 20.0 * be.qd
        be.step(be.gravity + torch.bmm(be.mass_matrix, acc[..., None])[..., 0], 4)
        flags.append((be.arm_limit_hit.tolist(), be.arm_world_contact.tolist()))
    return flags


def body_contacts(be: MujocoCpuBackend, env: int) -> set[tuple[str, str]]:
    """The (sorted) body-name pairs of env `env`'s contacts."""
    m, d = be.model, be.env_data(env)
    name = lambda g: m.body(int(m.geom_bodyid[g])).name  # noqa: E731
    return {tuple(sorted((name(c.geom[0]), name(c.geom[1])))) for c in d.contact[: d.ncon]}


def pitcher_scene(table: bool, shelf: bool) -> mujoco.MjSpec:
    """The Panda at the origin with the closed pitcher and a free ball; a static `table` box
    at link4's side at the home pose, a static `shelf` under the pitcher (2 mm deep)."""
    spec = build_panda()
    attach_pitcher(spec, lid=True)
    ball = spec.worldbody.add_body(name="ball", pos=[0.0, 0.0, 2.0])
    ball.add_freejoint()
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], mass=0.3, **ENV)
    if table:  # link4's capsule (radius 0.055) is centred at (0.143, 0, 0.627) at home
        body = spec.worldbody.add_body(name="table", pos=[0.143, 0.106, 0.627])
        body.add_geom(type=BOX, size=[0.05] * 3, **ENV)
    if shelf:  # the pitcher's lowest point is at z = 0.074 at home
        body = spec.worldbody.add_body(name="shelf", pos=[0.36, 0.0, 0.066])
        body.add_geom(type=BOX, size=[0.15, 0.15, 0.01], **ENV)
    return spec


def with_ball(be: MujocoCpuBackend, q: torch.Tensor) -> None:
    """Reset to poses `q` with the ball at the pitcher's centre."""
    n = q.shape[0]
    be.reset(torch.arange(n), q)
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64).expand(n, 4)
    be.set_free_body(torch.arange(n), "ball", be.site_pos("pitcher_site").clone(), quat)


def test_the_scene_says_which_bodies_are_arm_and_static():
    """Static: no joint on the way to the world (the world's geoms, link0, a welded tile, a mocap
    marker); arm: the links and the bodies welded below them but the payload; a pair for each
    arm body with geoms and each static body its geoms can touch."""
    spec = build_panda()
    attach_weight(spec, "box", (0.03, 0.03, 0.02), mass=1.0)
    tile = spec.worldbody.add_body(name="tile", pos=[0.5, 0.0, 0.01])
    tile.add_geom(type=BOX, size=[0.05, 0.05, 0.01], **ENV)
    puck = spec.worldbody.add_body(name="puck", pos=[0.5, 0.0, 0.05])
    puck.add_freejoint()
    puck.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.01, 0], mass=0.2, **ENV)
    marker = spec.worldbody.add_body(name="marker", mocap=True, pos=[0.0, 0.0, 1.0])
    marker.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0], contype=0, conaffinity=0)
    m = spec.compile()
    found = validity_bodies(m, payload_bodies=("weight",))
    names = lambda ids: [m.body(i).name for i in ids]  # noqa: E731
    assert names(found.arm) == [*LINK_NAMES[1:], "flange"]
    assert names(found.static) == ["world", "link0", "tile", "marker"]
    pairs = {(m.body(a).name, m.body(s).name) for a, s in found.pairs}
    # link0's geoms are of the arm's class (they never touch the arm), the marker's touch nothing
    assert pairs == {(link, s) for link in LINK_NAMES[1:] for s in ("world", "tile")}
    assert len(found.limited_joints) == 7
    assert "weight" in names(validity_bodies(m).arm)  # undeclared, it is part of the arm
    with pytest.raises(KeyError, match="payload bodies \\['cup'\\] are not in the scene"):
        validity_bodies(m, payload_bodies=("cup",))
    sensors = add_validity_sensors(spec, payload_bodies=("weight",))
    assert len(sensors.limits) == 7 and len(sensors.contacts) == len(pairs)


def test_a_joint_limit_hit_in_an_early_substep_is_flagged():
    """joint4 starts 2 mm beyond its upper limit, at rest under gravity compensation: the limit
    pushes it back during the first substeps and no longer in the last, whose sensor reads
    zero; the step is flagged all the same. An arm away from its limits is not."""
    be = MujocoCpuBackend(build_panda(), 2, home_qpos=HOME)
    q = poses(2)
    q[0, J4] = JOINT_UPPER[J4] + 0.002
    be.reset(torch.arange(2), q)
    be.step(be.gravity.clone(), 4)
    limit_j4 = be.sensor("validity_limit_joint4")[:, 0]
    assert be.arm_limit_hit.tolist() == [True, False]
    assert limit_j4[0] == 0.0  # the last substep's reading: no force any more
    assert not be.arm_world_contact.any()


def test_an_arm_table_contact_is_flagged_and_the_ball_in_the_pitcher_is_not():
    """The arm presses link4 against the table (its target turned 0.05 rad into it from home):
    flagged, once the first contact's rebound has settled. Turned away (joint1 - 0.8 rad) the
    arm touches nothing static: never flagged, though the ball lies in the pitcher all along."""
    be = MujocoCpuBackend(
        pitcher_scene(table=True, shelf=False),
        2,
        home_qpos=HOME,
        ee_site="pitcher_site",
        payload_bodies=("pitcher",),
    )
    q = poses(2)
    q[1, 0] -= 0.8
    with_ball(be, q)
    target = q.clone()
    target[0, 0] += 0.05
    flags = hold(be, target, 20)
    assert all(contact[0] for _, contact in flags[10:])
    assert not any(contact[1] or any(limit) for limit, contact in flags)
    assert ("link4", "table") in body_contacts(be, 0)
    assert body_contacts(be, 1) == {("ball", "pitcher")}  # the task's contact: no flag


def test_the_declared_payload_on_a_shelf_is_not_an_arm_world_contact():
    """The pitcher rests on a static shelf: no flag while it is a declared payload; the same
    scene with the pitcher taken for part of the arm flags it."""
    q = poses(1)
    for payloads, expected in ((("pitcher",), False), ((), True)):
        be = MujocoCpuBackend(
            pitcher_scene(table=False, shelf=True),
            1,
            home_qpos=HOME,
            ee_site="pitcher_site",
            payload_bodies=payloads,
        )
        with_ball(be, q)
        flags = hold(be, q, 5)
        assert all(contact == [expected] for _, contact in flags), payloads
        assert ("pitcher", "shelf") in body_contacts(be, 0)


@pytest.mark.parametrize(("substeps", "persistent"), [(4, True), (3, True), (6, True), (4, False)])
def test_the_flags_are_the_or_over_a_substep_by_substep_loop(substeps, persistent):
    """Random torques (up to the limits, the arm at its limits and on the table most steps):
    each step's flags are those of MuJoCo's own loop of `substeps` mj_step calls, the sensors
    read after each; for fewer substeps than the history holds, for more (two batch calls),
    and on the per-thread batch; the states stay the loop's, bit for bit."""
    n = 6
    be = MujocoCpuBackend(
        pitcher_scene(table=True, shelf=False),
        n,
        home_qpos=HOME,
        ee_site="pitcher_site",
        payload_bodies=("pitcher",),
        persistent=persistent,
    )
    with_ball(be, poses(n))
    model, datas = be.env_model(0), [be.env_data(e) for e in range(n)]
    columns = {
        key: np.concatenate(
            [
                np.arange(model.sensor_adr[s], model.sensor_adr[s] + model.sensor_dim[s])
                for s in (model.sensor(name).id for name in names)
            ]
        )
        for key, names in (("limit", be._validity.limits), ("contact", be._validity.contacts))
    }
    rng = np.random.default_rng(substeps)
    seen = np.zeros(2)
    for _ in range(40):
        ctrl = torch.from_numpy(rng.normal(scale=40.0, size=(n, 7)))
        be.step(ctrl, substeps)
        for env, data in enumerate(datas):
            data.ctrl[:7] = ctrl[env].numpy()
            acted = {"limit": False, "contact": False}
            for _ in range(substeps):
                mujoco.mj_step(model, data)
                for key, cols in columns.items():
                    acted[key] |= bool((data.sensordata[cols] != 0).any())
            np.testing.assert_array_equal(data.qpos, be.qpos[env].numpy())
            assert acted["limit"] == bool(be.arm_limit_hit[env])
            assert acted["contact"] == bool(be.arm_world_contact[env])
        seen += [be.arm_limit_hit.any(), be.arm_world_contact.any()]
    assert seen.min() > 0  # both flags occurred


def test_checkpoints_leave_out_the_history_buffers_and_resume_exactly():
    """The saved state is MuJoCo's integration state of the scene without the history buffers
    (as the Warp backend's and older checkpoints); a backend restored from it steps and flags
    as the one that saved it."""
    spec = pitcher_scene(table=True, shelf=False)
    plain = spec.copy()
    add_validity_sensors(plain, ("pitcher",))  # the same sensors, without history buffers
    width = mujoco.mj_stateSize(plain.compile(), mujoco.mjtState.mjSTATE_INTEGRATION)

    def make() -> MujocoCpuBackend:
        return MujocoCpuBackend(
            spec, 3, home_qpos=HOME, ee_site="pitcher_site", payload_bodies=("pitcher",)
        )

    be = make()
    assert be.model.nhistory > 0 and be._batch.nstate > width
    with_ball(be, poses(3))
    rng = np.random.default_rng(0)
    torques = [torch.from_numpy(rng.normal(scale=40.0, size=(3, 7))) for _ in range(12)]
    for ctrl in torques[:6]:
        be.step(ctrl)
    state = be.state_dict()
    assert state["state"].shape == (3, width)
    twin = make()
    twin.load_state_dict(state)
    for ctrl in torques[6:]:
        be.step(ctrl)
        twin.step(ctrl)
        assert torch.equal(twin.qpos, be.qpos)
        assert torch.equal(twin.arm_limit_hit, be.arm_limit_hit)
        assert torch.equal(twin.arm_world_contact, be.arm_world_contact)
    assert VALIDITY_SAMPLES == 4  # the stock substeps fit one batch call
