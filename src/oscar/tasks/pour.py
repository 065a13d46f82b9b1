"""Cup pouring (the paper's section V-A, the original's `Pour` task).

The arm carries an open pitcher with small frictionless balls in it and must pour them into a
cup on the table without spilling; the cup is a free body that can be knocked over. Training
randomizes the cup's radius, height and position, the balls' density and the arm's joint
parameters at every reset; zero-shot pours 20 of the heaviest balls from a wider, heavier
pitcher into a small fixed cup with out-of-distribution joints; finetuning pours 100 small
balls.

Scene (the original's numbers, world frame, m): a table 0.6 x 0.6 x 0.05 centred at (0, 0, 1.0),
top at z = 1.025; the robot on a stand 0.2 x 0.2 x 0.25 centred at (-0.5, 0, 1.15), base at
(-0.45, 0, 1.275). The cup stands on the table at (0.10, 0) + U(-0.15, 0.15) per axis.

Pitcher mount and pour direction: the pitcher hangs off the flange by its side (the original's
link7 mount, `attach_pitcher`'s default): its axis is the flange's -x, perpendicular to the
flange axis. At the pour default pose (`DEFAULT_QPOS["pour"]`, joint 6 at 3.3416, the trace
pose's 2.9416 + 0.4) the axis lies in the arm's vertical plane and points forward and up, 30 deg
above horizontal (pitcher tilt cos 0.50), so the balls rest against the base and the lower wall.
Joint 6's axis is then world -y: lowering q6 (a rotation about world +y) lowers the mouth and
pours; the scripted expert commands that rotation in task space about the pitcher's centre.
The controlled end-effector site is `pitcher_site`, on the pitcher axis at mid-height (the
original controls its pitcher frame there). The original's 0.25 rad joint noise at reset can
tip this pre-tilted pitcher past the angle where it spills; such reset poses are pulled toward
the default pose (`PourTaskConfig.min_start_tilt`).

Particles: the balls are spheres with condim 1 (frictionless, as the original) and geom
priority 1, so every contact they make is frictionless and uses their `solref`: a damping ratio
of 0.2 gives a restitution of 0.54 +- 0.07 (`PourTaskConfig.ball_solref`). At reset they are
packed as the original packs them (`pack_balls`), in the pitcher's pose of that moment. The
solver is CG (`shared/reference/machine-benchmarks.md` section 2c): with the 100 finetune balls
in the pitcher it steps ~2x faster than Newton (measured here, 1.3k against 0.7k steps/s on
one core), whose Hessian fills in through the welded pitcher. With the 10 train balls Newton is
15-35 % faster; CG is kept for every distribution, so that a policy is evaluated and finetuned
with the contact solver it was trained with.

Per-env cup sizes: geometry scaling of one compiled model, see `oscar.tasks.pour_cup`.

Observations per frame (18, stacked x3 = 54), positions relative to the robot base: pitcher
position (3), its axis and its x axis (3 + 3: the original's quaternion as two rotation-matrix
columns, which are continuous), pitcher tilt (1: cos of the axis to world up), cup position (3:
the centre of its base), cup radius (1), cup height (1), fill and miss fractions (1 + 1), cup
tilt (1: cos of the cup axis to world up).

Ball bookkeeping, in the cup's frame (its base centre, its axis), per ball at centre p:
  inside: horizontal distance to the axis rho < r_cup and 0 < z < h_cup;
  missed: rho >= r_cup and z < h_cup (on the table or the floor beside the cup);
  fill / miss: the fractions of balls inside / missed.
(The original tests z - r_ball > 0 in world axes; the cup frame keeps a tipped cup honest, and
the base centre as the floor keeps a ball resting on a soft contact counted.)

Reward (every step, the original's): with dxy the balls' horizontal distances to the cup centre
and up = [cup tilt > 0.95],
  r = 1.0 mean(1 - tanh(5 dxy)) (1 - fill) (1 - miss) up + 9.0 fill up.
No early termination; episodes are 150 steps (3 s).

Metric "% filled": `fill_fraction`, the fraction of balls inside the cup at the episode's last
step (logged as `Metric/fill_fraction` at the episode end), with `miss_fraction` and
`cup_upright`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from oscar.controllers.rotations import (
    orientation_error,
    quat_from_rotvec,
    quat_mul,
    quat_to_matrix,
)
from oscar.robot.panda import (
    DEFAULT_QPOS,
    ENV_CONAFFINITY,
    ENV_CONTYPE,
    PandaConfig,
    add_lookat_camera,
    build_panda,
)
from oscar.robot.payloads import attach_pitcher
from oscar.sim.randomization import Range, fixed, joint_randomization
from oscar.tasks.base import EnvConfig, Scene, TaskConfig, TaskEnv
from oscar.tasks.pour_cup import (
    CupIndex,
    add_balls,
    add_cup,
    cup_fields,
    pack_balls,
    write_cup_fields,
)
from oscar.tasks.scripted import osc_command
from oscar.tasks.trace import add_stand

ROBOT_BASE = (-0.45, 0.0, 1.275)
"""m the pour robot base, world frame."""
TABLE_POS = (0.0, 0.0, 1.0)
"""m centre of the pour table."""
TABLE_HALF = (0.3, 0.3, 0.025)
"""m half extents of the pour table."""
TABLE_TOP = TABLE_POS[2] + TABLE_HALF[2]
"""m height of the table top."""
_SOLVERS = {
    "cg": mujoco.mjtSolver.mjSOL_CG,
    "newton": mujoco.mjtSolver.mjSOL_NEWTON,
    "pgs": mujoco.mjtSolver.mjSOL_PGS,
}


@dataclass
class PourTaskConfig(TaskConfig):
    """A cup-pouring distribution."""

    name: str = "pour"
    episode_length: int = 150
    default_qpos: tuple[float, ...] = field(default_factory=lambda: tuple(DEFAULT_QPOS["pour"]))
    pitcher_radius: float = 0.05
    """m inner radius of the open pitcher."""
    pitcher_height: float = 0.18
    """m height of the pitcher's wall."""
    pitcher_wall: float = 0.005
    """m wall and base thickness of the pitcher."""
    pitcher_mass: float = 0.5
    """kg pitcher mass."""
    num_balls: int = 10
    """Balls in the pitcher."""
    ball_radius: float = 0.011
    """m ball radius."""
    ball_density: Range = field(default_factory=lambda: Range(1000.0, 20000.0))
    """kg/m^3 ball density, log-uniform per env at every reset (one value for all its balls)."""
    ball_solref: tuple[float, float] = (0.03, 0.2)
    """Contact (time constant s, damping ratio) of every contact a ball makes. A damping ratio
    of 0.2 makes it bounce with a restitution of 0.54 +- 0.07 (drops of 3-25 cm onto the table,
    measured; the original's 0.5). At the 5 ms step a shorter time constant makes the bounce
    erratic (0.02: 0.59 +- 0.16, up to 1.1), a longer one softer (0.04: peak penetration 13 mm
    at 2.2 m/s, against 10 mm)."""
    cup_radius: Range = field(default_factory=lambda: Range(0.045, 0.065, log=False))
    """m inner radius of the cup, uniform per env at every reset."""
    cup_height: Range = field(default_factory=lambda: Range(0.10, 0.20, log=False))
    """m rim height of the cup above its base, uniform per env at every reset."""
    cup_wall: float = 0.005
    """m wall and base thickness of the cup."""
    cup_mass: float = 1.0
    """kg cup mass."""
    cup_slices: int = 32
    """Wall boxes around the cup."""
    cup_center: tuple[float, float] = (0.10, 0.0)
    """m centre of the cup's placement on the table (x, y)."""
    cup_xy_range: float = 0.15
    """m the cup is placed at cup_center + U(-range, range) per axis at every reset."""
    min_start_tilt: float = 0.25
    """A reset pose whose pitcher tilt (cos of its axis to world up; 0.50 at the default pose) is
    below this is pulled halfway toward the default pose until it is not. The original's 0.25
    rad joint noise on its pre-tilted pitcher tips ~4 % of train pitchers (10 balls spill below
    0.17) and ~30 % of finetune ones (100 balls spill below ~0.37) far enough to spill at the
    start, episodes that could not be won. 0.25 changes 14 % of the reset poses, finetune's 0.4
    35 %."""
    upright_cos: float = 0.95
    """The cup counts as upright while cos(cup axis, world up) is above this."""
    r_dist_scale: float = 1.0
    """Weight of the balls-near-cup shaping term."""
    r_fill_scale: float = 9.0
    """Weight of the fill fraction."""
    solver: str = "cg"
    """Constraint solver: "cg" (the default, fast with many particles), "newton" or "pgs"."""
    solver_iterations: int = 100
    """Maximum solver iterations per physics step (MuJoCo's default 100)."""
    solver_tolerance: float = 1e-8
    """Solver tolerance (MuJoCo's default 1e-8)."""


