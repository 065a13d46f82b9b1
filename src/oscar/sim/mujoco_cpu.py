"""CPU backend: N envs of one MuJoCo scene on `mujoco.batch.Batch` (threaded C stepping).

Every `step` ends with the position and velocity stages computed at the new state
(`stage=mjSTAGE_VEL`), so the views describe the current state, not the one a substep before.
Up to `PERSISTENT_MAX_ENVS` envs the batch is persistent (one MjData per env), and the next
step continues from those stages, so they cost no extra physics. Above it the batch keeps one
MjData per thread and recomputes the two stages, because 30 kB of MjData per env no longer
stays in cache and the per-thread batch then steps faster (benchmarks/sim_throughput.py; the
figures in docs/results/notes.md, "CPU backend: persistent or per-thread batch"). State fields are
zero-copy torch views of the batch's rows; derived fields are zero-copy views of the arrays the
batch copies out after every call.

The views are `oscar.sim.views.MujocoViews`' (its docstring has the formulas; all exact,
checked against MuJoCo's own functions in the tests), on the batch's arrays. Where this backend
gets their inputs:

- Jacobian: from the joint frames (`xaxis`, `xanchor`), which equals `mj_jacSite` and avoids
  `Batch.jac`, which reruns the kinematics per env and breaks the persistent batch's stage
  continuation.
- Mass matrix: the arm block of MuJoCo's sparse inertia `M`, gathered through an index map
  built with `mj_fullM`. The arm is the first kinematic tree, so free bodies in the scene never
  couple into the block.
- Gravity torques: the nominal model's `opt.gravity`, whose cross product with c_i - o_i is one
  matmul with a constant, and the subtree masses m_i of the arm joints' bodies, an (N, 7) table
  computed from the per-env body masses (see the last item).
- Validity flags (`arm_limit_hit`, `arm_world_contact`): the sensors of
  `oscar.sim.scene.add_validity_sensors`, each with a MuJoCo history buffer of
  `VALIDITY_SAMPLES` samples, which MuJoCo fills with the sensor's value of every substep; after
  a step the samples stamped at or after the step's start time are its substeps'. A step of
  more substeps than that runs in batch calls of at most `VALIDITY_SAMPLES`. The buffers are
  part of MuJoCo's state but not of the integration: checkpoints leave them out (the layout of
  a scene without them, the Warp backend's), and a restored backend starts them empty. Their
  cost: docs/results/notes.md, "Dynamics samples under a constraint".
- Per-env model parameters: the setters and `model_field` write the batch's per-env arrays
  (`Batch.expand`); `commit_model` runs `Batch.set_const` (mj_setConst per env) when a written
  field is one of mj_setConst's inputs, and recomputes the subtree masses m_i of the envs whose
  arm bodies' masses changed.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch, SimulationError

from oscar.sim.scene import in_subtree, is_setconst_input
from oscar.sim.views import MujocoViews

_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
_NONE = int(mujoco.mjtStage.mjSTAGE_NONE)

PERSISTENT_MAX_ENVS = 1024
"""Largest env count for which `persistent=None` picks a persistent batch."""

VALIDITY_SAMPLES = 4
"""Samples in the history buffer of each validity sensor: the substeps one batch call covers."""


def _as_slice(ids: np.ndarray) -> slice | np.ndarray:
    """A slice selecting the same entries as consecutive ids, else the ids."""
    if np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
        return slice(int(ids[0]), int(ids[0]) + ids.size)
    return ids


# warnings after which MuJoCo resets an env's data itself
_BAD_STATE = _as_slice(
    np.array(
        [int(getattr(mujoco.mjtWarning, f"mjWARN_{w}")) for w in ("BADQPOS", "BADQVEL", "BADQACC")]
    )
)


def _torch_view(array: np.ndarray) -> torch.Tensor:
    """Zero-copy torch view of a numpy array, also of the batch's read-only outputs."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
        return torch.from_numpy(array)


