"""The Panda in a user's own MuJoCo scene: its joints, end-effector frame and actuators found by
name in an `mujoco.MjModel`, and the controllers' `RobotState` read from one `mujoco.MjData` or
a batch of them.

Nothing is re-derived: every quantity is MuJoCo's own, at the data's current qpos and qvel
(world frame, SI units; n = 7 arm dofs, in the order of `joints`):

    ee pose       site_xpos, site_xquat of the site (xpos, xquat of the body)     m; (w, x, y, z)
    J    (6, n)   mj_jacSite (mj_jacBody), the arm's dof columns, rows [linear; angular]
    M    (n, n)   mj_fullM, the arm's block (armature included)                       kg m^2
    bias (n,)     qfrc_bias of the arm's dofs: Coriolis, centrifugal and gravity       N m
    g    (n,)     -m_s J_s^T g_world: m_s the mass of the subtree of joint 1's body, J_s the
                  Jacobian of its centre of mass (mj_jacSubtreeCom), g_world `opt.gravity`;
                  the gravity part of qfrc_bias (its value at qd = 0) on the arm's dofs     N m
    twist (6,)    J qd                                                                m/s; rad/s

Whatever the scene welds below the arm (a hand, a tool, a payload) is in all of them; dofs
below the arm (a gripper's fingers) are not controlled, and their coupling with the arm in M
is left out of the arm's block.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import torch

from oscar.controllers.base import RobotState
from oscar.robot.panda import EE_SITE, JOINT_NAMES

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_JOINT_TRN = int(mujoco.mjtTrn.mjTRN_JOINT)


def _names(model: mujoco.MjModel, kind: str) -> list[str]:
    lookup, count = getattr(model, kind), getattr(model, f"n{kind}")
    return [lookup(i).name for i in range(count)]


def _below(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether `body` is `root` or a descendant of it."""
    while body > 0 and body != root:
        body = int(model.body_parentid[body])
    return body == root