def pour_config(distribution: str = "train") -> PourTaskConfig:
    """The original's pour distributions (`shared/reference/oscar-original.md` section 2.2).

    "train": 10 balls of r 0.011, density 1000-20000, cup r 0.045-0.065 and h 0.10-0.20 drawn
    fresh per reset (the original's fixed per-env grid, which overflowed to h 0.297, is not
    copied). "zero_shot": 20 balls at 20000, a fixed cup r 0.05 h 0.10, a wider and heavier
    pitcher (r 0.06, 0.75 kg), out-of-distribution joints. "finetune": as zero_shot with 100 balls
    of r 0.0075 and a cup h 0.15.
    """
    if distribution == "train":
        return PourTaskConfig(distribution="train", joints=joint_randomization("train"))
    if distribution in ("zero_shot", "finetune"):
        finetune = distribution == "finetune"
        return PourTaskConfig(
            distribution=distribution,
            pitcher_radius=0.06,
            pitcher_mass=0.75,
            num_balls=100 if finetune else 20,
            ball_radius=0.0075 if finetune else 0.011,
            ball_density=fixed(20000.0),
            cup_radius=fixed(0.05),
            cup_height=fixed(0.15 if finetune else 0.10),
            min_start_tilt=0.4 if finetune else 0.25,
            joints=joint_randomization(distribution),
        )
    raise ValueError(
        f"unknown pour distribution {distribution!r}; valid: ['train', 'zero_shot', 'finetune']"
    )


