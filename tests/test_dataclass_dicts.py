"""`from_dict`: dataclasses from JSON dicts, the inverse of `dataclasses.asdict` through JSON,
with unknown and missing fields named."""

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, field

import pytest

from oscar.dataclass_dicts import from_dict


@dataclass(frozen=True)
class Inner:
    n: int
    names: tuple[str, ...] = ("a",)


@dataclass(frozen=True)
class Outer:
    inner: Inner
    maybe: Inner | None = None
    by_name: Mapping[str, Inner] = field(default_factory=dict)
    dims: tuple[int, ...] = (1, 2)
    raw: list[int] = field(default_factory=list)
    label: str = "x"


def test_the_json_of_a_dataclass_gives_it_back():
    value = Outer(Inner(1, ("p", "q")), Inner(2), {"k": Inner(3)}, (4, 5), [6], "y")
    data = json.loads(json.dumps(dataclasses.asdict(value)))
    back = from_dict(Outer, data)
    assert back == value
    assert isinstance(back.dims, tuple) and isinstance(back.inner.names, tuple)
    assert isinstance(back.raw, list)  # a list field stays a list
    assert from_dict(Outer, {"inner": {"n": 1}}) == Outer(Inner(1))  # defaults, None kept


class Bad(ValueError):
    pass


@pytest.mark.parametrize(
    "data, message",
    [
        ({"inner": {"n": 1}, "lable": "x"}, r"unknown field outer\.lable; valid: \['inner', "),
        ({"inner": {"n": 1, "m": 2}}, r"unknown field outer\.inner\.m; valid: \['n', 'names'\]"),
        ({"inner": {"n": 1}, "by_name": {"k": {}}}, r"outer\.by_name\.k is missing .*\['n'\]"),
        ({"inner": {"n": 1}, "by_name": [1]}, r"outer\.by_name must map names to objects of"),
        ({}, r"outer is missing the fields \['inner'\]"),
        ([], r"outer must be an object of \['inner', "),
    ],
)
def test_unknown_and_missing_fields_are_named_with_the_valid_ones(data, message):
    with pytest.raises(Bad, match=message):
        from_dict(Outer, data, "outer", Bad)
