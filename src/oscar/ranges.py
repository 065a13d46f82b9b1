"""The valid values of config fields, and the one check that enforces them.

A `Valid` says in words what a field may hold and tests a value; `integer`, `number`, `choice`
and `layers` build the common ones, and `from_type` derives the choices of a `Literal` (or
`Literal | None`) or `bool` field from its annotation. `check` raises the `UserError` every range error is: it names the
field, the command-line option that sets it where there is one, the value and the range
(`"ppo.gamma (--ppo.gamma) must be a number >= 0 and <= 1, got 1.5"`).

The tables live beside their configs (`oscar.rl.config.RANGES` for a training run); the command
line (`oscar.cli`) and `oscar.rl.runner.check_config` both check through them, the first on the
options a command line gives before any work, the second on every config a run starts from.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from oscar.errors import UserError


@dataclass(frozen=True)
class Valid:
    """What values one field may take."""

    description: str
    """The valid range in words, as an error gives it ("a number > 0 and <= 1")."""
    test: Callable[[Any], bool]
    """Whether a value is valid."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def integer(least: int, none: str = "", note: str = "") -> Valid:
    """An integer >= `least`; also None where `none` says what None means ("all")."""
    text = f"an integer >= {least}" + (f" ({note})" if note else "")
    if none:
        text += f" or None ({none})"
    return Valid(text, lambda v: (bool(none) and v is None) or (_is_int(v) and v >= least))


def number(low: float, high: float | None = None, low_open: bool = False) -> Valid:
    """A finite number above `low` (or at it unless `low_open`), at most `high` if given."""
    text = f"a number {'>' if low_open else '>='} {low:g}"
    text += "" if high is None else f" and <= {high:g}"
    return Valid(
        text,
        lambda v: (
            _is_number(v) and (v > low if low_open else v >= low) and (high is None or v <= high)
        ),
    )


def choice(choices: tuple[Any, ...]) -> Valid:
    """One of `choices`, of their type (1 is not True)."""
    types = {type(c) for c in choices}
    return Valid(f"one of {list(choices)}", lambda v: type(v) in types and v in choices)


def layers() -> Valid:
    """One or more layer widths, each an integer >= 1 (a tuple or list)."""
    return Valid(
        "one or more layer widths, each an integer >= 1",
        lambda v: (
            isinstance(v, tuple | list) and len(v) > 0 and all(_is_int(w) and w >= 1 for w in v)
        ),
    )


def from_type(hint: Any) -> Valid | None:
    """The choices of a `Literal[...]`, `Literal[...] | None` or `bool` annotation (None for any
    other type)."""
    if hint is bool:
        return choice((True, False))
    if typing.get_origin(hint) is Literal:
        return choice(typing.get_args(hint))
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:  # X | None
        (inner,) = (a for a in args if a is not type(None))
        if typing.get_origin(inner) is Literal:
            return choice((*typing.get_args(inner), None))
    return None


def check(field: str, value: Any, valid: Valid, option: str | None = None) -> None:
    """A UserError naming the field, its option (if any), the value and the range, unless
    `value` is valid."""
    if not valid.test(value):
        named = f"{field} ({option})" if option else field
        raise UserError(f"{named} must be {valid.description}, got {value!r}")


__all__ = ["Valid", "check", "choice", "from_type", "integer", "layers", "number"]