class PourEnv(TaskEnv):
    """Pour balls from a pitcher into a cup that can be missed and knocked over."""

    task: PourTaskConfig

    def __init__(self, cfg: EnvConfig, task: PourTaskConfig | None = None, dynamics=None):
        task = task or pour_config("train")
        if task.solver not in _SOLVERS:
            raise ValueError(f"unknown solver {task.solver!r}; valid: {sorted(_SOLVERS)}")
        if task.num_balls < 1:
            raise ValueError(f"num_balls must be at least 1, got {task.num_balls}")
        self.ball_local = torch.from_numpy(
            pack_balls(task.num_balls, task.ball_radius, task.pitcher_radius, task.pitcher_height)
        )
        """(B, 3) m where the balls are placed at reset, pitcher frame (base at the origin)."""
        n = cfg.num_envs
        self.base_pos = torch.tensor(ROBOT_BASE, dtype=torch.float64)
        self.cup_radius = torch.zeros(n, dtype=torch.float64)
        """(N,) m this episode's inner cup radius."""
        self.cup_height = torch.zeros(n, dtype=torch.float64)
        """(N,) m this episode's cup rim height."""
        self.ball_density = torch.ones(n, dtype=torch.float64)
        """(N,) kg/m^3 this episode's ball density."""
        self.fill = torch.zeros(n, dtype=torch.float64)
        """(N,) fraction of balls inside the cup, after the last step."""
        self.miss = torch.zeros(n, dtype=torch.float64)
        """(N,) fraction of balls missed (beside the cup, below its rim), after the last step."""
        self.pitcher_start_pos = torch.zeros(n, 3, dtype=torch.float64)
        """(N, 3) m the pitcher site at the episode's start (for scripted policies)."""
        self.pitcher_start_quat = torch.zeros(n, 4, dtype=torch.float64)
        """(N, 4) the pitcher's orientation at the episode's start (for scripted policies)."""
        self._cup: CupIndex | None = None
        super().__init__(cfg, task, dynamics)

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        t = self.task
        panda.base_pos = ROBOT_BASE
        spec = build_panda(panda)
        spec.option.solver = _SOLVERS[t.solver]
        spec.option.iterations = t.solver_iterations
        spec.option.tolerance = t.solver_tolerance
        add_stand(spec, ROBOT_BASE)
        common = dict(contype=ENV_CONTYPE, conaffinity=ENV_CONAFFINITY, rgba=[0.55, 0.42, 0.3, 1.0])
        world = spec.worldbody
        world.add_geom(
            name="pour_table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(TABLE_HALF),
            pos=list(TABLE_POS),
            **common,
        )
        leg = (TABLE_POS[2] - TABLE_HALF[2]) / 2
        world.add_geom(
            name="pour_table_leg",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.05, 0.05, leg],
            pos=[TABLE_POS[0], TABLE_POS[1], leg],
            **common,
        )
        attach_pitcher(
            spec,
            radius=t.pitcher_radius,
            height=t.pitcher_height,
            wall=t.pitcher_wall,
            mass=t.pitcher_mass,
            lid=False,
        )
        mid = lambda r: 0.5 * (r.low + r.high)  # noqa: E731 - compiled size; resets resize it
        add_cup(
            spec,
            mid(t.cup_radius),
            mid(t.cup_height),
            wall=t.cup_wall,
            mass=t.cup_mass,
            slices=t.cup_slices,
            pos=(*t.cup_center, TABLE_TOP + t.cup_wall / 2),
        )
        self.ball_names = add_balls(spec, t.num_balls, t.ball_radius, t.ball_solref)
        # the default camera, aimed at the table
        spec.delete(spec.camera("front"))
        add_lookat_camera(spec, "front", np.array([0.85, -1.2, 1.85]), np.array([-0.05, 0.0, 1.3]))
        return Scene(spec, ee_site="pitcher_site")

    def _layout(self) -> None:
        """Model indices, once the backend exists."""
        be, t = self.backend, self.task
        m = be.model
        self._cup = CupIndex.from_model(m, t.cup_slices)
        cup_joint = m.joint("cup_joint").id
        self._cup_qpos = int(m.jnt_qposadr[cup_joint])
        self._cup_dof = int(m.jnt_dofadr[cup_joint])
        joints = [m.joint(f"{b}_joint").id for b in self.ball_names]
        self._ball_qpos = torch.tensor([int(m.jnt_qposadr[j]) for j in joints])
        self._ball_dof = torch.tensor([int(m.jnt_dofadr[j]) for j in joints])
        self._ball_bodies = np.array([m.body(b).id for b in self.ball_names])
        # the pitcher's orientation at the noiseless default pose: the expert's reference
        data = mujoco.MjData(m)
        data.qpos[:7] = t.default_qpos
        mujoco.mj_kinematics(m, data)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.site("pitcher_site").xmat)
        self.pitcher_home_quat = torch.from_numpy(quat)
        """(4,) the pitcher's orientation at the task's default pose."""
        # position columns of every ball's free joint in qpos, (B, 3)
        self._ball_pos_cols = self._ball_qpos[:, None] + torch.arange(3)

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        if self._cup is None:
            self._layout()
        n = env_ids.numel()
        if n == 0:
            return
        be, t, g = self.backend, self.task, self.generator
        self._upright_start(env_ids)
        ids = env_ids.cpu().numpy().astype(np.int64)
        radius = t.cup_radius.sample((n,), g)
        height = t.cup_height.sample((n,), g)
        xy = torch.tensor(t.cup_center, dtype=torch.float64) + t.cup_xy_range * (
            2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1
        )
        density = t.ball_density.sample((n,), g)
        self.ball_density[env_ids] = density

        self._write_cup(ids, radius, height)
        mass = (density * (4.0 / 3.0) * math.pi * t.ball_radius**3).numpy()
        be.model_field("body_mass")[ids[:, None], self._ball_bodies[None, :]] = mass[:, None]
        be.model_field("body_inertia")[ids[:, None], self._ball_bodies[None, :]] = (
            0.4 * mass * t.ball_radius**2
        )[:, None, None]
        be.set_const(env_ids)

        # the cup upright on the table, the balls packed in the pitcher as it is now
        qpos, qvel = be.qpos, be.qvel
        cup = torch.cat(
            (
                xy,
                torch.full((n, 1), TABLE_TOP + t.cup_wall / 2, dtype=torch.float64),
                torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64).expand(n, 4),
            ),
            dim=-1,
        )
        qpos[env_ids, self._cup_qpos : self._cup_qpos + 7] = cup
        qvel[env_ids, self._cup_dof : self._cup_dof + 6] = 0.0
        p_pos = be.body_pos("pitcher")[env_ids]
        p_rot = quat_to_matrix(be.body_quat("pitcher")[env_ids])
        balls = p_pos[:, None, :] + torch.einsum("nij,bj->nbi", p_rot, self.ball_local)
        rows = env_ids[:, None, None]
        qpos[rows, self._ball_pos_cols[None]] = balls
        quat_cols = self._ball_qpos[:, None] + torch.arange(3, 7)
        qpos[rows, quat_cols[None]] = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
        dof_cols = self._ball_dof[:, None] + torch.arange(6)
        qvel[rows, dof_cols[None]] = 0.0
        be.forward(env_ids)
        self.pitcher_start_pos[env_ids] = be.ee_pos[env_ids]
        self.pitcher_start_quat[env_ids] = be.ee_quat[env_ids]
        self._advance()  # fill, miss and tilt of the new episodes (the others are unchanged)

    def _write_cup(self, ids: np.ndarray, radius: torch.Tensor, height: torch.Tensor) -> None:
        t = self.task
        fields = cup_fields(
            radius.numpy(), height.numpy(), t.cup_wall, t.cup_mass, t.cup_slices, self._cup
        )
        write_cup_fields(self.backend, ids, fields, self._cup)
        self.cup_radius[ids], self.cup_height[ids] = radius, height

    def set_cup_size(
        self, env_ids: torch.Tensor, radius: torch.Tensor, height: torch.Tensor
    ) -> None:
        """Resize the cups of some envs now (n,) m (resets draw them from the task's ranges);
        the cups keep their poses."""
        ids = torch.as_tensor(env_ids).cpu().numpy().astype(np.int64)
        self._write_cup(ids, torch.as_tensor(radius, dtype=torch.float64).expand(ids.size),
                        torch.as_tensor(height, dtype=torch.float64).expand(ids.size))  # fmt: skip
        self.backend.set_const(ids)
        self.backend.forward(ids)
        self._advance()

    def _upright_start(self, env_ids: torch.Tensor) -> None:
        """Pull reset poses that tip the pitcher past `min_start_tilt` toward the default."""
        be = self.backend
        default = self.default_qpos
        for scale in (0.5, 0.25, 0.0):
            tilt = quat_to_matrix(be.ee_quat[env_ids])[:, 2, 2]
            bad = env_ids[tilt < self.task.min_start_tilt]
            if bad.numel() == 0:
                return
            be.reset(bad, default + scale * (be.q[bad] - default))

    # -- per step -----------------------------------------------------------------------------
    def ball_positions(self) -> torch.Tensor:
        """(N, B, 3) m the balls' centres, world frame."""
        return self.backend.qpos[:, self._ball_pos_cols]

    def cup_pose(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The cup's base centre (N, 3) m and orientation (N, 4), world frame."""
        q = self.backend.qpos[:, self._cup_qpos : self._cup_qpos + 7]
        return q[:, :3], q[:, 3:]

    def _advance(self) -> None:
        balls = self.ball_positions()
        cup_pos, cup_quat = self.cup_pose()
        rot = quat_to_matrix(cup_quat)  # (N, 3, 3)
        local = torch.einsum("nij,nbi->nbj", rot, balls - cup_pos[:, None, :])  # R^T (p - c)
        rho = local[..., :2].norm(dim=-1)
        z = local[..., 2]
        r, h = self.cup_radius[:, None], self.cup_height[:, None]
        below_rim = z < h
        self._inside = (rho < r) & (z > 0) & below_rim
        self.fill = self._inside.double().mean(dim=1)
        self.miss = ((rho >= r) & below_rim).double().mean(dim=1)
        self.cup_tilt = rot[:, 2, 2]
        """(N,) cos of the cup axis to world up."""
        self._dxy = (balls[..., :2] - cup_pos[:, None, :2]).norm(dim=-1)

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        t = self.task
        dist = (1 - torch.tanh(5 * self._dxy)).mean(dim=1)
        up = (self.cup_tilt > t.upright_cos).double()
        shaping = t.r_dist_scale * dist * (1 - self.fill) * (1 - self.miss) * up
        fill = t.r_fill_scale * self.fill * up
        terms = {"dist": dist, "fill": self.fill, "miss": self.miss, "cup_upright": up}
        return shaping + fill, terms

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "fill_fraction": self.fill[env_ids].clone(),
            "miss_fraction": self.miss[env_ids].clone(),
            "cup_upright": (self.cup_tilt[env_ids] > self.task.upright_cos).double(),
        }

    def _task_observations(self) -> dict[str, torch.Tensor]:
        be = self.backend
        rot = quat_to_matrix(be.ee_quat)
        cup_pos, _ = self.cup_pose()
        return {
            "pitcher_pos": be.ee_pos - self.base_pos,
            "pitcher_axis": rot[..., 2],
            "pitcher_x_axis": rot[..., 0],
            "pitcher_tilt": rot[:, 2, 2:3],
            "cup_pos": cup_pos - self.base_pos,
            "cup_radius": self.cup_radius[:, None],
            "cup_height": self.cup_height[:, None],
            "fill_fraction": self.fill[:, None],
            "miss_fraction": self.miss[:, None],
            "cup_tilt": self.cup_tilt[:, None],
        }

    def _privileged_observations(self) -> dict[str, torch.Tensor]:
        return {"log_ball_density": torch.log10(self.ball_density)[:, None]}


