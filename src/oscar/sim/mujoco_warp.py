"""GPU backend: N envs of one MuJoCo scene on MuJoCo Warp (`mujoco_warp`), batched on one device.

The same interface and physics as `MujocoCpuBackend`, run by MuJoCo Warp's kernels: on a CUDA
GPU for thousands of envs, or on Warp's CPU device (slowly, for tests). The scene is the same
MJCF model; every env is a Warp "world".

Precision: MuJoCo Warp computes in float32. The interface's views are float64 (what tasks and
controllers expect), so the backend keeps float64 copies of Warp's arrays on the device and
refreshes them in place after every `step`, `reset`, `forward` and `set_free_body` (one cast per
field on the device, no copy to the host): they are live like the CPU backend's. `qpos`, `qvel`
and `mocap_pos` are writable; what is written into them reaches Warp (rounded to float32) at the
next call. `model_field` likewise hands out float64 per-env values, which `commit_model` (required
before the next step by the ordering rule) hands to Warp's float32 arrays. On a GPU the views
are CUDA tensors, so torch must be a CUDA build there (`make test` installs the CPU build).

The views are `oscar.sim.views.MujocoViews`' (its docstring has the formulas; checked against
the CPU backend in the tests), on the float64 copies. How this backend gets their inputs and the
views it computes itself:

- Stages: a physics step is MuJoCo Warp's `step2` (actuation, acceleration, constraint solver,
  integration) followed by `step1` (position and velocity stages, and their sensors) at the new
  state, so that, as in the CPU backend's persistent batch, the views describe the current state
  and the next step continues from those stages at no extra cost. `step1` clears the sensor
  data, so the acceleration-stage sensors (contact forces) of the last substep are saved before
  it and put back after: they read as in the CPU backend, from the last substep.
- Mass matrix: the arm block of MuJoCo Warp's CSR inertia `M` (crb + armature).
- Gravity torques: the gravity `opt.gravity` and the subtree masses m_i (`body_subtreemass`) of
  MuJoCo Warp's model arrays, per env where they were given per-env values (`commit_model`).
- Validity flags (`arm_limit_hit`, `arm_world_contact`): the sensors of
  `oscar.sim.scene.add_validity_sensors`, read on the device after every substep's physics
  (a kernel sets an env's flag where one of them is non-zero), inside the step's graph.
- End-effector orientation: the site's body orientation times the site's local quaternion.

Per-env model parameters: `oscar.sim.warp_model` (the mixin `WarpModelFields`).

Divergence guard: after each step, an env whose state is not finite (or beyond mjMAXVAL) or whose
arm exceeds `max_joint_speed` is reset to the home pose and flagged in `diverged`; finding out
whether any env diverged costs one device-to-host read of a flag per step.

Graphs: the Warp work of `step` (per substep count), of the stage recomputation and of the reset
is captured once and replayed (CUDA graphs on a GPU, Warp's recorded launches on its CPU device),
which removes the launch and Python overhead of MuJoCo Warp's many small kernels; the results are
those of eager launches, bit for bit. Giving a field per-env storage replaces an array, so the
graphs are captured again after it. `set_const` is not captured.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import mujoco
import numpy as np
import torch

from oscar.sim.views import MujocoViews
from oscar.sim.warp_model import WarpModelFields
from oscar.sim.warp_runtime import (
    clear_flags,
    flag_nonzero,
    gather_columns,
    mjw,
    scatter_columns,
    warp_device,
    wp,
)

_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)  # the CPU batch's state rows, the same layout

# the MuJoCo Warp Data arrays the views read (and ctrl, written by `step`)
_DATA_VIEWS = ("qpos", "qvel", "ctrl", "mocap_pos", "time", "site_xpos", "xpos", "xquat",
               "xanchor", "xaxis", "subtree_com", "M", "qfrc_bias", "actuator_force",
               "sensordata")  # fmt: skip


def _quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


class MujocoWarpBackend(WarpModelFields, MujocoViews):
    """N envs of a scene built around the Panda (`oscar.robot.panda.build_panda`), on MuJoCo
    Warp."""

    def __init__(
        self,
        spec: mujoco.MjSpec,
        num_envs: int,
        ee_site: str = "ee",
        contact_bodies: Sequence[str] = (),
        home_qpos: np.ndarray | None = None,
        nthread: int = 0,
        max_joint_speed: float = 200.0,
        device: str | torch.device | None = None,
        nconmax: int | None = None,
        njmax: int | None = None,
        graph: bool = True,
        payload_bodies: Sequence[str] = (),
    ):
        """Compile the scene and put N copies of it on the device.

        Args:
          nthread: unused (the CPU backend's worker threads); accepted so that every backend
            takes the env's options.
          device: the Warp/torch device ("cuda", "cuda:1", "cpu"); None picks CUDA if there is
            a GPU, else Warp's CPU device.
          nconmax: contacts allocated per env (MuJoCo Warp's default if None; raise it for
            scenes with many contacts).
          njmax: constraint rows allocated per env (MuJoCo Warp's default if None).
          graph: replay the Warp work from captured graphs (see the module docstring); False
            launches every kernel eagerly. The results are the same.
          the others: as `SimBackend.__init__`.
        """
        del nthread
        super().__init__(
            spec, num_envs, ee_site, contact_bodies, payload_bodies, home_qpos, max_joint_speed
        )
        m = self.model
        self._wp_device = warp_device(device)
        self.device = torch.device(wp.device_to_torch(self._wp_device))
        self._graph = graph

        self._joint_index = torch.from_numpy(self._arm.joint_ids).to(self.device)
        self._link_index = torch.from_numpy(self._arm.link_ids).to(self.device)
        self._ee_body = int(m.site_bodyid[self._ee])
        self._home = torch.from_numpy(self.home_qpos).to(self.device)
        self._mass_index = torch.from_numpy(self._arm_mass_index(m)).reshape(-1).to(self.device)
        self._rk4 = m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4

        data = mujoco.MjData(m)
        data.qpos[:7] = self.home_qpos
        mujoco.mj_forward(m, data)
        with wp.ScopedDevice(self._wp_device):
            self._m = mjw.put_model(m)
            self._d = mjw.put_data(m, data, nworld=num_envs, nconmax=nconmax, njmax=njmax)
            self._reset_mask = wp.zeros(num_envs, dtype=bool)
            # acceleration-stage sensor entries, kept across the stage recomputation
            needs_acc = m.sensor_needstage == int(mujoco.mjtStage.mjSTAGE_ACC)
            acc_index = self._sensor_columns(np.flatnonzero(needs_acc))
            self._acc_index = wp.array(acc_index, dtype=wp.int32)
            self._acc_saved = wp.zeros((num_envs, acc_index.size), dtype=wp.float32)
            # the validity sensors' sensordata columns, and the flags they set
            self._flag_columns = {
                key: wp.array(self._sensor_columns([m.sensor(n).id for n in names]), dtype=wp.int32)
                for key, names in (
                    ("limit", self._validity.limits),
                    ("contact", self._validity.contacts),
                )
            }
            self._flags = {key: wp.zeros(num_envs, dtype=wp.bool) for key in self._flag_columns}
        self._flag_views = {key: wp.to_torch(flags) for key, flags in self._flags.items()}
        self._stream_cache: dict[int, Any] = {}
        self._graphs: dict[Any, Any] = {}

        # Warp's arrays as float32 torch views, and their float64 copies (the interface's views)
        d = self._d
        self._w = {
            name: wp.to_torch(getattr(d, name)) for name in _DATA_VIEWS if getattr(d, name).size
        }
        if d.M.shape[1] != m.nC:
            raise ValueError(f"MuJoCo Warp's M has {d.M.shape[1]} entries, MuJoCo's nC is {m.nC}")
        shapes = {"mocap_pos": (num_envs, m.nmocap, 3), "sensordata": (num_envs, 0)}
        self._f64 = {
            name: torch.zeros(
                tuple(self._w[name].shape) if name in self._w else shapes[name],
                dtype=torch.float64,
                device=self.device,
            )
            for name in (*self._w, *(k for k in shapes if k not in self._w))
            if name != "ctrl"
        }
        self._ee_quat = torch.zeros(num_envs, 4, dtype=torch.float64, device=self.device)
        self._model_views: dict[str, torch.Tensor] = {}
        self._per_env: set[str] = set()  # model fields given (N, ...) storage
        self._fields: dict[str, torch.Tensor] = {}  # float64 values handed out by model_field
        self._diverged = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self._cache: dict[str, torch.Tensor] = {}

        self._run("stages", self._stages)
        self._pull()

    # -- construction helpers ---------------------------------------------------------------
    def _sensor_columns(self, ids: Sequence[int] | np.ndarray) -> np.ndarray:
        """The sensordata columns of the sensors `ids`, int32."""
        m = self.model
        columns = [np.arange(m.sensor_adr[s], m.sensor_adr[s] + m.sensor_dim[s]) for s in ids]
        return np.concatenate(columns or [np.zeros(0, np.int64)]).astype(np.int32)

    @staticmethod
    def _arm_mass_index(m: mujoco.MjModel) -> np.ndarray:
        """(7, 7) indices of the arm block's entries in the CSR inertia M (lower triangle,
        MuJoCo's `M_rowadr`, `M_rownnz`, `M_colind`, the layout MuJoCo Warp keeps)."""
        index = np.full((7, 7), -1, dtype=np.int64)
        for row in range(7):
            for adr in range(m.M_rowadr[row], m.M_rowadr[row] + m.M_rownnz[row]):
                col = m.M_colind[adr]
                if col < 7:
                    index[row, col] = index[col, row] = adr
        if (index < 0).any():
            raise ValueError("the arm's mass-matrix block is not dense: are the joints a chain?")
        return index

    # -- Warp calls: device, streams, graphs --------------------------------------------------
    @contextmanager
    def _on_device(self) -> Iterator[None]:
        """Warp work on the backend's device, ordered after the torch work queued before it and
        before the torch work queued after it (CUDA: Warp's stream waits on torch's and back)."""
        with wp.ScopedDevice(self._wp_device):
            if not self._wp_device.is_cuda:
                yield
                return
            handle = torch.cuda.current_stream(self.device).cuda_stream
            if handle not in self._stream_cache:
                self._stream_cache[handle] = wp.stream_from_torch(
                    torch.cuda.current_stream(self.device)
                )
            torch_stream, warp_stream = self._stream_cache[handle], self._wp_device.stream
            warp_stream.wait_stream(torch_stream)
            yield
            torch_stream.wait_stream(warp_stream)

    def _run(self, key: Any, program: Callable[[], None]) -> None:
        """Run `program` (Warp launches only), through a captured graph if graphs are on."""
        with self._on_device():
            if not self._graph:
                program()
                return
            if key not in self._graphs:
                with wp.ScopedCapture() as capture:
                    program()
                self._graphs[key] = capture.graph
            wp.capture_launch(self._graphs[key])

    def _stages(self) -> None:
        """Position and velocity stages at the current state (MuJoCo Warp's `step1`), keeping the
        acceleration-stage sensor values."""
        n = self._acc_index.shape[0]
        if n:
            wp.launch(
                gather_columns,
                dim=(self.num_envs, n),
                inputs=[self._d.sensordata, self._acc_index],
                outputs=[self._acc_saved],
            )
        mjw.step1(self._m, self._d)
        if n:
            wp.launch(
                scatter_columns,
                dim=(self.num_envs, n),
                inputs=[self._acc_saved, self._acc_index],
                outputs=[self._d.sensordata],
            )

    def _substeps(self, substeps: int) -> None:
        """`substeps` physics steps from the current stages, ending with the stages at the new
        state; the validity flags of every substep's sensors."""
        wp.launch(
            clear_flags, dim=self.num_envs, inputs=[self._flags["limit"], self._flags["contact"]]
        )
        for s in range(substeps):
            if self._rk4:  # step2 integrates with Euler only: RK4 runs whole steps
                mjw.step(self._m, self._d)
            else:
                mjw.step2(self._m, self._d)
            self._record_flags()
            if not self._rk4 and s < substeps - 1:
                mjw.step1(self._m, self._d)
        self._stages()

    def _record_flags(self) -> None:
        """Set the flags of the envs whose validity sensors read non-zero in this substep."""
        for key, columns in self._flag_columns.items():
            if columns.shape[0]:
                wp.launch(
                    flag_nonzero,
                    dim=(self.num_envs, columns.shape[0]),
                    inputs=[self._d.sensordata, columns],
                    outputs=[self._flags[key]],
                )

    def _reset_program(self) -> None:
        mjw.reset_data(self._m, self._d, reset=self._reset_mask)

    def _push(self) -> None:
        """Hand what was written into the float64 state views to Warp."""
        for name in ("qpos", "qvel", "mocap_pos"):
            if name in self._w:
                self._w[name].copy_(self._f64[name])

    def _pull(self) -> None:
        """Refresh the float64 views from Warp's arrays."""
        for name, view in self._w.items():
            if name != "ctrl":
                self._f64[name].copy_(view)
        site_quat = self._model_array_view("site_quat")[:, self._ee].double()  # (1 or N, 4)
        quat = _quat_mul(self._f64["xquat"][:, self._ee_body], site_quat)
        self._ee_quat.copy_(quat / quat.norm(dim=-1, keepdim=True))
        self._cache.clear()

    # -- ids and values: torch on the device ---------------------------------------------------
    def _native_ids(self, ids: torch.Tensor) -> torch.Tensor:
        return ids.to(device=self.device, dtype=torch.int64)

    def _values(self, values: torch.Tensor | np.ndarray) -> torch.Tensor:
        return torch.as_tensor(values, dtype=torch.float64).to(self.device)

    # -- driving ----------------------------------------------------------------------------
    def _step(self, ctrl: torch.Tensor, substeps: int) -> None:
        self._push()
        self._w["ctrl"][:, :7] = ctrl.to(self.device)
        self._run(("step", substeps), lambda: self._substeps(substeps))
        self._pull()
        self._check_divergence()

    def _check_divergence(self) -> None:
        qpos, qvel = self._f64["qpos"], self._f64["qvel"]
        speed = qvel[:, :7].abs().amax(dim=1)  # (N,) rad/s
        # NaN compares False: a non-finite state fails both bounds
        bound = mujoco.mjMAXVAL
        healthy = (qpos.abs() <= bound).all(dim=1) & (qvel.abs() <= bound).all(dim=1)
        bad = ~healthy | ~(speed <= self.max_joint_speed)
        self._diverged.copy_(bad)
        if bool(bad.any()):  # the step's one device-to-host read
            ids = bad.nonzero().squeeze(1)
            self.num_diverged_total += int(ids.numel())
            self.reset(ids, self._home.expand(ids.numel(), 7))

    def _reset(
        self,
        ids: torch.Tensor,
        qpos: torch.Tensor,
        qvel: torch.Tensor | None,
        placements: list[tuple[int, torch.Tensor, torch.Tensor]],
    ) -> None:
        self._push()
        mask = wp.to_torch(self._reset_mask)
        mask.zero_()
        mask[ids] = True
        self._run("reset", self._reset_program)
        self._w["actuator_force"][ids] = 0.0  # as MuJoCo's reset (MuJoCo Warp's keeps it)
        qpos32, qvel32 = self._w["qpos"], self._w["qvel"]
        qpos32[ids, :7] = qpos.to(qpos32.dtype)
        if qvel is not None:
            qvel32[ids, :7] = qvel.to(qvel32.dtype)
        for adr, pos, quat in placements:
            qpos32[ids, adr : adr + 3] = pos.to(qpos32.dtype)
            qpos32[ids, adr + 3 : adr + 7] = quat.to(qpos32.dtype)
        self._run("stages", self._stages)
        self._pull()

    def _place_free_body(
        self, ids: torch.Tensor, adr: int, dof: int, pos: torch.Tensor, quat: torch.Tensor
    ) -> None:
        qpos, qvel = self._f64["qpos"], self._f64["qvel"]
        qpos[ids, adr : adr + 3] = pos
        qpos[ids, adr + 3 : adr + 7] = quat
        qvel[ids, dof : dof + 6] = 0.0
        self._forward(None)

    def _forward(self, ids: torch.Tensor | None) -> None:
        """Recompute the views from the current state. MuJoCo Warp recomputes every env; those
        outside `ids` get the values they had (their state did not change)."""
        del ids
        self._push()
        self._run("stages", self._stages)
        self._pull()

    # -- state views: the shared ones are MujocoViews' -------------------------------------
    def _array(self, name: str) -> torch.Tensor:
        return self._f64[name]

    def _com_cross_gravity(self, com: torch.Tensor) -> torch.Tensor:
        gravity = self._model_array_view("opt.gravity").double()[:, None, :]  # (1 or N, 1, 3)
        return torch.linalg.cross(com, gravity.expand_as(com), dim=-1)  # (N, 7, 3) m^2/s^2

    def _subtree_masses(self) -> torch.Tensor:
        return self._model_array_view("body_subtreemass")[:, self._link_index].double()

    @property
    def ee_quat(self) -> torch.Tensor:
        return self._ee_quat

    @property
    def arm_limit_hit(self) -> torch.Tensor:
        return self._flag_views["limit"]

    @property
    def arm_world_contact(self) -> torch.Tensor:
        return self._flag_views["contact"]

    # -- checkpointing ----------------------------------------------------------------------
    def _state_rows(self) -> np.ndarray:
        """(N, nstate) float64 mjSTATE_INTEGRATION rows of every env (the CPU batch's layout)."""
        self._push()
        size = mujoco.mj_stateSize(self.model, _STATE)
        with self._on_device():
            rows = wp.zeros((self.num_envs, size), dtype=wp.float32)
            mjw.get_state(self._m, self._d, rows, _STATE)
        return rows.numpy().astype(np.float64)

    def state_dict(self) -> dict[str, Any]:
        """The integration state of every env (MuJoCo's mjSTATE_INTEGRATION rows, as the CPU
        backend's, float32 values), the per-env model parameters written so far (MjModel's
        layout) and the divergence count; numpy, on the host. A CPU backend's state_dict loads
        here and this one there (values rounded to float32 here)."""
        expanded = {name: self._fields[name].cpu().numpy().copy() for name in sorted(self._written)}
        return {
            "state": self._state_rows(),
            "expanded": expanded,
            "num_diverged_total": self.num_diverged_total,
        }

    def _load_state(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict` of a backend (Warp or CPU) of the same scene and size."""
        rows = np.asarray(state["state"])
        size = mujoco.mj_stateSize(self.model, _STATE)
        if rows.shape != (self.num_envs, size):
            raise ValueError(
                f"state of shape {rows.shape} does not fit this backend's {(self.num_envs, size)}"
            )
        for name, values in state["expanded"].items():
            field = self.model_field(name)
            field[...] = torch.from_numpy(np.asarray(values)).reshape(field.shape).to(field)
        self.commit_model()
        with self._on_device():
            mjw.set_state(self._m, self._d, wp.array(rows.astype(np.float32)), _STATE)
        self.num_diverged_total = int(state["num_diverged_total"])
        self._run("stages", self._stages)
        self._pull()

    # -- one env as plain MuJoCo objects ----------------------------------------------------
    def env_data(self, env: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Env `env`'s whole MjData: its state (float32 values) with C MuJoCo's `mj_forward`
        on `env_model(env)`."""
        env = int(self._ids([env])[0])
        model = self.env_model(env)
        data = mujoco.MjData(model) if data is None else data
        mujoco.mj_setState(model, data, self._state_rows()[env], _STATE)
        mujoco.mj_forward(model, data)
        return data
