"""Command-line option groups generated from a config dataclass (for `oscar.cli`, with tyro).

`optional_options(PPOConfig, "PPOOptions")` is a dataclass with one field per config field, of
the field's type or None, None by default (not given), its help the config field's docstring:
nested in a command's arguments as `ppo`, tyro spells its fields `--ppo.learning-rate` and so
on. The config stays the one schema: a field added to it is an option without an edit here.
`given_values` returns the fields a command line gave.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import typing
from collections.abc import Iterable
from typing import Annotated, Any

import tyro


def field_docstrings(cls: type) -> dict[str, str]:
    """A dataclass's attribute docstrings (the string literal under each annotated field), by
    field name, read from its source."""
    body = ast.parse(inspect.cleandoc("\n" + inspect.getsource(cls))).body[0].body
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def optional_options(cls: type, name: str, exclude: Iterable[str] = (), hint: str = "") -> type:
    """A dataclass named `name` with every field of the dataclass `cls` but `exclude`, each of
    its type or None and None by default, helped by the field's docstring; `hint` replaces
    tyro's "(default: None)" (e.g. "(default: the recipe's)")."""
    hints = typing.get_type_hints(cls)
    docs = field_docstrings(cls)
    skip = set(exclude)
    fields = [
        (
            f.name,
            Annotated[
                hints[f.name] | None,
                tyro.conf.arg(help=docs.get(f.name, ""), help_behavior_hint=hint or None),
            ],
            dataclasses.field(default=None),
        )
        for f in dataclasses.fields(cls)
        if f.name not in skip
    ]
    doc = f"The fields of `{cls.__name__}` a command line gives (None: not given)."
    return dataclasses.make_dataclass(name, fields, namespace={"__doc__": doc})


def given_values(options: Any) -> dict[str, Any]:
    """The fields of an `optional_options` instance that were given (not None), by name."""
    return {
        f.name: getattr(options, f.name)
        for f in dataclasses.fields(options)
        if getattr(options, f.name) is not None
    }


__all__ = ["field_docstrings", "given_values", "optional_options"]
