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
  `oscar.sim.backend.add_validity_sensors`, each with a MuJoCo history buffer of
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

from oscar.sim.backend import add_validity_sensors
from oscar.sim.views import MujocoViews, add_contact_sensors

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
_DOF_FIELDS = ("dof_damping", "dof_frictionloss", "dof_armature")
# the model fields mj_setConst reads, as `Batch.expand` documents them (all, if unlisted)
_SETCONST_INPUTS = frozenset(getattr(mujoco.MjModel, "_setconst_inputs", ()))


def _is_setconst_input(name: str) -> bool:
    """Whether mj_setConst reads model field `name`, so that `commit_model` reruns it after a
    write: the fields MuJoCo lists in `MjModel._setconst_inputs` and the MjOption fields."""
    return name.startswith("opt.") or not _SETCONST_INPUTS or name in _SETCONST_INPUTS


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
          spec: the scene; copied, not modified.
          num_envs: N, at least 1.
          ee_site: the site whose pose, twist and Jacobian are the end effector's.
          contact_bodies: bodies whose net contact force `contact_force` reports.
          home_qpos: (7,) rad pose a diverged env is reset to; the model's qpos0 if None.
          nthread: worker threads, 0 for all CPUs.
          max_joint_speed: rad/s; an env whose arm exceeds it is treated as diverged.
          persistent: one MjData per env (True) or per thread (False); None picks True up to
            `PERSISTENT_MAX_ENVS` envs. Both step bit-identically; only the speed differs.
          payload_bodies: bodies welded to the arm that belong to the task (the pitcher, the
            pusher weight): their contacts set no validity flag
            (`oscar.sim.backend.validity_bodies`).
        """
        super().__init__()
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        spec = spec.copy()
        self._contact_bodies = tuple(contact_bodies)
        add_contact_sensors(spec, self._contact_bodies)
        self._validity = add_validity_sensors(spec, payload_bodies, nsample=VALIDITY_SAMPLES)
        self.model = spec.compile()
        self.spec = spec
        m = self.model
        self.num_envs = num_envs
        self.timestep = float(m.opt.timestep)
        self.device = torch.device("cpu")
        self.max_joint_speed = max_joint_speed

        joint_ids, link_ids = self._find_arm(ee_site, home_qpos)
        # plain slices when the ids are consecutive (they are for build_panda): views, no gather
        self._joint_index, self._link_index = _as_slice(joint_ids), _as_slice(link_ids)

        # subtree indicator (7, nbody): S[i, b] = 1 if body b moves with joint i
        self._subtree = np.array(
            [[self._in_subtree(b, link) for b in range(m.nbody)] for link in link_ids],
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
        names = ("qpos", "qvel", "mocap_pos", "time", "site_xpos", "site_xquat", "xanchor",
                 "xaxis", "M", "qfrc_bias", "subtree_com", "xpos", "xquat", "actuator_force",
                 *(("sensordata",) if m.nsensordata else ()))  # fmt: skip
        # zero-copy torch views of the batch's arrays, by MjData name (`_array`)
        self._out = {n: _torch_view(b.bind(n)) for n in names}
        self._time_np, self._history = b.bind("time"), b.bind("history")
        self._flag_index = {
            key: self._history_index(names)
            for key, names in (("limit", self._validity.limits),
                               ("contact", self._validity.contacts))
        }  # fmt: skip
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
        self.num_diverged_total = 0
        """Diverged envs since construction, summed over steps."""
        self._cache: dict[str, torch.Tensor] = {}
        self._written: set[str] = set()  # model fields given per-env values (for checkpoints)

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
        before = sum(int(getattr(mujoco.mjtState, f"mjSTATE_{name}"))
                     for name in ("TIME", "QPOS", "QVEL", "ACT"))  # fmt: skip
        start = mujoco.mj_stateSize(m, before)
        keep = np.ones(self._batch.nstate, dtype=bool)
        for name in (*self._validity.limits, *self._validity.contacts):
            sid = m.sensor(name).id
            adr = start + int(m.sensor_historyadr[sid])
            keep[adr : adr + 2 + VALIDITY_SAMPLES * (1 + int(m.sensor_dim[sid]))] = False
        return np.flatnonzero(keep)

    # -- ids --------------------------------------------------------------------------------
    def _ids(self, env_ids: torch.Tensor | np.ndarray | Sequence[int]) -> np.ndarray:
        """Validated int64 env ids (any order, unique) as numpy."""
        ids = np.asarray(env_ids.cpu() if isinstance(env_ids, torch.Tensor) else env_ids)
        if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
            raise ValueError(
                f"env_ids must be a 1-D integer array, got shape {ids.shape} {ids.dtype}"
            )
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_envs):
            bad = ids[(ids < 0) | (ids >= self.num_envs)][0]
            raise IndexError(f"env id {bad} out of range [0, {self.num_envs})")
        if np.unique(ids).size != ids.size:
            raise ValueError("env_ids must be unique")
        return ids.astype(np.int64)

    def _rows(
        self, values: torch.Tensor | np.ndarray, n: int, shape: tuple[int, ...], what: str
    ) -> np.ndarray:
        array = np.asarray(
            values.detach().cpu() if isinstance(values, torch.Tensor) else values, np.float64
        )
        if array.shape == shape:
            array = np.broadcast_to(array, (n, *shape))
        if array.shape != (n, *shape):
            raise ValueError(
                f"{what} must have shape ({n}, {', '.join(map(str, shape))}), got {array.shape}"
            )
        return array

    # -- driving ----------------------------------------------------------------------------
    def step(self, ctrl: torch.Tensor, substeps: int = 4) -> None:
        if ctrl.shape != (self.num_envs, 7):
            raise ValueError(f"ctrl must have shape ({self.num_envs}, 7), got {tuple(ctrl.shape)}")
        if substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {substeps}")
        self._require_committed("step")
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

    def reset(
        self,
        env_ids: torch.Tensor | np.ndarray,
        qpos: torch.Tensor,
        qvel: torch.Tensor | None = None,
        free_bodies: dict[str, tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> None:
        self._require_committed("reset")
        ids = self._ids(env_ids)
        qpos_np = self._rows(qpos, ids.size, (7,), "qpos")
        qvel_np = None if qvel is None else self._rows(qvel, ids.size, (7,), "qvel")
        writes = []
        for name, (pos, quat) in (free_bodies or {}).items():
            adr = int(self.model.jnt_qposadr[self._free_joint(name)])
            writes.append((adr, self._rows(pos, ids.size, (3,), f"{name} pos"),
                           self._rows(quat, ids.size, (4,), f"{name} quat")))  # fmt: skip
        if ids.size == 0:
            return
        order = np.argsort(ids)
        self._batch.reset(ids[order], stage=_NONE)
        self._qpos_np[ids, :7] = qpos_np
        if qvel_np is not None:
            self._qvel_np[ids, :7] = qvel_np
        for adr, pos, quat in writes:
            self._qpos_np[ids, adr : adr + 3] = pos
            self._qpos_np[ids, adr + 3 : adr + 7] = quat / np.linalg.norm(
                quat, axis=1, keepdims=True
            )
        self._warnings[ids] = self._batch.warning[ids][:, _BAD_STATE, 1]
        self._batch.forward(ids[order], stage=_VEL)
        self._cache.clear()

    def set_free_body(
        self,
        env_ids: torch.Tensor | np.ndarray,
        name: str,
        pos: torch.Tensor,
        quat: torch.Tensor,
    ) -> None:
        self._require_committed("set_free_body")
        ids = self._ids(env_ids)
        joint = self._free_joint(name)
        adr, dof = int(self.model.jnt_qposadr[joint]), int(self.model.jnt_dofadr[joint])
        pos_np = self._rows(pos, ids.size, (3,), f"{name} pos")
        quat_np = self._rows(quat, ids.size, (4,), f"{name} quat")
        self._qpos_np[ids, adr : adr + 3] = pos_np
        self._qpos_np[ids, adr + 3 : adr + 7] = quat_np / np.linalg.norm(
            quat_np, axis=1, keepdims=True
        )
        self._qvel_np[ids, dof : dof + 6] = 0.0
        if ids.size:
            self._batch.forward(np.sort(ids), stage=_VEL)
        self._cache.clear()

    def forward(self, env_ids: torch.Tensor | np.ndarray | None = None) -> None:
        self._require_committed("forward")
        ids = None if env_ids is None else np.sort(self._ids(env_ids))
        self._batch.forward(ids, stage=_VEL)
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
    def set_dof_params(
        self, field: str, env_ids: torch.Tensor | np.ndarray, values: torch.Tensor
    ) -> None:
        if field not in _DOF_FIELDS:
            raise ValueError(f"unknown dof field {field!r}; valid: {list(_DOF_FIELDS)}")
        ids = self._ids(env_ids)
        self._batch.expand(field)[ids, :7] = self._rows(values, ids.size, (7,), field)
        self._written.add(field)
        self._mark_pending(field)

    def set_body_mass(
        self,
        env_ids: torch.Tensor | np.ndarray,
        body: str,
        mass: torch.Tensor,
        scale_inertia: bool = True,
    ) -> None:
        ids = self._ids(env_ids)
        new = self._rows(mass, ids.size, (), f"{body} mass")
        if (new <= 0).any():
            raise ValueError(f"{body} mass must be positive")
        bid = self._body_id(body)
        masses = self._batch.expand("body_mass")
        if scale_inertia:
            inertia = self._batch.expand("body_inertia")
            inertia[ids, bid] *= (new / masses[ids, bid])[:, None]
        masses[ids, bid] = new
        fields = ("body_mass", "body_inertia") if scale_inertia else ("body_mass",)
        self._written.update(fields)
        for name in fields:
            self._mark_pending(name)
        self._update_subtree_mass(ids)

    def body_mass(self, name: str) -> torch.Tensor:
        masses = self._batch.expanded("body_mass")
        bid = self._body_id(name)
        if masses is None:
            return torch.full(
                (self.num_envs,), float(self.model.body_mass[bid]), dtype=torch.float64
            )
        return torch.from_numpy(masses[:, bid].copy())

    def set_geom_friction(
        self, env_ids: torch.Tensor | np.ndarray, geom: str, friction: torch.Tensor
    ) -> None:
        ids = self._ids(env_ids)
        try:
            gid = self.model.geom(geom).id
        except KeyError:
            raise KeyError(f"no geom named {geom!r}") from None
        values = self._rows(friction, ids.size, (), f"{geom} friction")
        if (values < 0).any():
            raise ValueError(f"{geom} friction must be non-negative")
        self._batch.expand("geom_friction")[ids, gid, 0] = values
        self._written.add("geom_friction")
        self._mark_pending("geom_friction")

    def model_field(self, name: str) -> torch.Tensor:
        """(N, ...) live per-env values of an expandable MjModel field (`Batch.expand`: the
        field becomes per-env on first use), a zero-copy torch view of the batch's array.

        `opt.gravity` is refused: the `gravity` view is computed with the nominal model's
        gravity (a constant), so a per-env gravity would make it silently wrong."""
        if name == "opt.gravity":
            raise ValueError("the cpu backend's gravity view assumes the model's own opt.gravity:"
                             " a per-env gravity is not supported (the warp backend's is)")  # fmt: skip
        view = torch.from_numpy(self._batch.expand(name))
        self._written.add(name)
        self._mark_pending(name)
        return view

    def commit_model(self, env_ids: torch.Tensor | np.ndarray | None = None) -> None:
        """Run mj_setConst on envs `env_ids` (all if None) if a pending field is one of its
        inputs, and refresh the subtree masses `gravity` uses where an arm body's mass changed;
        then clear the pending writes."""
        ids = np.arange(self.num_envs) if env_ids is None else np.sort(self._ids(env_ids))
        pending = self._take_pending()
        if not ids.size:
            return
        if "body_mass" in pending:
            masses = self._batch.expand("body_mass")[ids][:, self._arm_bodies]
            changed = (masses != self._arm_masses[ids]).any(axis=1)
            if changed.any():
                self._update_subtree_mass(ids[changed])
        if any(_is_setconst_input(name) for name in pending):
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

    def load_state_dict(self, state: dict) -> None:
        """Restore a `state_dict` of a backend of the same scene and size (the validity
        sensors' history buffers start empty)."""
        shape = (self.num_envs, self._state_keep.size)
        if state["state"].shape != shape:
            raise ValueError(
                f"state of shape {state['state'].shape} does not fit this backend's {shape}"
            )
        pending = self._take_pending()
        for name, values in state["expanded"].items():
            self._batch.expand(name)[...] = values
            self._written.add(name)
        if any(_is_setconst_input(name) for name in (*pending, *state["expanded"])):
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
