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

Per-env model parameters: MuJoCo Warp reads every batched model field as `field[world %
field.shape[0]]`, so a field shared by all envs has a leading size of 1. The first per-env use of
a field (`model_field` or a setter) replaces it with an (N, ...) copy; if mj_setConst reads the
field, the fields it derives are given per-env copies too, so that `commit_model` (MuJoCo Warp's
`set_const`, which runs on all envs; the constants of envs outside the commit are put back) has
somewhere to write each env's constants. The CPU backend runs mj_setConst in float64, MuJoCo
Warp in float32. `commit_model` then recomputes the stages, so the views follow the new model.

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

import copy
import dataclasses
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import mujoco
import numpy as np
import torch

try:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no banner and module-load lines, warnings kept
    import mujoco_warp as mjw
except ImportError as err:  # the optional extra
    raise ImportError(
        "the warp backend needs MuJoCo Warp: pip install 'oscar-mujoco[gpu]'"
    ) from err

from oscar.sim.scene import is_setconst_input
from oscar.sim.views import MujocoViews

_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)  # the CPU batch's state rows, the same layout

# the batched fields MuJoCo Warp's set_const writes
_SETCONST_OUTPUTS = (
    "body_subtreemass", "body_invweight0", "dof_invweight0", "tendon_invweight0",
    "actuator_acc0", "tendon_length0", "eq_data", "geom_aabb", "geom_rbound", "geom_size",
    "cam_pos0", "cam_poscom0", "cam_mat0", "light_pos0", "light_poscom0", "light_dir0",
)  # fmt: skip
# MjModel fields of C MuJoCo's own midphase that MuJoCo Warp has no use for: per-env values are
# kept beside the model (float64, on the device) for `env_model`, so that tasks written for the
# CPU backend run unchanged
_HOST_ONLY_FIELDS = frozenset({"bvh_aabb"})
# the MuJoCo Warp Data arrays the views read (and ctrl, written by `step`)
_DATA_VIEWS = ("qpos", "qvel", "ctrl", "mocap_pos", "time", "site_xpos", "xpos", "xquat",
               "xanchor", "xaxis", "subtree_com", "M", "qfrc_bias", "actuator_force",
               "sensordata")  # fmt: skip


def _batched_specs(cls: type) -> dict[str, Any]:
    """Name -> array spec of the fields of a MuJoCo Warp dataclass with a per-world leading
    dimension ("*")."""
    return {
        f.name: f.type
        for f in dataclasses.fields(cls)
        if getattr(f.type, "shape", ())[:1] == ("*",)
    }


_MODEL_BATCHED = _batched_specs(mjw.Model)
_OPTION_BATCHED = _batched_specs(mjw.Option)


@wp.kernel
def _gather_columns(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    out: wp.array2d(dtype=wp.float32),
):
    """out[w, i] = src[w, index[i]]."""
    world, i = wp.tid()
    out[world, i] = src[world, index[i]]


@wp.kernel
def _scatter_columns(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    out: wp.array2d(dtype=wp.float32),
):
    """out[w, index[i]] = src[w, i]."""
    world, i = wp.tid()
    out[world, index[i]] = src[world, i]


@wp.kernel
def _flag_nonzero(
    src: wp.array2d(dtype=wp.float32),
    index: wp.array(dtype=wp.int32),
    flags: wp.array(dtype=wp.bool),
):
    """flags[w] = True where src[w, index[i]] != 0 for some i."""
    world, i = wp.tid()
    if src[world, index[i]] != 0.0:
        flags[world] = True


@wp.kernel
def _clear_flags(first: wp.array(dtype=wp.bool), second: wp.array(dtype=wp.bool)):
    world = wp.tid()
    first[world] = False
    second[world] = False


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


def _warp_device(device: str | torch.device | None) -> wp.context.Device:
    """The Warp device of a torch-style device name; None picks CUDA where there is one."""
    if device is None:
        return wp.get_preferred_device()
    name = str(device)
    if name == "cuda":
        name = "cuda:0"
    try:
        return wp.get_device(name)
    except Exception as err:  # Warp raises a bare RuntimeError/ValueError for unknown devices
        devices = [str(d) for d in wp.get_devices()]
        raise ValueError(f"no Warp device {name!r}; devices: {devices}") from err