# -- the scripted expert ------------------------------------------------------------------------
def _smoothstep(s: torch.Tensor) -> torch.Tensor:
    s = s.clamp(0.0, 1.0)
    return s * s * (3 - 2 * s)


def pour_reference(
    env: PourEnv,
    step: torch.Tensor,
    offset: tuple[float, float] | torch.Tensor = (0.0, 0.0),
    clearance: float = 0.07,
    pre_tilt: float = 0.35,
    tilt: float = 1.9,
    move_steps: int = 45,
    tilt_steps: int = 55,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The expert's reference pitcher pose at episode step `step` (N,): site position (N, 3) m
    and orientation (N, 4).

    Move (steps 0 to `move_steps`, smoothly): the mouth goes from where it starts to
    `clearance` above the cup's rim over the cup's centre plus `offset` (x, y), the orientation
    from the start's to the default pose's tilted by `pre_tilt` rad about world +y (mouth down;
    the mouth stays above horizontal, so nothing pours yet). Lowering the pitcher at a fixed
    orientation would drive joint 6 into its upper limit (the default pose has it 0.41 rad
    below); the pre-tilt lowers it. Pour (the next `tilt_steps`): tilt on to `tilt` rad about
    the fixed mouth. Then hold.
    """
    t = env.task
    n = env.num_envs
    cup_pos, _ = env.cup_pose()
    target = cup_pos.clone()
    target[:, :2] += torch.as_tensor(offset, dtype=torch.float64)
    target[:, 2] += env.cup_height + clearance
    half = torch.tensor([0.0, 0.0, t.pitcher_height / 2], dtype=torch.float64)
    start_mouth = env.pitcher_start_pos + quat_to_matrix(env.pitcher_start_quat) @ half
    s_move = _smoothstep(step.double() / move_steps)[:, None]
    s_tilt = _smoothstep((step.double() - move_steps) / tilt_steps)[:, None]
    home = env.pitcher_home_quat.expand(n, 4)
    to_home = orientation_error(home, env.pitcher_start_quat)
    base = quat_mul(quat_from_rotvec(s_move * to_home), env.pitcher_start_quat)
    angle = pre_tilt * s_move + (tilt - pre_tilt) * s_tilt
    y_axis = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    quat = quat_mul(quat_from_rotvec(angle * y_axis), base)
    mouth = start_mouth + s_move * (target - start_mouth)
    return mouth - quat_to_matrix(quat) @ half, quat


def pour_expert(
    env: PourEnv,
    offset: tuple[float, float] | torch.Tensor = (0.0, 0.0),
    kp: float = 300.0,
    **reference: float,
) -> torch.Tensor:
    """Scripted pour for the OSC family: follow `pour_reference` (over the cup, then tilt),
    led by the reference's velocity as `trace_expert` does. `offset` (x, y) m, or (N, 2), moves
    the pour point off the cup's centre (`miss_offset`: a miss)."""
    step = env.episode_length_buf
    pos0, quat0 = pour_reference(env, step, offset, **reference)
    pos1, quat1 = pour_reference(env, step + 1, offset, **reference)
    lead = 2.0 / math.sqrt(kp) / env.policy_dt
    goal_pos = pos1 + lead * (pos1 - pos0)
    goal_quat = quat_mul(quat_from_rotvec(lead * orientation_error(quat1, quat0)), quat1)
    be = env.backend
    return osc_command(env, goal_pos - be.ee_pos, orientation_error(goal_quat, be.ee_quat), kp=kp)


def miss_offset(env: PourEnv, distance: float = 0.2) -> torch.Tensor:
    """(N, 2) m pour-point offsets `distance` beside each cup, toward the table's centre line
    (y), so that the balls land on the table."""
    cup_pos, _ = env.cup_pose()
    side = torch.where(cup_pos[:, 1] > 0, -1.0, 1.0).double()
    return torch.stack((torch.zeros_like(side), distance * side), dim=-1)


def hold_expert(env: PourEnv, kp: float = 300.0) -> torch.Tensor:
    """Hold the pitcher at the episode's start pose (OSC family)."""
    be = env.backend
    return osc_command(
        env,
        env.pitcher_start_pos - be.ee_pos,
        orientation_error(env.pitcher_start_quat, be.ee_quat),
        kp=kp,
    )


def offset_expert(env: PourEnv) -> torch.Tensor:
    """The scripted pour aimed 0.2 m beside each cup (`miss_offset`): every ball should miss."""
    return pour_expert(env, offset=miss_offset(env))


def pour_metrics(env: PourEnv, policy, episodes: int = 1) -> dict[str, torch.Tensor]:
    """Run `policy(env) -> actions` until every env has finished `episodes` episodes; returns
    the episode metrics (fill_fraction, miss_fraction, cup_upright) of the first `episodes`
    episodes of each env, (N * episodes,) each, all of the same episodes."""
    counts = torch.zeros(env.num_envs, dtype=torch.long)
    out: dict[str, list[torch.Tensor]] = {
        "fill_fraction": [],
        "miss_fraction": [],
        "cup_upright": [],
    }
    with torch.no_grad():
        while (counts < episodes).any():
            _, _, dones, extras = env.step(policy(env))
            ids = dones.nonzero().squeeze(-1)
            if ids.numel():
                keep = counts[ids] < episodes
                for key, values in out.items():
                    values.append(extras["log"][f"Metric/{key}"][keep])
                counts[ids] += 1
    return {key: torch.cat(values) for key, values in out.items()}
