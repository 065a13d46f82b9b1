"""Declared checkpoint state: the attributes of an object that its checkpoint holds, by name.

A class lists them in `checkpoint_state` (a class attribute, extended by subclasses);
`save_state` copies them into a dict keyed by attribute name and `load_state` sets them back.
The env (`TaskEnv.state_dict`) saves itself, its controller, its history buffer and its
acceleration estimator this way, each into its own dict.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict


def declared_state(obj: Any) -> tuple[str, ...]:
    """The attribute names `obj`'s class declares (`checkpoint_state`; a TypeError if none)."""
    names = getattr(type(obj), "checkpoint_state", None)
    if names is None:
        raise TypeError(f"{type(obj).__name__} declares no checkpoint_state")
    return names


def save_state(obj: Any) -> dict[str, Any]:
    """Copies of `obj`'s declared attributes, by name: tensors and TensorDicts cloned, dicts of
    tensors cloned entry by entry, ints and floats as they are. An attribute that is None or an
    empty dict (not yet drawn) is left out.

    Raises:
      TypeError: a declared attribute of another type.
    """
    out: dict[str, Any] = {}
    for name in declared_state(obj):
        value = getattr(obj, name)
        if value is None or (isinstance(value, dict) and not value):
            continue
        if isinstance(value, torch.Tensor | TensorDict):
            out[name] = value.clone()
        elif isinstance(value, dict) and all(isinstance(v, torch.Tensor) for v in value.values()):
            out[name] = {k: v.clone() for k, v in value.items()}
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[name] = value
        else:
            raise TypeError(
                f"{type(obj).__name__}.{name} is a {type(value).__name__}; checkpoint state is "
                "tensors, TensorDicts, dicts of tensors, ints and floats"
            )
    return out


def load_state(obj: Any, state: dict[str, Any], device: torch.device) -> None:
    """Set `obj`'s declared attributes that `state` holds (copies, tensors on `device`); the
    others keep their values (a checkpoint written before they were declared). Entries that
    are not declared are ignored."""
    for name in declared_state(obj):
        if name not in state:
            continue
        value = state[name]
        if isinstance(value, torch.Tensor | TensorDict):
            value = value.to(device).clone()
        elif isinstance(value, dict):
            value = {k: v.to(device).clone() for k, v in value.items()}
        setattr(obj, name, value)
