"""The state views every MuJoCo backend computes the same way, and the scene look-ups they use.

`MujocoViews` implements the views of `oscar.sim.backend.SimBackend` from MuJoCo's data
arrays, for any backend that holds MjData's fields batch first (`MujocoCpuBackend`:
`mujoco.batch.Batch`'s arrays, zero-copy; `MujocoWarpBackend`: float64 copies of MuJoCo Warp's).
A backend provides:

- `_array(name)`: the live (N, ...) float64 torch view of MjData field `name` of every env;
- `_joint_index`, `_link_index`: where the arm's 7 hinges stand in the per-joint arrays (`xaxis`,
  `xanchor`) and the bodies they move in the per-body arrays (`subtree_com`);
- `_mass_index`: where the arm block's entries stand in its layout of MuJoCo's inertia `M`;
- `_com_cross_gravity` and `_subtree_masses`: the gravity vector and subtree masses of every
  env, which the backends hold differently (a constant and an (N, 7) table kept up to date by
  the CPU backend; MuJoCo Warp's per-env model arrays, randomizable per env);
- `_ee`, `_contact_bodies`, `_diverged` and `_cache` (below);

and the views it computes differently itself (`ee_quat`, the validity flags, `body_mass`).

How each shared quantity is obtained from MuJoCo's arrays (world frame, SI units):

- Jacobian of the end-effector site at p (`site_xpos`). Every arm joint i is a hinge on the
  chain to p, with unit world axis a_i (`xaxis`) through the world anchor o_i (`xanchor`): a
  rotation dq_i about it moves p by (a_i x (p - o_i)) dq_i and turns the site by a_i dq_i, so
  column i of J = [J_p; J_r] (6, 7) is

      J_p,i = a_i x (p - o_i)    (m/rad),        J_r,i = a_i    (rad/rad).

  This is MuJoCo's `mj_jacSite` for a chain of hinges.
- End-effector twist: v = J qd (m/s; rad/s).
- Gravity torques. Hinge i carries the subtree of its body b_i: the subtree mass m_i (kg) at
  the subtree centre of mass c_i (`subtree_com`), which gravity g_world (m/s^2) pulls with the
  force m_i g_world. Its moment about the hinge axis is a_i . ((c_i - o_i) x m_i g_world), and
  the joint torque that holds the subtree is its negative,

      g_i = -m_i a_i . ((c_i - o_i) x g_world) = -m_i (a_i x (c_i - o_i)) . g_world    (N m):

  the gravity part of `qfrc_bias`, including whatever is welded to the flange.
- Mass matrix: the (7, 7) arm block of MuJoCo's joint-space inertia `M` (crb + armature),
  gathered from the backend's storage of `M` by `_mass_index`.
- Bias torques: `qfrc_bias` (Coriolis, centrifugal, gravity) of the arm dofs; applied torques:
  `actuator_force` of the arm's actuators.
- Contact forces: the `contact` sensor of `add_contact_sensors` on each requested body (net
  force, world frame), negated so that it is the force acting on the body.

The Jacobian and the gravity torques share the joint frames and are computed together on the
first read of either; they, `ee_vel` and `mass_matrix` are kept in `_cache` until the backend
clears it, which it does whenever its arrays change.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import mujoco
import numpy as np
import torch

from oscar.robot.panda import JOINT_NAMES, LINK_NAMES
from oscar.sim.backend import SimBackend

# contact sensor intprm: data = force (bit 1), reduce = netforce (3), one result
_CONTACT_FORCE, _REDUCE_NETFORCE = 2, 3


def add_contact_sensors(spec: mujoco.MjSpec, bodies: Sequence[str]) -> None:
    """Add to `spec` (in place) the net-contact-force sensor `contact_<body>` that
    `MujocoViews.contact_force` reads, on each of `bodies`.

    Raises:
      KeyError: a body that is not in the scene (the message lists the bodies).
    """
    body_names = {b.name for b in spec.bodies}
    for name in bodies:
        if name not in body_names:
            raise KeyError(
                f"contact body {name!r} is not in the scene; bodies: {sorted(body_names - {''})}"
            )
        sensor = spec.add_sensor(
            name=f"contact_{name}",
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=name,
        )
        sensor.intprm[0], sensor.intprm[1], sensor.intprm[2] = _CONTACT_FORCE, _REDUCE_NETFORCE, 1


class MujocoViews(SimBackend):
    """The `SimBackend` views of a MuJoCo backend, on the hooks its subclass provides (see the
    module docstring)."""

    _ee: int
    """Id of the end-effector site."""
    _joint_index: slice | np.ndarray | torch.Tensor
    """The arm's 7 joints (JOINT_NAMES order) in per-joint arrays: a slice, or int64 ids."""
    _link_index: slice | np.ndarray | torch.Tensor
    """The bodies of the arm's 7 joints (link1 .. link7) in per-body arrays: a slice, or int64
    ids."""
    _mass_index: torch.Tensor
    """(49,) int64 positions in the backend's storage of `M` of the arm block's entries, row by
    row."""
    _contact_bodies: tuple[str, ...]
    """The bodies `add_contact_sensors` put a sensor on."""
    _diverged: torch.Tensor
    """(N,) bool, the `diverged` view, written by the backend's step."""
    _cache: dict[str, torch.Tensor]
    """Views computed on first read ("jacobian", "gravity", "ee_vel", "mass_matrix"); the
    backend clears it whenever its arrays change."""

    # -- hooks ------------------------------------------------------------------------------
    @abc.abstractmethod
    def _array(self, name: str) -> torch.Tensor:
        """(N, ...) float64 live torch view, on `device`, of MjData field `name` of every env
        (MjData's per-env shape; `time` (N,))."""

    @abc.abstractmethod
    def _com_cross_gravity(self, com: torch.Tensor) -> torch.Tensor:
        """(N, 7, 3) m^2/s^2 (c_i - o_i) x g_world of each env's gravity g_world (m/s^2), for
        `com` (N, 7, 3) m the arm joints' subtree centres of mass c_i relative to their
        anchors o_i."""

    @abc.abstractmethod
    def _subtree_masses(self) -> torch.Tensor:
        """(N or 1, 7) kg the subtree masses m_i of the arm joints' bodies."""

    # -- the arm and the scene's names --------------------------------------------------------
    def _find_arm(
        self, ee_site: str, home_qpos: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Check that `model` has the arm the views describe, and set `ee_site`, `_ee` and
        `home_qpos` (the model's qpos0 if None).

        Returns:
          (7,) int64 the arm's joint ids and (7,) int64 the ids of their bodies (link1 .. link7).

        Raises:
          ValueError: the arm's joints are not the first 7 qpos and dofs, the scene has fewer
            than 7 actuators, the site is not on link7 or below it, or `home_qpos` is not (7,).
          KeyError: no site named `ee_site`.
        """
        m = self.model
        joint_ids = np.array([m.joint(n).id for n in JOINT_NAMES])
        if not (np.array_equal(m.jnt_qposadr[joint_ids], np.arange(7))
                and np.array_equal(m.jnt_dofadr[joint_ids], np.arange(7))):  # fmt: skip
            raise ValueError("the arm's joints must be the scene's first 7 qpos and dofs")
        if m.nu < 7:
            raise ValueError(f"the scene needs the arm's 7 actuators, it has {m.nu}")
        link_ids = np.array([m.body(n).id for n in LINK_NAMES[1:]])  # body of joint i
        self.ee_site = ee_site
        self._ee = self._site_id(ee_site)
        if not self._in_subtree(int(m.site_bodyid[self._ee]), int(link_ids[-1])):
            raise ValueError(f"ee site {ee_site!r} must be on link7 or a body welded below it")
        self.home_qpos = np.array(m.qpos0[:7] if home_qpos is None else home_qpos, dtype=np.float64)
        if self.home_qpos.shape != (7,):
            raise ValueError(f"home_qpos must have shape (7,), got {self.home_qpos.shape}")
        return joint_ids, link_ids

    def _named(self, kind: str, plural: str, name: str) -> int:
        """Id of the model's `kind` ("site", "body", "sensor") named `name`.

        Raises:
          KeyError: there is none (the message lists the `plural` there are).
        """
        lookup = getattr(self.model, kind)
        try:
            return lookup(name).id
        except KeyError:
            names = [lookup(i).name for i in range(getattr(self.model, f"n{kind}"))]
            raise KeyError(f"no {kind} named {name!r}; {plural}: {names}") from None

    def _site_id(self, name: str) -> int:
        return self._named("site", "sites", name)

    def _body_id(self, name: str) -> int:
        return self._named("body", "bodies", name)

    def _in_subtree(self, body: int, root: int) -> bool:
        """Whether `body` is `root` or welded/jointed somewhere below it."""
        while body > 0:
            if body == root:
                return True
            body = self.model.body_parentid[body]
        return root == 0

    def _free_joint(self, name: str) -> int:
        """Id of the free joint of body `name`."""
        body = self._body_id(name)
        m = self.model
        for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                return j
        raise ValueError(f"body {name!r} has no free joint")

    # -- state views ------------------------------------------------------------------------
    @property
    def q(self) -> torch.Tensor:
        return self._array("qpos")[:, :7]

    @property
    def qd(self) -> torch.Tensor:
        return self._array("qvel")[:, :7]

    @property
    def qpos(self) -> torch.Tensor:
        return self._array("qpos")

    @property
    def qvel(self) -> torch.Tensor:
        return self._array("qvel")

    @property
    def mocap_pos(self) -> torch.Tensor:
        return self._array("mocap_pos")

    @property
    def ee_pos(self) -> torch.Tensor:
        return self._array("site_xpos")[:, self._ee]

    def _moment_arms(self, key: str) -> torch.Tensor:
        """The cached "jacobian" or "gravity" (`key`); on a miss both are computed together from
        the joint frames (a_i, o_i), with the module docstring's formulas."""
        if key in self._cache:
            return self._cache[key]
        axis = self._array("xaxis")[:, self._joint_index]  # (N, 7, 3)
        anchor = self._array("xanchor")[:, self._joint_index]  # (N, 7, 3) m
        lever = self.ee_pos[:, None, :] - anchor  # (N, 7, 3) m
        jac_p = torch.linalg.cross(axis, lever, dim=-1)  # (N, 7, 3) m
        self._cache["jacobian"] = torch.cat((jac_p, axis), dim=-1).transpose(1, 2)  # (N, 6, 7)
        com = self._array("subtree_com")[:, self._link_index] - anchor  # (N, 7, 3) m
        moment = (axis * self._com_cross_gravity(com)).sum(-1)  # (N, 7) m^2/s^2
        self._cache["gravity"] = -moment * self._subtree_masses()  # (N, 7) N m
        return self._cache[key]

    @property
    def jacobian(self) -> torch.Tensor:
        return self._moment_arms("jacobian")

    @property
    def ee_vel(self) -> torch.Tensor:
        if "ee_vel" not in self._cache:
            self._cache["ee_vel"] = torch.bmm(self.jacobian, self.qd.unsqueeze(-1)).squeeze(-1)
        return self._cache["ee_vel"]

    @property
    def mass_matrix(self) -> torch.Tensor:
        if "mass_matrix" not in self._cache:
            dense = self._array("M").index_select(1, self._mass_index)  # (N, 49)
            self._cache["mass_matrix"] = dense.view(-1, 7, 7)
        return self._cache["mass_matrix"]

    @property
    def gravity(self) -> torch.Tensor:
        return self._moment_arms("gravity")

    @property
    def bias(self) -> torch.Tensor:
        return self._array("qfrc_bias")[:, :7]

    @property
    def applied_torque(self) -> torch.Tensor:
        """(N, 7) N m joint torques the actuators applied in the last substep (motor torques after
        clipping to the limits, or the servos' output)."""
        return self._array("actuator_force")[:, :7]

    @property
    def diverged(self) -> torch.Tensor:
        return self._diverged

    @property
    def time(self) -> torch.Tensor:
        return self._array("time")

    def body_pos(self, name: str) -> torch.Tensor:
        return self._array("xpos")[:, self._body_id(name)]

    def body_quat(self, name: str) -> torch.Tensor:
        return self._array("xquat")[:, self._body_id(name)]

    def site_pos(self, name: str) -> torch.Tensor:
        return self._array("site_xpos")[:, self._site_id(name)]

    def contact_force(self, name: str) -> torch.Tensor:
        if name not in self._contact_bodies:
            raise KeyError(
                f"no contact sensor on {name!r}; pass it in contact_bodies"
                f" (have: {list(self._contact_bodies)})"
            )
        adr = int(self.model.sensor_adr[self.model.sensor(f"contact_{name}").id])
        return -self._array("sensordata")[:, adr : adr + 3]

    def sensor(self, name: str) -> torch.Tensor:
        """(N, dim) live values of a sensor the scene's spec defines itself (e.g. a contact
        sensor between two bodies), as MuJoCo writes them (acceleration-stage sensors: from
        the last substep)."""
        sid = self._named("sensor", "sensors", name)
        adr, dim = int(self.model.sensor_adr[sid]), int(self.model.sensor_dim[sid])
        return self._array("sensordata")[:, adr : adr + dim]
