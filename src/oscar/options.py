"""Command-line options generated from config dataclasses (for `oscar.cli`, with tyro).

An `Option` names the config field it sets (dotted from the root config: "num_envs",
"ppo.save_interval", "dynamics.max_samples"); `config_options(TrainConfig, "TrainArgs", {...})`
makes a dataclass with one field per option, of the config field's type or None and None by
default (not given), its help the config field's docstring. A `flag` option is a `--x/--no-x`
pair at the config class's default instead, given where it differs from that default.
`optional_options(PPOConfig, ...)` is the same for every field of a nested config: nested in a
command's arguments as `ppo`, tyro spells its fields `--ppo.learning-rate` and so on. The
configs stay the one schema: a field added to one is an option without an edit here.

`given(args)` lists the options a parsed command line gave, with their spelling and the value
each gives its config field; `changes` and `apply` put them onto a config; `spellings(cls)`
names the option of each field, for error messages.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any

import tyro

OPTION = "oscar.option"
"""The metadata key of a generated field: its `Option`."""


@dataclass(frozen=True)
class Option:
    """How a command line sets one config field."""

    path: str
    """The field, dotted from the root config ("dynamics.max_samples")."""
    hint: str = ""
    """What applies where the option is not given, in place of tyro's "(default: None)"."""
    flag: bool = False
    """A `--x/--no-x` pair at the config class's default (given where it differs from it)."""
    note: str = ""
    """The option's own spelling of a value, added to the help ("0: all")."""
    to_config: Callable[[Any], Any] | None = None
    """The config field's value of a given option's value (None: the same)."""


@dataclass(frozen=True)
class Given:
    """An option a command line gave."""

    spelling: str
    """How it reads on the command line ("--ppo.gamma 0.9", "--no-extrinsics")."""
    option: Option
    """The option."""
    value: Any
    """The value of its config field."""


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


def resolve(root: type, path: str) -> tuple[type, str]:
    """The dataclass that holds the field `path` (dotted from `root`), and the field's name."""
    *parents, name = path.split(".")
    cls = root
    for parent in parents:
        cls = typing.get_type_hints(cls)[parent]
    if name not in {f.name for f in dataclasses.fields(cls)}:
        raise KeyError(f"{path!r} is not a field of {root.__name__}")
    return cls, name


def config_options(
    root: type,
    name: str,
    options: Mapping[str, Option],
    bases: tuple[type, ...] = (),
    doc: str = "",
) -> type:
    """A dataclass named `name` (with `bases`) with one field per option, by the option's
    attribute name: of its config field's type or None, None by default, helped by the config
    field's docstring (a `flag` a bool at the config class's default)."""
    fields = []
    for attr, option in options.items():
        cls, field = resolve(root, option.path)
        help_text = " ".join(field_docstrings(cls).get(field, "").split())  # one paragraph
        if option.note:
            help_text += f" On the command line: {option.note}."
        if option.flag:
            default = next(f.default for f in dataclasses.fields(cls) if f.name == field)
            kind: Any = Annotated[bool, tyro.conf.arg(help=help_text)]
        else:
            default = None
            kind = Annotated[
                typing.get_type_hints(cls)[field] | None,
                tyro.conf.arg(help=help_text, help_behavior_hint=option.hint or None),
            ]
        metadata = {OPTION: option}
        fields.append((attr, kind, dataclasses.field(default=default, metadata=metadata)))
    namespace = {"__doc__": doc or f"Options of `{root.__name__}` (None: not given)."}
    return dataclasses.make_dataclass(name, fields, bases=bases, namespace=namespace)


def optional_options(
    root: type, name: str, section: str, exclude: Iterable[str] = (), hint: str = ""
) -> type:
    """`config_options` of every field of the nested config `section` of `root` ("ppo") but
    `exclude`; `hint` replaces tyro's "(default: None)"."""
    cls = typing.get_type_hints(root)[section]
    skip = set(exclude)
    options = {
        f.name: Option(f"{section}.{f.name}", hint=hint)
        for f in dataclasses.fields(cls)
        if f.name not in skip
    }
    doc = f"The fields of `{cls.__name__}` a command line gives (None: not given)."
    return config_options(root, name, options, doc=doc)


def given(args: Any, prefix: str = "--") -> list[Given]:
    """The options of a parsed `config_options` dataclass (and those nested in it) that the
    command line gave: those not None, and the flags off their default."""
    out = []
    for f in dataclasses.fields(args):
        value = getattr(args, f.name)
        spelled = prefix + f.name.replace("_", "-")
        option = f.metadata.get(OPTION)
        if option is None:
            if dataclasses.is_dataclass(value):
                out += given(value, spelled + ".")
            continue
        if option.flag:
            if value != f.default:
                no = "" if value else "no-"
                out.append(Given(f"{prefix}{no}{f.name.replace('_', '-')}", option, value))
        elif value is not None:
            shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
            converted = option.to_config(value) if option.to_config else value
            out.append(Given(f"{spelled} {shown}", option, converted))
    return out


def spellings(cls: type, prefix: str = "--") -> dict[str, str]:
    """The option of each config field (dotted) a `config_options` dataclass sets, as a command
    line spells it ("ppo.gamma" -> "--ppo.gamma"), with its note where it has one."""
    out = {}
    for f in dataclasses.fields(cls):
        spelled = prefix + f.name.replace("_", "-")
        option = f.metadata.get(OPTION)
        if option is None:
            if dataclasses.is_dataclass(f.default_factory):
                out.update(spellings(f.default_factory, spelled + "."))  # type: ignore[arg-type]
            continue
        out[option.path] = spelled + (f", {option.note}" if option.note else "")
    return out


def changes(options: Iterable[Given]) -> dict[str, Any]:
    """The config fields (dotted) the given options set, and their values."""
    return {g.option.path: g.value for g in options}


def apply(cfg: Any, values: Mapping[str, Any]) -> Any:
    """`cfg` with the dotted fields' `values` (nested configs replaced, not mutated)."""
    for path, value in values.items():
        cfg = _replace(cfg, path.split("."), value)
    return cfg


def _replace(cfg: Any, names: list[str], value: Any) -> Any:
    head, *rest = names
    if rest:
        value = _replace(getattr(cfg, head), rest, value)
    return dataclasses.replace(cfg, **{head: value})


__all__ = [
    "OPTION",
    "Given",
    "Option",
    "apply",
    "changes",
    "config_options",
    "field_docstrings",
    "given",
    "optional_options",
    "resolve",
    "spellings",
]
