"""Cup pouring (the paper's section V-A, the original's `Pour` task).

The arm carries an open pitcher with small frictionless balls in it and must pour them into a
cup on the table without spilling; the cup is a free body that can be knocked over. Training
randomizes the cup's radius, height and position, the balls' density and the arm's joint
parameters at every reset; zero-shot pours 20 of the heaviest balls from a wider, heavier
pitcher into a small fixed cup with out-of-distribution joints; finetuning pours 100 small
balls. The scene: `oscar.tasks.pour.scene`; the cup starts at (0.10, 0) + U(-0.15, 0.15) per
axis on the table.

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
priority 1, so every contact they make is frictionless and uses their `solref`, which bounces
them about as the original's restitution of 0.5 (`PourTaskConfig.ball_solref`). At reset they are
packed as the original packs them (`pack_balls`), in the pitcher's pose of that moment. The
solver is CG: with the 100 finetune balls in the pitcher it steps faster than Newton, whose
Hessian fills in through the welded pitcher, while with the 10 train balls Newton is somewhat
faster; CG is kept for every distribution, so that a policy is evaluated and finetuned with the
contact solver it was trained with (the figures: docs/results/notes.md, "Pour: the contact
solver", and docs/results/mujoco-particles.md).

Per-env cup sizes: geometry scaling of one compiled model, see `oscar.tasks.pour.cup`.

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
`cup_upright`. Drawn per episode (`episode_parameters`): the cup's radius, height and start
position, and the balls' density, beside the joint parameters.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from oscar.controllers.rotations import quat_to_matrix
from oscar.robot.panda import PandaConfig
from oscar.tasks.base import EnvConfig, Scene, TaskEnv
from oscar.tasks.dynamics_source import DynamicsRequest
from oscar.tasks.pour.config import SOLVERS, PourTaskConfig, pour_config
from oscar.tasks.pour.cup import CupIndex, cup_fields, pack_balls, write_cup_fields
from oscar.tasks.pour.scene import ROBOT_BASE, TABLE_TOP, build_pour_scene
from oscar.tasks.rewards import RewardTerm, reward_terms, tanh_kernel


# -- reward terms -------------------------------------------------------------------------------
def ball_distance_reward(env: PourEnv, scale: float) -> torch.Tensor:
    """(N,) dist = mean over the balls of 1 - tanh(scale dxy), dxy a ball's horizontal distance
    to the cup's centre."""
    return tanh_kernel(env.ball_xy_distance, scale).mean(dim=1)


def fill_term(env: PourEnv) -> torch.Tensor:
    """(N,) fill: the fraction of balls inside the cup."""
    return env.fill


def miss_term(env: PourEnv) -> torch.Tensor:
    """(N,) miss: the fraction of balls beside the cup, below its rim."""
    return env.miss


def cup_upright_term(env: PourEnv, cos: float) -> torch.Tensor:
    """(N,) up = [cos(cup axis, world up) > cos]."""
    return (env.cup_tilt > cos).double()


def pour_reward_terms(task: PourTaskConfig) -> tuple[RewardTerm, ...]:
    """The pour reward's terms: "dist" (tanh scale 5 / m), "fill", "miss" and "cup_upright"
    (the task's `upright_cos`)."""
    return (
        RewardTerm("dist", ball_distance_reward, {"scale": 5.0}),
        RewardTerm("fill", fill_term),
        RewardTerm("miss", miss_term),
        RewardTerm("cup_upright", cup_upright_term, {"cos": task.upright_cos}),
    )


