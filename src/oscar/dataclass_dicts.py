"""Typed dataclasses from JSON dicts: the inverse of `dataclasses.asdict` through JSON, for the
configs and specs the project writes (a run's `config.json`, a grid's spec)."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(
    cls: type[T],
    data: Any,
    where: str | None = None,
    error: Callable[[str], Exception] = ValueError,
) -> T:
    """The dataclass `cls` with the fields of `data`.

    Every key must be a field of `cls` (an unknown key is an error naming the valid fields, not
    dropped); a field left out takes its default (an error where it has none); a list becomes a
    tuple where the field's type is a tuple; a dict becomes the dataclass the field's type names
    (also in `X | None`, and as the values of a `Mapping[str, X]`), recursively. The values are
    not otherwise checked: the caller validates the result.

    Args:
      cls: the dataclass.
      data: the dict (a JSON object).
      where: its name in the error messages ("spec", "TrainConfig"); nested fields are named
        `where.field`. Default: the class's name.
      error: the exception type of the errors, called with the message.
    """
    where = where or cls.__name__
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    names = [f.name for f in fields]
    if not isinstance(data, Mapping):
        raise error(f"{where} must be an object of {names}")
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise error(f"unknown field {where}.{unknown[0]}; valid: {names}")
    hints = typing.get_type_hints(cls)
    kwargs = {
        f.name: _value(hints[f.name], data[f.name], f"{where}.{f.name}", error)
        for f in fields
        if f.name in data
    }
    absent = [f.name for f in fields if f.name not in kwargs and _required(f)]
    if absent:
        raise error(f"{where} is missing the fields {absent}")
    return cls(**kwargs)


def _required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _value(hint: Any, value: Any, where: str, error: Callable[[str], Exception]) -> Any:
    """`value` as the field's type `hint` takes it (see `from_dict`)."""
    if value is None:
        return None
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(options) == 1:
            return _value(options[0], value, where, error)
        return value
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return from_dict(hint, value, where, error)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if origin in (Mapping, dict) and typing.get_args(hint):
        inner = typing.get_args(hint)[1]
        if dataclasses.is_dataclass(inner):
            if not isinstance(value, Mapping):
                raise error(
                    f"{where} must map names to objects of "
                    f"{[f.name for f in dataclasses.fields(inner)]}"
                )
            return {k: _value(inner, v, f"{where}.{k}", error) for k, v in value.items()}
    return value