class MujocoWarpBackend(MujocoViews):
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
        super().__init__(spec, num_envs, ee_site, contact_bodies, payload_bodies, home_qpos,
                         max_joint_speed)  # fmt: skip
        m = self.model
        self._wp_device = _warp_device(device)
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
            acc_index = np.concatenate(
                [np.arange(m.sensor_adr[s], m.sensor_adr[s] + m.sensor_dim[s])
                 for s in np.flatnonzero(needs_acc)] or [np.zeros(0, np.int64)]
            ).astype(np.int32)  # fmt: skip
            self._acc_index = wp.array(acc_index, dtype=wp.int32)
            self._acc_saved = wp.zeros((num_envs, acc_index.size), dtype=wp.float32)
            # the validity sensors' sensordata columns, and the flags they set
            self._flag_columns = {
                key: wp.array(self._sensor_columns(names), dtype=wp.int32)
                for key, names in (("limit", self._validity.limits),
                                   ("contact", self._validity.contacts))
            }  # fmt: skip
            self._flags = {key: wp.zeros(num_envs, dtype=wp.bool) for key in self._flag_columns}
        self._flag_views = {key: wp.to_torch(flags) for key, flags in self._flags.items()}
        self._stream_cache: dict[int, Any] = {}
        self._graphs: dict[Any, Any] = {}

        # Warp's arrays as float32 torch views, and their float64 copies (the interface's views)
        d = self._d
        self._w = {name: wp.to_torch(getattr(d, name)) for name in _DATA_VIEWS
                   if getattr(d, name).size}  # fmt: skip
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
    def _sensor_columns(self, names: Sequence[str]) -> np.ndarray:
        """The sensordata columns of the named sensors, int32."""
        m = self.model
        ids = [m.sensor(name).id for name in names]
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
            wp.launch(_gather_columns, dim=(self.num_envs, n),
                      inputs=[self._d.sensordata, self._acc_index], outputs=[self._acc_saved])  # fmt: skip
        mjw.step1(self._m, self._d)
        if n:
            wp.launch(_scatter_columns, dim=(self.num_envs, n),
                      inputs=[self._acc_saved, self._acc_index], outputs=[self._d.sensordata])  # fmt: skip

    def _substeps(self, substeps: int) -> None:
        """`substeps` physics steps from the current stages, ending with the stages at the new
        state; the validity flags of every substep's sensors."""
        wp.launch(
            _clear_flags, dim=self.num_envs, inputs=[self._flags["limit"], self._flags["contact"]]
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
                wp.launch(_flag_nonzero, dim=(self.num_envs, columns.shape[0]),
                          inputs=[self._d.sensordata, columns], outputs=[self._flags[key]])  # fmt: skip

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

    # -- per-env model parameters (domain randomization) ------------------------------------
    def _model_array(self, name: str) -> tuple[Any, Any, str]:
        """(owner, Warp array, attribute) of a batched model field named as in MjModel."""
        if name.startswith("opt."):
            owner, attr, specs = self._m.opt, name[4:], _OPTION_BATCHED
        else:
            owner, attr, specs = self._m, name, _MODEL_BATCHED
        if attr not in specs or getattr(owner, attr, None) is None:
            raise ValueError(
                f"{name!r} is not a per-env model field of MuJoCo Warp; its batched fields: "
                f"{sorted(_MODEL_BATCHED)} and opt.{sorted(_OPTION_BATCHED)}"
            )
        return owner, getattr(owner, attr), attr

    def _mj_shape(self, name: str) -> tuple[int, ...]:
        """Shape of one env's values of a field in MjModel's layout."""
        if name.startswith("opt."):
            return tuple(np.shape(getattr(self.model.opt, name[4:])))
        return tuple(getattr(self.model, name).shape)

    def _model_array_view(self, name: str) -> torch.Tensor:
        """(1 or N, ...) zero-copy float32 torch view of a model field's Warp array, in MjModel's
        layout where the sizes agree (Warp's own otherwise)."""
        if name not in self._model_views:
            _, array, _ = self._model_array(name)
            view = wp.to_torch(array)
            shape = (view.shape[0], *self._mj_shape(name))
            if view.numel() == int(np.prod(shape)):
                view = view.reshape(shape)
            self._model_views[name] = view
        return self._model_views[name]

    def _expand(self, name: str) -> None:
        """Give a model field per-env storage in Warp (and, for an input of mj_setConst, the
        fields set_const derives), on first use."""
        self._model_array(name)  # a clear error for unknown fields, before any change
        if name in self._per_env:
            return
        fields = [name]
        if is_setconst_input(name):
            fields += [f for f in _SETCONST_OUTPUTS if f in _MODEL_BATCHED]
        for field in fields:
            if field in self._per_env:
                continue
            owner, array, attr = self._model_array(field)
            if array.shape[0] != self.num_envs:
                with wp.ScopedDevice(self._wp_device):
                    per_env = wp.empty((self.num_envs, *array.shape[1:]), dtype=array.dtype)
                shared = wp.to_torch(array)
                wp.to_torch(per_env).copy_(shared.expand(self.num_envs, *shared.shape[1:]))
                per_env._is_batched = True
                setattr(owner, attr, per_env)
                self._model_views.pop(field, None)
                self._graphs.clear()  # they hold the old array
            self._per_env.add(field)

    def _field_array(self, name: str) -> torch.Tensor:
        """(N, ...) live, writable float64 per-env values of a batched MjModel field, on
        `device`, in MjModel's per-env layout (e.g. geom_aabb (N, ngeom, 6)): a float64 mirror
        of MuJoCo Warp's float32 array (the field becomes per-env in Warp on first use), handed
        to Warp by `commit_model`, which the ordering rule requires before the next step. (The
        CPU backend's is MuJoCo's own array, zero-copy.) `bvh_aabb` (C MuJoCo's midphase, which
        MuJoCo Warp does not use) is kept only here, for `env_model`.

        Raises:
          ValueError: not a batched field of MuJoCo Warp's model (the message lists them).
        """
        if name not in self._fields:
            if name in _HOST_ONLY_FIELDS:
                nominal = torch.from_numpy(np.array(getattr(self.model, name), np.float64))
                values = nominal.to(self.device).expand(self.num_envs, *nominal.shape)
            else:
                self._expand(name)
                values = self._model_array_view(name)
            self._fields[name] = values.to(torch.float64, copy=True)
        return self._fields[name]

    def body_mass(self, name: str) -> torch.Tensor:
        """(N,) kg a named body's mass in each env (a copy: write through `set_body_mass`)."""
        bid = self._body_id(name)
        if "body_mass" in self._fields:
            return self._fields["body_mass"][:, bid].clone()
        masses = self._model_array_view("body_mass")[:, bid].double()
        return masses.expand(self.num_envs).clone()

    def _commit(self, ids: torch.Tensor | None, pending: tuple[str, ...]) -> None:
        """Hand the pending fields' values to MuJoCo Warp (float32, every env, as the CPU
        backend's writes are immediate), recompute the constants of envs `ids` (all if None)
        with set_const if a pending field is one of mj_setConst's inputs, then the stages, so
        that the views follow the new model. set_const runs on every env: the constants of the
        others are put back as they were."""
        pending = [name for name in pending if name not in _HOST_ONLY_FIELDS]
        for name in pending:
            self._model_array_view(name).copy_(self._fields[name])
        if not pending or (ids is not None and not ids.numel()):
            return
        if any(is_setconst_input(name) for name in pending):
            self._set_const(ids)
        for name in {*pending, *_SETCONST_OUTPUTS} & set(self._fields):  # what Warp holds now
            self._fields[name].copy_(self._model_array_view(name))
        self._run("stages", self._stages)
        self._pull()

    def _set_const(self, ids: torch.Tensor | None) -> None:
        """MuJoCo Warp's set_const, its results kept in envs `ids` only (all if None)."""
        others = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        if ids is not None:
            others[ids] = False
        kept = {}
        if ids is not None and bool(others.any()):
            for name in _SETCONST_OUTPUTS:
                if name in self._per_env:
                    kept[name] = self._model_array_view(name)[others].clone()
        self._push()
        with self._on_device():
            mjw.set_const(self._m, self._d)
        for name, values in kept.items():
            self._model_array_view(name)[others] = values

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
    def env_model(self, env: int, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
        """Env `env`'s model with its per-env parameters (for rendering or any mj_ function):
        the nominal model with every per-env field (and the constants set_const derived) of that
        env written in; into `model` if given (a model of this scene, e.g. an earlier result)."""
        env = int(self._ids([env])[0])
        model = copy.copy(self.model) if model is None else model
        for name in sorted(self._per_env | set(self._fields)):
            source = self._fields.get(name)
            if source is None:
                source = self._model_array_view(name)
            values = source[env].cpu().numpy()
            if name.startswith("opt."):
                target = np.asarray(getattr(model.opt, name[4:]))
                if target.shape:
                    getattr(model.opt, name[4:])[...] = values.reshape(target.shape)
                else:
                    setattr(model.opt, name[4:], values.item())
                continue
            target = getattr(model, name)
            if values.size == target.size:
                target[...] = values.reshape(target.shape)
        return model

    def env_data(self, env: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        """Env `env`'s whole MjData: its state (float32 values) with C MuJoCo's `mj_forward`
        on `env_model(env)`."""
        env = int(self._ids([env])[0])
        model = self.env_model(env)
        data = mujoco.MjData(model) if data is None else data
        mujoco.mj_setState(model, data, self._state_rows()[env], _STATE)
        mujoco.mj_forward(model, data)
        return data