class PandaArm:
    """The Panda's 7 hinges and its end-effector frame in a user's scene (see the module
    docstring), and the state and torque interface the pose controllers use.

    The scene can be any MuJoCo model holding a 7-joint Panda: the project's
    (`oscar.robot.panda.build_panda`, the default names) or one's own, with its joints and
    frame named here. A batch is one `MjData` per env, of this model or of models with the same
    structure (the same arm with another payload mass, say: each data is read with its own
    `data.model`).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        joints: Sequence[str] = JOINT_NAMES,
        ee_site: str | None = EE_SITE,
        ee_body: str | None = None,
    ):
        """Find the arm in `model`.

        Args:
          model: the user's scene.
          joints: the names of the Panda's 7 hinges, base to flange (default: the project's
            `joint1` .. `joint7`, also Menagerie's names).
          ee_site: the site whose pose the controllers drive (default the project's `ee`, on
            the flange); None to use `ee_body` instead.
          ee_body: a body whose origin and orientation the controllers drive (used when
            `ee_site` is None, e.g. Menagerie's `hand`).

        Raises:
          ValueError: a joint, the site or the body is missing (the message names what is
            missing, what was expected and what the scene has), a joint is not a hinge, the
            joints do not form a chain from the base to the end-effector frame, or MuJoCo's
            gravity compensation (`gravcomp`) is on for a body the arm moves (the controllers
            compensate gravity themselves).
        """
        self.model = model
        self.joints = tuple(joints)
        if len(self.joints) != 7:
            raise ValueError(f"the Panda has 7 joints; got {len(self.joints)} names: {joints}")
        have = _names(model, "jnt")
        missing = [name for name in self.joints if name not in have]
        if missing:
            raise ValueError(
                f"the scene has no joint named {missing}: the Panda's 7 hinges were expected "
                f"as {list(self.joints)} (pass joints=[...] with your scene's names); the "
                f"scene's joints: {have}"
            )
        ids = [model.joint(name).id for name in self.joints]
        not_hinge = [
            name for name, j in zip(self.joints, ids, strict=True) if model.jnt_type[j] != _HINGE
        ]
        if not_hinge:
            raise ValueError(f"joints {not_hinge} are not hinges: the Panda's 7 joints are")
        self.joint_ids = np.array(ids)
        """(7,) the arm's joint ids."""
        self.qpos_ids = model.jnt_qposadr[self.joint_ids].astype(np.int64)
        """(7,) where the arm's joint positions stand in qpos."""
        self.dof_ids = model.jnt_dofadr[self.joint_ids].astype(np.int64)
        """(7,) where the arm's dofs stand in qvel, qfrc_* and the rows of M."""
        bodies = model.jnt_bodyid[self.joint_ids]
        for k in range(1, 7):
            if not _below(model, int(bodies[k]), int(bodies[k - 1])):
                raise ValueError(
                    f"joint {self.joints[k]!r} does not move with joint {self.joints[k - 1]!r}: "
                    "the 7 joints must be a chain, listed from the base to the flange"
                )
        self.root_body = int(bodies[0])
        """Id of joint 1's body: its subtree is everything the arm moves."""

        if (ee_site is None) == (ee_body is None):
            raise ValueError("name the end-effector frame with exactly one of ee_site, ee_body")
        kind, name = ("site", ee_site) if ee_site is not None else ("body", ee_body)
        if name not in _names(model, kind):
            raise ValueError(
                f"the scene has no {kind} named {name!r} for the end effector: expected the "
                f"Panda's {kind} {name!r} (pass ee_site=... or ee_body=... with yours); the "
                f"scene's {kind}s: {[n for n in _names(model, kind) if n]}"
            )
        self.ee_kind = kind
        """"site" or "body": what `ee_id` is."""
        self.ee_id = int(getattr(model, kind)(name).id)
        """Id of the end-effector site or body."""
        self.ee_name = name
        ee_parent = int(model.site_bodyid[self.ee_id]) if kind == "site" else self.ee_id
        if not _below(model, ee_parent, int(bodies[-1])):
            raise ValueError(
                f"the end-effector {kind} {name!r} does not move with joint {self.joints[-1]!r}"
            )
        moved = [b for b in range(model.nbody) if _below(model, b, self.root_body)]
        compensated = [model.body(b).name for b in moved if model.body_gravcomp[b] != 0]
        if compensated:
            raise ValueError(
                f"MuJoCo's gravity compensation (gravcomp) is on for bodies {compensated} the "
                "arm moves: the torque controllers compensate gravity themselves; set their "
                "gravcomp to 0"
            )
        self.motors, self._motor_gain, self._actuation_problem = self._find_motors()

    # -- actuation ----------------------------------------------------------------------------
    def _find_motors(self) -> tuple[np.ndarray | None, np.ndarray | None, str | None]:
        """The torque motors on the arm's joints (ids and torque per unit ctrl), or None where
        the arm has no actuator; a description of why torques cannot be applied, or None."""
        m = self.model
        by_joint = {int(j): [] for j in self.joint_ids}
        for a in range(m.nu):
            if m.actuator_trntype[a] == _JOINT_TRN and int(m.actuator_trnid[a, 0]) in by_joint:
                by_joint[int(m.actuator_trnid[a, 0])].append(a)
        found = [by_joint[int(j)] for j in self.joint_ids]
        if not any(found):
            return None, None, None
        for name, acts in zip(self.joints, found, strict=True):
            if len(acts) != 1:
                return (
                    None,
                    None,
                    (
                        f"joint {name!r} has {len(acts)} actuators; torques are "
                        "written to one torque motor per joint"
                    ),
                )
            a = acts[0]
            motor = (
                m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
            )
            if not motor:
                return (
                    None,
                    None,
                    (
                        f"joint {name!r} is driven by actuator {m.actuator(a).name!r}, which is not "
                        "a torque motor (a position servo?): make it a motor (gain fixed, no bias, "
                        "no dynamics) or remove the arm's actuators and the torques go to "
                        "qfrc_applied"
                    ),
                )
        ids = np.array([acts[0] for acts in found])
        gain = m.actuator_gear[ids, 0] * m.actuator_gainprm[ids, 0]  # N m per unit ctrl
        return ids, gain, None

    def apply_torques(
        self, datas: mujoco.MjData | Sequence[mujoco.MjData], tau: torch.Tensor
    ) -> None:
        """Apply joint torques tau (N, 7) N m, one row per data, until the next call: as the
        ctrl of the arm's torque motors (tau divided by gear x gain), or, in a scene without
        actuators on the arm's joints, as their `qfrc_applied`.

        Raises:
          ValueError: the arm's joints have actuators other than one torque motor each (the
            message says which), or tau does not have one row per data.
        """
        datas = self._datas(datas)
        if self._actuation_problem is not None:
            raise ValueError(self._actuation_problem)
        tau = torch.as_tensor(tau, dtype=torch.float64).cpu().numpy()
        if tau.shape != (len(datas), 7):
            raise ValueError(f"tau must have shape ({len(datas)}, 7), got {tau.shape}")
        for data, row in zip(datas, tau, strict=True):
            if self.motors is not None:
                data.ctrl[self.motors] = row / self._motor_gain
            else:
                data.qfrc_applied[self.dof_ids] = row

    # -- state --------------------------------------------------------------------------------
    def _datas(self, datas: mujoco.MjData | Sequence[mujoco.MjData]) -> list[mujoco.MjData]:
        datas = [datas] if isinstance(datas, mujoco.MjData) else list(datas)
        if not datas:
            raise ValueError("need at least one MjData")
        ref = self.model
        for i, d in enumerate(datas):
            m = d.model
            if m is not ref and (m.nq, m.nv, m.nbody, m.njnt, m.nsite) != (
                ref.nq,
                ref.nv,
                ref.nbody,
                ref.njnt,
                ref.nsite,
            ):
                raise ValueError(f"data {i} is of a model with another structure than the arm's")
        return datas

    def state(
        self, datas: mujoco.MjData | Sequence[mujoco.MjData], forward: bool = True
    ) -> RobotState:
        """The `RobotState` (batch N = the number of datas, float64, CPU) of the arm in each data.

        Args:
          datas: one MjData or a sequence of them (one env each).
          forward: first run MuJoCo's position and velocity stages (`mj_fwdPosition`,
            `mj_fwdVelocity`) on each data, so that the state is that of its current qpos and
            qvel (after `mj_step` the derived fields describe the state before the step);
            False when `mj_forward` has just run.
        """
        datas = self._datas(datas)
        n, nv = len(datas), self.model.nv
        out = {
            k: np.zeros((n, *s))
            for k, s in (
                ("q", (7,)),
                ("qd", (7,)),
                ("ee_pos", (3,)),
                ("ee_quat", (4,)),
                ("jacobian", (6, 7)),
                ("mass_matrix", (7, 7)),
                ("gravity", (7,)),
                ("bias", (7,)),
            )
        }
        jac, full, com = np.zeros((6, nv)), np.zeros((nv, nv)), np.zeros((3, nv))
        dofs = self.dof_ids
        for i, d in enumerate(datas):
            m = d.model
            if forward:
                mujoco.mj_fwdPosition(m, d)
                mujoco.mj_fwdVelocity(m, d)
            if self.ee_kind == "site":
                mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self.ee_id)
                out["ee_pos"][i], out["ee_quat"][i] = (
                    d.site_xpos[self.ee_id],
                    d.site_xquat[self.ee_id],
                )
            else:
                mujoco.mj_jacBody(m, d, jac[:3], jac[3:], self.ee_id)
                out["ee_pos"][i], out["ee_quat"][i] = d.xpos[self.ee_id], d.xquat[self.ee_id]
            mujoco.mj_fullM(m, d, full)
            mujoco.mj_jacSubtreeCom(m, d, com, self.root_body)
            mass = m.body_subtreemass[self.root_body]
            out["q"][i], out["qd"][i] = d.qpos[self.qpos_ids], d.qvel[dofs]
            out["jacobian"][i] = jac[:, dofs]
            out["mass_matrix"][i] = full[np.ix_(dofs, dofs)]
            out["gravity"][i] = -mass * com[:, dofs].T @ m.opt.gravity
            out["bias"][i] = d.qfrc_bias[dofs]
        t = {k: torch.from_numpy(v) for k, v in out.items()}
        ee_vel = torch.bmm(t["jacobian"], t["qd"].unsqueeze(-1)).squeeze(-1)
        return RobotState(ee_vel=ee_vel, **t)

    def __repr__(self) -> str:
        return (
            f"PandaArm(joints={list(self.joints)}, ee_{self.ee_kind}={self.ee_name!r}, "
            f"torques_to={'ctrl' if self.motors is not None else 'qfrc_applied'})"
        )
