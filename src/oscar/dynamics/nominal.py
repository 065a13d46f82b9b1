"""The Panda's nominal rigid-body model: the model a user without a learned one has.

M(q), c(q, qd) and g(q) of the bare arm as `oscar.robot.panda.build_panda` builds it (the
Panda's own identified inertials, no armature, no joint friction or damping, nothing on the
flange), evaluated by MuJoCo at the envs' joint positions: a small `mujoco.batch.Batch` of bare
arms beside the simulator, one per env, whose joint positions are set and whose position and
velocity stages are computed on demand,

    M_nom(q)          = the arm's composite-rigid-body inertia (MuJoCo `M`, no armature)
    g_nom(q)          = qfrc_bias(q, qd = 0)                      (N m, RNE at rest)
    c_nom(q, qd)      = qfrc_bias(q, qd) - g_nom(q)               (N m)

It differs from the simulator's true model by everything a task adds to the arm: the randomized
armature and link-inertia offsets (`oscar.sim.randomization`) and the payload welded to the
flange (the pitcher; what rolls inside it is a free body and is in neither model). The base's
position enters none of the three (every task's base is upright, so gravity points the same way
in the arm's frame). `osc_nominal` is OSC (VICES) on this model.

The values at the last q asked about are cached, so the controller's calls for M and g at one
state cost one batch call.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch

from oscar.robot.panda import NUM_JOINTS, PandaConfig, build_panda

_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


class NominalDynamics:
    """The bare Panda's MuJoCo model at the envs' joint positions (see the module docstring);
    satisfies `oscar.controllers.base.DynamicsSource`."""

    def __init__(self, num_envs: int, nthread: int = 0):
        """Args:
        num_envs: N, at least 1.
        nthread: threads of the bare arms' batch, 0 for all CPUs the process may use.
        """
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        model = build_panda(PandaConfig(floor=False)).compile()
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # nothing to collide
        self.num_envs = num_envs
        self._batch = Batch(model, num_envs, nthread, persistent=False)
        b = self._batch
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._mass_np, self._bias_np = b.bind("M"), b.bind("qfrc_bias")
        self._mass_index = _mass_index(model)  # (49,)
        self._at: torch.Tensor | None = None  # (N, 7) q of the cached values
        self._mass = torch.zeros(num_envs, NUM_JOINTS, NUM_JOINTS, dtype=torch.float64)
        self._gravity = torch.zeros(num_envs, NUM_JOINTS, dtype=torch.float64)

    def condition(self, window: torch.Tensor | None) -> None:
        """Start a policy step (`oscar.tasks.dynamics_source.StepDynamics`): nothing to do, the
        bare arm's model reads no history."""

    def _evaluate(self, q: torch.Tensor, qd: torch.Tensor | None) -> np.ndarray:
        """Set the bare arms to (q, qd) (qd = 0 if None) and compute up to velocities; returns
        the (N, 7) bias torques."""
        if q.shape != (self.num_envs, NUM_JOINTS):
            raise ValueError(
                f"q must have shape ({self.num_envs}, {NUM_JOINTS}), got {tuple(q.shape)}"
            )
        self._qpos[:] = q.detach().cpu().double().numpy()
        self._qvel[:] = 0.0 if qd is None else qd.detach().cpu().double().numpy()
        self._batch.forward(stage=_VEL)
        return self._bias_np

    def _update(self, q: torch.Tensor) -> None:
        if self._at is not None and self._at.shape == q.shape and torch.equal(self._at, q):
            return
        bias = self._evaluate(q, None)
        self._gravity = torch.from_numpy(bias.copy())
        self._mass = torch.from_numpy(self._mass_np[:, self._mass_index].reshape(-1, 7, 7).copy())
        self._at = q.detach().clone()

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7, 7) kg m^2 the bare arm's inertia at q (N, 7) rad."""
        self._update(q)
        return self._mass.to(q.device)

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m the bare arm's gravity torques at q."""
        self._update(q)
        return self._gravity.to(q.device)

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """(N, 7) N m the bare arm's Coriolis and centrifugal torques at (q, qd)."""
        self._update(q)
        gravity = self._gravity
        bias = torch.from_numpy(self._evaluate(q, qd).copy())  # the cached M, g are copies
        return (bias - gravity).to(q.device)


def _mass_index(model: mujoco.MjModel) -> np.ndarray:
    """(49,) indices of the arm's dense (7, 7) inertia in MuJoCo's sparse `M`."""
    data = mujoco.MjData(model)
    data.M[:] = np.arange(data.M.size) + 1.0
    dense = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, dense)
    index = dense[:NUM_JOINTS, :NUM_JOINTS].astype(np.int64) - 1
    if (index < 0).any():
        raise ValueError("the arm's mass-matrix block is not dense: are the joints a chain?")
    return index.reshape(-1)
