"""The state views every MuJoCo backend computes the same way.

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
- `_diverged` and `_cache` (below);

and the views it computes differently itself (`ee_quat`, the validity flags, `body_mass`). The
end-effector site `_ee` and the contact bodies are the scene's (`SimBackend.__init__`).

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
- Contact forces: the `contact` sensor of `oscar.sim.scene.add_contact_sensors` on each
  requested body (net force, world frame), negated so that it is the force acting on the body.

The Jacobian and the gravity torques share the joint frames and are computed together on the
first read of either; they, `ee_vel` and `mass_matrix` are kept in `_cache` until the backend
clears it, which it does whenever its arrays change.
"""

from __future__ import annotations

import abc

import numpy as np
import torch

from oscar.sim.backend import SimBackend
from oscar.sim.scene import named_id


class MujocoViews(SimBackend):
    """The `SimBackend` views of a MuJoCo backend, on the hooks its subclass provides (see the
    module docstring)."""

    _joint_index: slice | np.ndarray | torch.Tensor
    """The arm's 7 joints (JOINT_NAMES order) in per-joint arrays: a slice, or int64 ids."""
    _link_index: slice | np.ndarray | torch.Tensor
    """The bodies of the arm's 7 joints (link1 .. link7) in per-body arrays: a slice, or int64
    ids."""
    _mass_index: torch.Tensor
    """(49,) int64 positions in the backend's storage of `M` of the arm block's entries, row by
    row."""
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
        sid = named_id(self.model, "sensor", "sensors", name)
        adr, dim = int(self.model.sensor_adr[sid]), int(self.model.sensor_dim[sid])
        return self._array("sensordata")[:, adr : adr + dim]