class PourEnv(TaskEnv):
    """Pour balls from a pitcher into a cup that can be missed and knocked over."""

    task: PourTaskConfig

    checkpoint_state = (
        *TaskEnv.checkpoint_state,
        "ball_local",
        "base_pos",
        "cup_radius",
        "cup_height",
        "ball_density",
        "cup_start_xy",
        "fill",
        "miss",
        "pitcher_start_pos",
        "pitcher_start_quat",
        "_cup_qpos",
        "_cup_dof",
        "_ball_qpos",
        "_ball_dof",
        "_ball_bodies",
        "pitcher_home_quat",
        "_ball_pos_cols",
        "_inside",
        "cup_tilt",
        "ball_xy_distance",
    )
    """The base's, the ball packing, the episode's cup and draws, its fill, the scene's ids."""

    def __init__(
        self, cfg: EnvConfig, task: PourTaskConfig | None = None, dynamics: DynamicsRequest = None
    ):
        task = task or pour_config("train")
        if task.solver not in SOLVERS:
            raise ValueError(f"unknown solver {task.solver!r}; valid: {sorted(SOLVERS)}")
        if task.num_balls < 1:
            raise ValueError(f"num_balls must be at least 1, got {task.num_balls}")
        super().__init__(cfg, task, dynamics)

    # -- scene --------------------------------------------------------------------------------
    def _build_scene(self, panda: PandaConfig) -> Scene:
        scene, self.ball_names = build_pour_scene(self.task, panda)
        return scene

    def _allocate(self) -> None:
        task, dev, n = self.task, self.device, self.num_envs
        self.ball_local = torch.from_numpy(
            pack_balls(task.num_balls, task.ball_radius, task.pitcher_radius, task.pitcher_height)
        ).to(dev)
        """(B, 3) m where the balls are placed at reset, pitcher frame (base at the origin)."""
        f64 = {"dtype": torch.float64, "device": dev}
        self.base_pos = torch.tensor(ROBOT_BASE, **f64)
        self.cup_radius = torch.zeros(n, **f64)
        """(N,) m this episode's inner cup radius."""
        self.cup_height = torch.zeros(n, **f64)
        """(N,) m this episode's cup rim height."""
        self.ball_density = torch.ones(n, **f64)
        """(N,) kg/m^3 this episode's ball density."""
        self.cup_start_xy = torch.zeros(n, 2, **f64)
        """(N, 2) m where this episode's cup was placed on the table (x, y), world frame."""
        self.fill = torch.zeros(n, **f64)
        """(N,) fraction of balls inside the cup, after the last step."""
        self.miss = torch.zeros(n, **f64)
        """(N,) fraction of balls missed (beside the cup, below its rim), after the last step."""
        self.pitcher_start_pos = torch.zeros(n, 3, **f64)
        """(N, 3) m the pitcher site at the episode's start (for scripted policies)."""
        self.pitcher_start_quat = torch.zeros(n, 4, **f64)
        """(N, 4) the pitcher's orientation at the episode's start (for scripted policies)."""
        self.reward_terms = pour_reward_terms(task)
        """The reward's named terms."""
        # model indices
        m = self.backend.model
        self._cup = CupIndex.from_model(m, task.cup_slices)
        cup_joint = m.joint("cup_joint").id
        self._cup_qpos = int(m.jnt_qposadr[cup_joint])
        self._cup_dof = int(m.jnt_dofadr[cup_joint])
        joints = [m.joint(f"{b}_joint").id for b in self.ball_names]
        self._ball_qpos = torch.tensor([int(m.jnt_qposadr[j]) for j in joints], device=dev)
        self._ball_dof = torch.tensor([int(m.jnt_dofadr[j]) for j in joints], device=dev)
        self._ball_bodies = torch.tensor([m.body(b).id for b in self.ball_names], device=dev)
        # the pitcher's orientation at the noiseless default pose: the expert's reference
        data = mujoco.MjData(m)
        data.qpos[:7] = task.default_qpos
        mujoco.mj_kinematics(m, data)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.site("pitcher_site").xmat)
        self.pitcher_home_quat = torch.from_numpy(quat).to(dev)
        """(4,) the pitcher's orientation at the task's default pose."""
        # position columns of every ball's free joint in qpos, (B, 3)
        self._ball_pos_cols = self._ball_qpos[:, None] + torch.arange(3, device=dev)

    # -- resets -------------------------------------------------------------------------------
    def _reset_task(self, env_ids: torch.Tensor) -> None:
        n = env_ids.numel()
        if n == 0:
            return
        be, t, g, dev = self.backend, self.task, self.generator, self.device
        self._upright_start(env_ids)
        # every draw on the CPU, from the env's generator; the cup's geometry is computed there
        radius = t.cup_radius.sample((n,), g)
        height = t.cup_height.sample((n,), g)
        xy = torch.tensor(t.cup_center, dtype=torch.float64) + t.cup_xy_range * (
            2 * torch.rand(n, 2, generator=g, dtype=torch.float64) - 1
        )
        xy = xy.to(dev)
        self.cup_start_xy[env_ids] = xy
        density = t.ball_density.sample((n,), g).to(dev)
        self.ball_density[env_ids] = density

        self._write_cup(env_ids, radius, height)
        mass = density * (4.0 / 3.0) * math.pi * t.ball_radius**3
        ball_rows = (env_ids[:, None], self._ball_bodies[None, :])
        be.model_field("body_mass")[ball_rows] = mass[:, None]
        be.model_field("body_inertia")[ball_rows] = (0.4 * mass * t.ball_radius**2)[:, None, None]
        be.commit_model(env_ids)

        # the cup upright on the table, the balls packed in the pitcher as it is now
        qpos, qvel = be.qpos, be.qvel
        cup = torch.cat(
            (
                xy,
                torch.full((n, 1), TABLE_TOP + t.cup_wall / 2, dtype=torch.float64, device=dev),
                torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64, device=dev).expand(n, 4),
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
        quat_cols = self._ball_qpos[:, None] + torch.arange(3, 7, device=dev)
        qpos[rows, quat_cols[None]] = torch.tensor(
            [1.0, 0.0, 0.0, 0.0], dtype=torch.float64, device=dev
        )
        dof_cols = self._ball_dof[:, None] + torch.arange(6, device=dev)
        qvel[rows, dof_cols[None]] = 0.0
        be.forward(env_ids)
        self.pitcher_start_pos[env_ids] = be.ee_pos[env_ids]
        self.pitcher_start_quat[env_ids] = be.ee_quat[env_ids]
        self._advance()  # fill, miss and tilt of the new episodes (the others are unchanged)

    def _write_cup(self, env_ids: torch.Tensor, radius: torch.Tensor, height: torch.Tensor) -> None:
        """Resize the cups of `env_ids` (n,) to `radius`, `height` (n,) m, uncommitted. The
        cups' geometry is computed on the CPU (numpy)."""
        t = self.task
        radius, height = radius.cpu(), height.cpu()
        fields = cup_fields(
            radius.numpy(), height.numpy(), t.cup_wall, t.cup_mass, t.cup_slices, self._cup
        )
        write_cup_fields(self.backend, env_ids, fields, self._cup)
        self.cup_radius[env_ids] = radius.to(self.device)
        self.cup_height[env_ids] = height.to(self.device)

    def set_cup_size(
        self, env_ids: torch.Tensor, radius: torch.Tensor, height: torch.Tensor
    ) -> None:
        """Resize the cups of some envs now (n,) m (resets draw them from the task's ranges);
        the cups keep their poses."""
        ids = torch.as_tensor(env_ids, dtype=torch.long).to(self.device)
        self._write_cup(
            ids,
            torch.as_tensor(radius, dtype=torch.float64).expand(ids.numel()),
            torch.as_tensor(height, dtype=torch.float64).expand(ids.numel()),
        )
        self.backend.commit_model(ids)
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
        self.ball_xy_distance = (balls[..., :2] - cup_pos[:, None, :2]).norm(dim=-1)
        """(N, B) m the balls' horizontal distances to the cup's centre."""

    def _rewards(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        t = self.task
        v = reward_terms(self, self.reward_terms)
        up = v["cup_upright"]
        shaping = t.r_dist_scale * v["dist"] * (1 - v["fill"]) * (1 - v["miss"]) * up
        fill = t.r_fill_scale * v["fill"] * up
        return shaping + fill, v

    def _episode_metrics(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "fill_fraction": self.fill[env_ids].clone(),
            "miss_fraction": self.miss[env_ids].clone(),
            "cup_upright": (self.cup_tilt[env_ids] > self.task.upright_cos).double(),
        }

    def episode_parameters(self, env_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        """The joint parameters (`TaskEnv.episode_parameters`) and the pour's: `cup_radius`,
        `cup_height` (n,) m, `cup_xy` (n, 2) m the cup's start position on the table (world
        frame), `ball_density` (n,) kg/m^3."""
        out = super().episode_parameters(env_ids)
        out.update(
            cup_radius=self.cup_radius[env_ids],
            cup_height=self.cup_height[env_ids],
            cup_xy=self.cup_start_xy[env_ids],
            ball_density=self.ball_density[env_ids],
        )
        return out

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
