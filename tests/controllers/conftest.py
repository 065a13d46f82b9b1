"""Shared helpers for the controller tests: backends for both arm variants, a policy-step loop
with the original's timing (4 substeps of 5 ms, torques held), and a MuJoCo-function dynamics
model that answers at any q."""

from __future__ import annotations

import copy
from collections.abc import Callable
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
import torch

from oscar.controllers import Controller, RobotState
from oscar.robot.panda import DEFAULT_QPOS, JOINT_LOWER, JOINT_UPPER, PandaConfig, build_panda
from oscar.sim.mujoco_cpu import MujocoCpuBackend

HOME = DEFAULT_QPOS["trace"]
SUBSTEPS = 4
POLICY_DT = 0.02


def make_backend(
    num_envs: int, actuation: str = "torque", qpos: np.ndarray | None = None
) -> MujocoCpuBackend:
    """N envs of the bare Panda; the position-servo arm gets MuJoCo gravity compensation."""
    cfg = PandaConfig(actuation=actuation, gravcomp=actuation == "position")
    backend = MujocoCpuBackend(build_panda(cfg), num_envs=num_envs, home_qpos=HOME, nthread=1)
    start = np.broadcast_to(HOME if qpos is None else qpos, (num_envs, 7))
    backend.reset(torch.arange(num_envs), torch.tensor(np.array(start)))
    return backend


def random_poses(n: int, seed: int = 0, spread: float = 0.25) -> np.ndarray:
    """(n, 7) rad poses around the trace default, within the joint limits."""
    rng = np.random.default_rng(seed)
    return np.clip(HOME + spread * rng.uniform(-1, 1, (n, 7)), JOINT_LOWER, JOINT_UPPER)


def rollout(
    backend: MujocoCpuBackend,
    ctrl: Controller,
    command: Callable[[RobotState, int], torch.Tensor],
    steps: int,
    dynamics: Callable[[RobotState], object] | None = None,
    record: Callable[[MujocoCpuBackend], torch.Tensor] | None = None,
) -> list[torch.Tensor]:
    """Run `steps` policy steps: command -> set_command -> torques, held for 4 substeps.

    Returns `record(backend)` after every step (ee position by default).
    """
    record = record or (lambda b: b.ee_pos.clone())
    out = []
    for k in range(steps):
        state = RobotState.from_backend(backend)
        ctrl.set_command(command(state, k), state)
        dyn = dynamics(state) if dynamics is not None else None
        backend.step(ctrl.control(state, dyn), SUBSTEPS)
        out.append(record(backend))
    return out


class MujocoDynamics:
    """A dynamics model computed by MuJoCo's functions at whatever (q, qd) it is asked about,
    on its own MjData: M from mj_fullM, g and c from mj_rne (gravity on at qd = 0; gravity
    off for the velocity terms). Independent of the backend's cached views."""

    def __init__(self, model: mujoco.MjModel):
        self.model = copy.deepcopy(model)  # its gravity is toggled below
        self.data = mujoco.MjData(model)
        self._g = self.model.opt.gravity.copy()

    def _set(self, q: np.ndarray, qd: np.ndarray | None) -> None:
        d = self.data
        d.qpos[:] = self.model.qpos0
        d.qvel[:] = 0.0
        d.qpos[:7] = q
        if qd is not None:
            d.qvel[:7] = qd
        mujoco.mj_forward(self.model, d)

    def mass_matrix(self, q: torch.Tensor) -> torch.Tensor:
        out = np.zeros((q.shape[0], 7, 7))
        full = np.zeros((self.model.nv, self.model.nv))
        for i, qi in enumerate(q.numpy()):
            self._set(qi, None)
            mujoco.mj_fullM(self.model, self.data, full)
            out[i] = full[:7, :7]
        return torch.from_numpy(out)

    def _rne(self, q: np.ndarray, qd: np.ndarray | None, gravity: bool) -> np.ndarray:
        self.model.opt.gravity[:] = self._g if gravity else 0.0
        try:
            self._set(q, qd)
            res = np.zeros(self.model.nv)
            mujoco.mj_rne(self.model, self.data, 0, res)
        finally:
            self.model.opt.gravity[:] = self._g
        return res[:7]

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(np.stack([self._rne(qi, None, True) for qi in q.numpy()]))

    def coriolis(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        rows = [self._rne(qi, vi, False) for qi, vi in zip(q.numpy(), qd.numpy(), strict=True)]
        return torch.from_numpy(np.stack(rows))


@pytest.fixture
def sim() -> SimpleNamespace:
    """The helpers above, as one fixture."""
    return SimpleNamespace(
        make_backend=make_backend,
        random_poses=random_poses,
        rollout=rollout,
        MujocoDynamics=MujocoDynamics,
        HOME=HOME,
        POLICY_DT=POLICY_DT,
    )
