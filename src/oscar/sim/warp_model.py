"""Per-env model parameters of the warp backend (`oscar.sim.mujoco_warp`): the mixin
`WarpModelFields`, which gives MuJoCo Warp's batched model fields per-env storage, hands out
their float64 values and commits them.

Per-env model parameters: MuJoCo Warp reads every batched model field as `field[world %
field.shape[0]]`, so a field shared by all envs has a leading size of 1. The first per-env use of
a field (`model_field` or a setter) replaces it with an (N, ...) copy; if mj_setConst reads the
field, the fields it derives are given per-env copies too, so that `commit_model` (MuJoCo Warp's
`set_const`, which runs on all envs; the constants of envs outside the commit are put back) has
somewhere to write each env's constants. The CPU backend runs mj_setConst in float64, MuJoCo
Warp in float32. `commit_model` then recomputes the stages, so the views follow the new model.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import mujoco
import numpy as np
import torch

from oscar.sim.scene import is_setconst_input
from oscar.sim.warp_runtime import mjw, wp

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


class WarpModelFields:
    """The per-env model fields of `MujocoWarpBackend` (a mixin: the backend's `_m`, `_d`,
    `model`, `num_envs`, device, graphs and stage recomputation are its own)."""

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


__all__ = ["WarpModelFields"]
