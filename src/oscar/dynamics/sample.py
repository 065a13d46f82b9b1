"""The dynamics sample: what the env records each policy step and the learner trains on.

One sample per env and policy step, batch-first, for n joints and a history window of T steps:

    q        (B, n)      rad      joint positions at the end of the step, or the mean of its
                                  start and end (the env's `EnvConfig.sample_state`)
    qd       (B, n)      rad/s    joint velocities, at the same point of the step as q
    qdd      (B, n)      rad/s^2  the step's joint-acceleration estimate (the training target)
    tau      (B, n)      N m      the torque applied, held over the step
    valid    (B,)        bool     False where the sample is garbage (a diverged step, the first
                                  observation after construction)
    history  (B, T, 4n)           the window [cos q, sin q, qd, tau / tau_max] of steps t-T ..
                                  t-1, the one the step's model saw (`oscar.dynamics.extrinsics`)
    joint_limit        (B,) bool  an arm joint's limit acted in some substep of the step
    arm_world_contact  (B,) bool  an arm body touched the static world (stand, table, floor) in
                                  some substep of the step

The last two say why a valid sample may still not be one the rigid-body model explains: there
the applied torque is not H qdd + c + g, the limit's or the contact's force is missing from it
(`oscar.sim.backend` says which bodies count; the task's own contacts, such as the ball in the
pitcher, set neither). `clean` is the samples with none of the three reasons; the learner
trains on those (`oscar.dynamics.learner.LearnerConfig.mask_constrained`).

The env hands samples to PPO's rollout storage as the flat `dynamics` observation group, one
row per sample, the fields concatenated in the order above (bool as 0/1):

    [q | qd | qdd | tau | valid | history flattened time-major | joint_limit |
     arm_world_contact]                                            width 4n + 1 + 4n T + 2

(31 + 28 T for the Panda). `DynamicsSample.to_flat` writes that row and `from_flat` reads it
back (as views); `FLAT_LAYOUT` is the one place the order and the widths are written down. A
new field is a dataclass field and a line of `FLAT_LAYOUT` (appended, so that the offsets of
the others stay). Rows of an earlier layout, such as a checkpoint of an older run holds (width
4n + 1 + 4n T, before the last two fields), become rows of this one with `pad_flat`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

FLAT_LAYOUT: dict[str, Callable[[int, int], tuple[int, ...]]] = {
    "q": lambda n, T: (n,),
    "qd": lambda n, T: (n,),
    "qdd": lambda n, T: (n,),
    "tau": lambda n, T: (n,),
    "valid": lambda n, T: (),
    "history": lambda n, T: (T, 4 * n),
    "joint_limit": lambda n, T: (),
    "arm_world_contact": lambda n, T: (),
}
"""Field name -> per-sample shape for n joints and history length T, in flat order."""

BOOL_FIELDS = ("valid", "joint_limit", "arm_world_contact")
"""Fields stored as 0/1 in the flat row and read back as `x > 0.5`."""

FLAT_LAYOUT_SINCE = 6
"""Fields of the earliest layout `DynamicsSample.pad_flat` reads (q .. history)."""


@dataclass
class DynamicsSample:
    """A batch of dynamics samples (see the module docstring for the fields and the layout)."""

    q: torch.Tensor
    """(B, n) rad, at the end of the step or its midpoint (`EnvConfig.sample_state`)."""
    qd: torch.Tensor
    """(B, n) rad/s, at the same point of the step as `q`."""
    qdd: torch.Tensor
    """(B, n) rad/s^2, the step's acceleration estimate."""
    tau: torch.Tensor
    """(B, n) N m, the applied torque."""
    valid: torch.Tensor
    """(B,) bool, False for samples that are no data (a diverged step, the placeholder before
    the first step)."""
    history: torch.Tensor
    """(B, T, 4n), the history window before the step."""
    joint_limit: torch.Tensor | None = None
    """(B,) bool, an arm joint's limit acted during the step (all False if None)."""
    arm_world_contact: torch.Tensor | None = None
    """(B,) bool, an arm body touched the static world during the step (all False if None)."""

    def __post_init__(self) -> None:
        for name in ("joint_limit", "arm_world_contact"):
            if getattr(self, name) is None:
                setattr(self, name, torch.zeros_like(self.valid, dtype=torch.bool))

    @property
    def clean(self) -> torch.Tensor:
        """(B,) bool: valid samples of steps without a joint limit or an arm-world contact,
        those whose motion the rigid-body model explains."""
        return self.valid & ~self.joint_limit & ~self.arm_world_contact

    # -- layout ---------------------------------------------------------------------------
    @staticmethod
    def width(history_length: int, num_joints: int, fields: int | None = None) -> int:
        """Columns of the flat row: 4n + 1 + 4n T + 2 (31 + 28 T for the Panda's 7 joints); of
        the layout's first `fields` fields only, if given (an earlier layout's width)."""
        shapes = list(FLAT_LAYOUT.values())[:fields]
        return sum(math.prod(shape(num_joints, history_length)) for shape in shapes)

    @classmethod
    def pad_flat(cls, flat: torch.Tensor, history_length: int, num_joints: int) -> torch.Tensor:
        """Flat rows (B, w) of this or an earlier layout (its fields a prefix of
        `FLAT_LAYOUT`'s, as in an older run's checkpoint) as rows of the current one: the
        fields appended since are zeros (False). Rows of the current width are returned
        unchanged.

        Raises:
          ValueError: w is the width of no layout (the message lists the valid widths).
        """
        widths = [cls.width(history_length, num_joints, k) for k in range(1, len(FLAT_LAYOUT) + 1)]
        if flat.ndim != 2 or flat.shape[-1] not in widths[FLAT_LAYOUT_SINCE - 1 :]:
            raise ValueError(
                f"flat dynamics samples of {num_joints} joints and history_length "
                f"{history_length} have {widths[-1]} columns (or {widths[FLAT_LAYOUT_SINCE - 1 : -1]}"
                f" in an earlier layout), got shape {tuple(flat.shape)}"
            )
        missing = widths[-1] - flat.shape[-1]
        if not missing:
            return flat
        return torch.cat((flat, flat.new_zeros(flat.shape[0], missing)), dim=-1)

    @property
    def num_joints(self) -> int:
        return self.q.shape[-1]

    @property
    def history_length(self) -> int:
        return self.history.shape[1]

    def to_flat(self) -> torch.Tensor:
        """(B, width) the flat rows, in the dtype of q (a new tensor)."""
        n, T, B = self.num_joints, self.history_length, self.q.shape[0]
        columns = []
        for name, shape in FLAT_LAYOUT.items():
            value = getattr(self, name)
            expected = (B, *shape(n, T))
            if tuple(value.shape) != expected:
                raise ValueError(f"{name} must have shape {expected}, got {tuple(value.shape)}")
            columns.append(value.to(self.q.dtype).reshape(B, -1))
        return torch.cat(columns, dim=-1)

    @classmethod
    def from_flat(cls, flat: torch.Tensor, history_length: int, num_joints: int) -> DynamicsSample:
        """The samples of flat rows (B, width); every float field is a view of `flat`."""
        width = cls.width(history_length, num_joints)
        if flat.ndim != 2 or flat.shape[-1] != width:
            earlier = [
                cls.width(history_length, num_joints, k)
                for k in range(FLAT_LAYOUT_SINCE, len(FLAT_LAYOUT))
            ]
            hint = (
                " (rows of an earlier layout: read them with pad_flat)"
                if (flat.ndim == 2 and flat.shape[-1] in earlier)
                else ""
            )
            raise ValueError(
                f"flat dynamics samples must have shape (B, {width}) for history_length "
                f"{history_length} and {num_joints} joints, got {tuple(flat.shape)}{hint}"
            )
        fields, start = {}, 0
        for name, shape in FLAT_LAYOUT.items():
            size = shape(num_joints, history_length)
            stop = start + math.prod(size)
            value = flat[:, start:stop].reshape(flat.shape[0], *size)
            fields[name] = value > 0.5 if name in BOOL_FIELDS else value
            start = stop
        return cls(**fields)

    @classmethod
    def zeros(
        cls,
        batch: int,
        history_length: int,
        num_joints: int,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> DynamicsSample:
        """`batch` all-zero samples (valid False)."""
        fields = {}
        for name, shape in FLAT_LAYOUT.items():
            size = (batch, *shape(num_joints, history_length))
            kind = torch.bool if name in BOOL_FIELDS else dtype
            fields[name] = torch.zeros(size, dtype=kind, device=device)
        return cls(**fields)

    # -- a dataset of samples -------------------------------------------------------------
    def __len__(self) -> int:
        return self.q.shape[0]

    def __getitem__(self, index: torch.Tensor | slice | int) -> DynamicsSample:
        """The samples at `index` (a batch again; an int keeps a batch of one)."""
        if isinstance(index, int):
            index = slice(index, index + 1)
        return DynamicsSample(**{f.name: getattr(self, f.name)[index] for f in _FIELDS})


_FIELDS = dataclasses.fields(DynamicsSample)
if [f.name for f in _FIELDS] != list(FLAT_LAYOUT):
    raise TypeError("FLAT_LAYOUT must list every DynamicsSample field, in the dataclass's order")


__all__ = ["BOOL_FIELDS", "FLAT_LAYOUT", "DynamicsSample"]