class MujocoCpuBackend(MujocoViews):
    """N envs of a scene built around the Panda (`oscar.robot.panda.build_panda`)."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        num_envs: int,
        ee_site: str = "ee",
        contact_bodies: Sequence[str] = (),
        home_qpos: np.ndarray | None = None,
        nthread: int = 0,
        max_joint_speed: float = 200.0,
        persistent: bool | None = None,
        payload_bodies: Sequence[str] = (),
    ):
        """Compile the scene and start the batch.

        Args:
          nthread: worker threads, 0 for all CPUs.
          persistent: one MjData per env (True) or per thread (False); None picks True up to
            `PERSISTENT_MAX_ENVS` envs. Both step bit-identically; only the speed differs.
          the others: as `SimBackend.__init__`.
        """
        super().__init__(
            spec,
            num_envs,
            ee_site,
            contact_bodies,
            payload_bodies,
            home_qpos,
            max_joint_speed,
            nsample=VALIDITY_SAMPLES,
        )
        m = self.model
        self.device = torch.device("cpu")
        joint_ids, link_ids = self._arm.joint_ids, self._arm.link_ids
        # plain slices when the ids are consecutive (they are for build_panda): views, no gather
        self._joint_index, self._link_index = _as_slice(joint_ids), _as_slice(link_ids)

        # subtree indicator (7, nbody): S[i, b] = 1 if body b moves with joint i
        self._subtree = np.array(
            [[in_subtree(m, b, link) for b in range(m.nbody)] for link in link_ids],
            dtype=np.float64,
        )
        self._mass_index = torch.from_numpy(self._arm_mass_index(m)).reshape(-1)  # (49,)
        gx, gy, gz = m.opt.gravity
        # (3, 3) m/s^2: c @ G = c x g for row vectors c
        self._gravity_cross = torch.tensor(
            [[0.0, -gz, gy], [gz, 0.0, -gx], [-gy, gx, 0.0]], dtype=torch.float64
        )

        if persistent is None:
            persistent = num_envs <= PERSISTENT_MAX_ENVS
        self.persistent = persistent
        """Whether the batch keeps one MjData per env (see the module docstring)."""
        self._batch = Batch(m, num_envs, nthread, persistent=persistent)
        b = self._batch
        self._qpos_np, self._qvel_np, self._ctrl_np = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        names = (
            "qpos",
            "qvel",
            "mocap_pos",
            "time",
            "site_xpos",
            "site_xquat",
            "xanchor",
            "xaxis",
            "M",
            "qfrc_bias",
            "subtree_com",
            "xpos",
            "xquat",
            "actuator_force",
            *(("sensordata",) if m.nsensordata else ()),
        )
        # zero-copy torch views of the batch's arrays, by MjData name (`_array`)
        self._out = {n: _torch_view(b.bind(n)) for n in names}
        self._time_np, self._history = b.bind("time"), b.bind("history")
        self._flag_index = {
            key: self._history_index(names)
            for key, names in (
                ("limit", self._validity.limits),
                ("contact", self._validity.contacts),
            )
        }
        self._state_keep = self._state_columns()
        self._limit_hit = np.zeros(num_envs, dtype=bool)
        self._world_contact = np.zeros(num_envs, dtype=bool)
        self._ctrl = _torch_view(self._ctrl_np)
        self._warnings = b.warning[:, _BAD_STATE, 1].copy()

        self._subtree_mass = torch.from_numpy(
            np.broadcast_to(self._subtree @ m.body_mass, (num_envs, 7)).copy()
        )
        # the bodies in some joint's subtree, and their masses `_subtree_mass` was computed from
        self._arm_bodies = np.flatnonzero(self._subtree.any(axis=0))
        self._arm_masses = np.tile(m.body_mass[self._arm_bodies], (num_envs, 1))
        self._diverged = torch.zeros(num_envs, dtype=torch.bool)
        self._cache: dict[str, torch.Tensor] = {}

        self._batch.reset(stage=_NONE)
        self._qpos_np[:, :7] = self.home_qpos
        self._batch.forward(stage=_VEL)

    # -- construction helpers ---------------------------------------------------------------
    @staticmethod
    def _arm_mass_index(m: mujoco.MjModel) -> np.ndarray:
        """(7, 7) indices of the arm block's entries in MuJoCo's sparse M."""
        data = mujoco.MjData(m)
        data.M[:] = np.arange(data.M.size) + 1.0
        dense = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, data, dense)
        index = dense[:7, :7].astype(np.int64) - 1
        if (index < 0).any():
            raise ValueError("the arm's mass-matrix block is not dense: are the joints a chain?")
        return index

    def _history_index(self, sensors: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Columns of MjData.history holding the sample times (S, K) and the values
        (S, K, dim) of the buffers of sensors S (of one dim), K samples each: a buffer is
        [user slot, cursor, K times, K samples of dim values]."""
        m = self.model
        ids = [m.sensor(name).id for name in sensors]
        dim = int(m.sensor_dim[ids[0]]) if ids else 1
        k = VALIDITY_SAMPLES
        times = np.zeros((len(ids), k), np.int64)
        values = np.zeros((len(ids), k, dim), np.int64)
        for row, sid in enumerate(ids):
            adr = int(m.sensor_historyadr[sid]) + 2
            times[row] = adr + np.arange(k)
            values[row] = adr + k + np.arange(k * dim).reshape(k, dim)
        return times, values

    def _state_columns(self) -> np.ndarray:
        """Columns of the batch's state rows that checkpoints keep: all but the validity
        sensors' history buffers (mjSTATE_HISTORY follows time, qpos, qvel and act)."""
        m = self.model
        before = sum(
            int(getattr(mujoco.mjtState, f"mjSTATE_{name}"))
            for name in ("TIME", "QPOS", "QVEL", "ACT")
        )
        start = mujoco.mj_stateSize(m, before)
        keep = np.ones(self._batch.nstate, dtype=bool)
        for name in (*self._validity.limits, *self._validity.contacts):
            sid = m.sensor(name).id
            adr = start + int(m.sensor_historyadr[sid])
            keep[adr : adr + 2 + VALIDITY_SAMPLES * (1 + int(m.sensor_dim[sid]))] = False
        return np.flatnonzero(keep)

    # -- ids and values: numpy ------------------------------------------------------------
    def _native_ids(self, ids: torch.Tensor) -> np.ndarray:
        return ids.cpu().numpy().astype(np.int64)

    def _values(self, values: torch.Tensor | np.ndarray) -> np.ndarray:
        return np.asarray(
            values.detach().cpu() if isinstance(values, torch.Tensor) else values, np.float64
        )

    # -- driving ----------------------------------------------------------------------------
    def _step(self, ctrl: torch.Tensor, substeps: int) -> None:
        self._ctrl[:, :7] = ctrl
        failed = []
        self._limit_hit[:] = False
        self._world_contact[:] = False
        for start in range(0, substeps, VALIDITY_SAMPLES):
            start_time = self._time_np.copy()
            try:
                self._batch.step(nstep=min(VALIDITY_SAMPLES, substeps - start), stage=_VEL)
            except SimulationError as err:  # those envs kept their previous state
                failed.append(np.asarray(err.ids, np.int64))
            self._record_flags(start_time)
        self._cache.clear()
        self._check_divergence(np.concatenate(failed) if failed else np.zeros(0, np.int64))

    def _record_flags(self, start_time: np.ndarray) -> None:
        """OR into the validity flags the substeps of the last batch call: the history samples
        stamped at or after `start_time` (N,) s, the envs' times before it."""
        after = start_time[:, None, None]
        for key, flags in (("limit", self._limit_hit), ("contact", self._world_contact)):
            times, values = self._flag_index[key]
            if not times.size:
                continue
            acted = (self._history[:, values] != 0).any(-1)  # (N, S, K)
            flags |= (acted & (self._history[:, times] >= after)).any(axis=(1, 2))

    def _check_divergence(self, failed: np.ndarray) -> None:
        warn = self._batch.warning[:, _BAD_STATE, 1]
        speed = np.abs(self._qvel_np[:, :7]).max(axis=1)  # (N,) rad/s
        # fast path, one test for all envs: MuJoCo's own checks catch non-finite states (the
        # warnings), the speed bound catches the exploding ones (and NaN: NaN <= x is False)
        if (
            not failed.size
            and np.array_equal(warn, self._warnings)
            and (speed.max() <= self.max_joint_speed)
        ):
            self._diverged.zero_()
            return
        bad = (warn != self._warnings).any(axis=1)  # MuJoCo reset these envs itself
        self._warnings[:] = warn
        bad[failed] = True
        with np.errstate(invalid="ignore"):
            bad |= ~(speed <= self.max_joint_speed)
        self._diverged[:] = torch.from_numpy(bad)
        if bad.any():
            ids = np.flatnonzero(bad)
            self.num_diverged_total += ids.size
            self.reset(ids, torch.from_numpy(np.broadcast_to(self.home_qpos, (ids.size, 7)).copy()))

    def _reset(
        self,
        ids: np.ndarray,
        qpos: np.ndarray,
        qvel: np.ndarray | None,
        placements: list[tuple[int, np.ndarray, np.ndarray]],
    ) -> None:
        order = np.argsort(ids)
        self._batch.reset(ids[order], stage=_NONE)
        self._qpos_np[ids, :7] = qpos
        if qvel is not None:
            self._qvel_np[ids, :7] = qvel
        for adr, pos, quat in placements:
            self._qpos_np[ids, adr : adr + 3] = pos
            self._qpos_np[ids, adr + 3 : adr + 7] = quat
        self._warnings[ids] = self._batch.warning[ids][:, _BAD_STATE, 1]
        self._batch.forward(ids[order], stage=_VEL)
        self._cache.clear()

    def _place_free_body(
        self, ids: np.ndarray, adr: int, dof: int, pos: np.ndarray, quat: np.ndarray
    ) -> None:
        self._qpos_np[ids, adr : adr + 3] = pos
        self._qpos_np[ids, adr + 3 : adr + 7] = quat
        self._qvel_np[ids, dof : dof + 6] = 0.0
        if ids.size:
            self._batch.forward(np.sort(ids), stage=_VEL)
        self._cache.clear()

    def _forward(self, ids: np.ndarray | None) -> None:
        self._batch.forward(None if ids is None else np.sort(ids), stage=_VEL)
        self._cache.clear()

    # -- state views: the shared ones are MujocoViews' -------------------------------------
    def _array(self, name: str) -> torch.Tensor:
        return self._out[name]

    def _com_cross_gravity(self, com: torch.Tensor) -> torch.Tensor:
        return com @ self._gravity_cross  # (N, 7, 3) m^2/s^2, one matmul with a constant

    def _subtree_masses(self) -> torch.Tensor:
        return self._subtree_mass

    @property
    def ee_quat(self) -> torch.Tensor:
        return self._out["site_xquat"][:, self._ee]

    @property
    def arm_limit_hit(self) -> torch.Tensor:
        return torch.from_numpy(self._limit_hit)

    @property
    def arm_world_contact(self) -> torch.Tensor:
        return torch.from_numpy(self._world_contact)

    # -- per-env model parameters (domain randomization) ------------------------------------
    def _field_array(self, name: str) -> np.ndarray:
        """(N, ...) live per-env values of an expandable MjModel field (`Batch.expand`: the
        field becomes per-env on first use); `model_field` hands out a zero-copy torch view.

        `opt.gravity` is refused: the `gravity` view is computed with the nominal model's
        gravity (a constant), so a per-env gravity would make it silently wrong."""
        if name == "opt.gravity":
            raise ValueError(
                "the cpu backend's gravity view assumes the model's own opt.gravity:"
                " a per-env gravity is not supported (the warp backend's is)"
            )
        return self._batch.expand(name)

    def _masses_written(self, ids: np.ndarray) -> None:
        self._update_subtree_mass(ids)

    def body_mass(self, name: str) -> torch.Tensor:
        masses = self._batch.expanded("body_mass")
        bid = self._body_id(name)
        if masses is None:
            return torch.full(
                (self.num_envs,), float(self.model.body_mass[bid]), dtype=torch.float64
            )
        return torch.from_numpy(masses[:, bid].copy())

    def _commit(self, ids: np.ndarray | None, pending: tuple[str, ...]) -> None:
        """Run mj_setConst on envs `ids` (all if None) if a pending field is one of its inputs,
        and refresh the subtree masses `gravity` uses where an arm body's mass changed."""
        ids = np.arange(self.num_envs) if ids is None else np.sort(ids)
        if not ids.size:
            return
        if "body_mass" in pending:
            masses = self._batch.expand("body_mass")[ids][:, self._arm_bodies]
            changed = (masses != self._arm_masses[ids]).any(axis=1)
            if changed.any():
                self._update_subtree_mass(ids[changed])
        if any(is_setconst_input(name) for name in pending):
            self._batch.set_const(ids)

    def _update_subtree_mass(self, ids: np.ndarray) -> None:
        """Recompute the arm joints' subtree masses (N, 7) kg of envs `ids` from their masses."""
        masses = self._batch.expand("body_mass")
        self._subtree_mass[torch.from_numpy(ids)] = torch.from_numpy(masses[ids] @ self._subtree.T)
        self._arm_masses[ids] = masses[ids][:, self._arm_bodies]

    # -- checkpointing ----------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The integration state of every env (MuJoCo's mjSTATE_INTEGRATION rows without the
        validity sensors' history buffers), the per-env model parameters written so far, and
        the divergence bookkeeping."""
        expanded = {name: np.array(self._batch.expand(name)) for name in sorted(self._written)}
        return {
            "state": self._batch.state[:, self._state_keep],
            "expanded": expanded,
            "subtree_mass": self._subtree_mass.clone(),
            "warnings": self._warnings.copy(),
            "num_diverged_total": self.num_diverged_total,
        }

    def _load_state(self, state: dict) -> None:
        """Restore a `state_dict` of a backend of the same scene and size (the validity
        sensors' history buffers start empty)."""
        shape = (self.num_envs, self._state_keep.size)
        if state["state"].shape != shape:
            raise ValueError(
                f"state of shape {state['state'].shape} does not fit this backend's {shape}"
            )
        pending = tuple(self._pending)
        for name, values in state["expanded"].items():
            self._batch.expand(name)[...] = values
            self._written.add(name)
        if any(is_setconst_input(name) for name in (*pending, *state["expanded"])):
            self._batch.set_const()
        rows = np.zeros_like(self._batch.state)  # history buffers empty
        rows[:, self._state_keep] = state["state"]
        self._batch.state[...] = rows
        self._subtree_mass[...] = state["subtree_mass"]
        masses = self._batch.expanded("body_mass")
        self._arm_masses[...] = (self.model.body_mass if masses is None else masses)[
            ..., self._arm_bodies
        ]
        self._warnings[...] = state["warnings"]
        self.num_diverged_total = state["num_diverged_total"]
        self._batch.forward(stage=_VEL)
        self._cache.clear()

    # -- one env as plain MuJoCo objects ----------------------------------------------------
    def env_model(self, env: int, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
        """Env `env`'s model with its per-env parameters (for rendering or any mj_ function)."""
        return self._batch.get_model(int(self._ids([env])[0]), model)

    def env_data(self, env: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Env `env`'s whole MjData, current after the last call (a per-thread batch keeps
        only the state, so its derived fields are recomputed here with `mj_forward`)."""
        env = int(self._ids([env])[0])
        data = self._batch.get_data(env, data)
        if not self.persistent:
            mujoco.mj_forward(self.env_model(env), data)
        return data
