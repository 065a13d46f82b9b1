"""The import structure (`benchmarks/structure.py`): its cycle finder against packages with known
circles, and the package's own graph: no import cycle, and the grid scheduler imports nothing of
the analysis of its results."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def structure():
    spec = importlib.util.spec_from_file_location("structure", ROOT / "benchmarks" / "structure.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["structure"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["structure"]


def _package(root: Path, files: dict[str, str]) -> Path:
    for name, text in {"__init__.py": "", **files}.items():
        path = root / "pkg" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_cycles_are_found_where_each_kind_of_import_closes_them(structure, tmp_path):
    pkg = _package(
        tmp_path,
        {
            "a.py": "from pkg import b\n",  # a -> b -> a at module level
            "b.py": "import pkg.a\n",
            "c.py": "def f():\n    from . import d\n",  # c -> d -> c through a function
            "d.py": "from pkg.c import f\n",
            "e.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.f import x\n",
            "f.py": "from pkg import e\nx = 1\n",  # e -> f -> e for a type checker only
            "sub/__init__.py": "from .g import y\n",  # a package and its module: no cycle
            "sub/g.py": "y = 2\n",
        },
    )
    edges = structure.import_graph(pkg)
    assert edges["module"]["pkg.sub"] == {"pkg.sub.g"}
    assert edges["function"]["pkg.c"] == {"pkg.d"}
    assert edges["type_checking"]["pkg.e"] == {"pkg.f"}
    module_level = structure.cycles(edges["module"])
    with_functions = structure.cycles(structure.union(edges["module"], edges["function"]))
    everything = structure.cycles(structure.union(*edges.values()))
    assert module_level == [["pkg.a", "pkg.b"]]
    assert with_functions == [["pkg.a", "pkg.b"], ["pkg.c", "pkg.d"]]
    assert everything == [["pkg.a", "pkg.b"], ["pkg.c", "pkg.d"], ["pkg.e", "pkg.f"]]
    circle = structure.shortest_circle(edges["module"], ["pkg.a", "pkg.b"])
    assert circle == ["pkg.a", "pkg.b", "pkg.a"]


def test_the_package_has_no_import_cycle_and_the_scheduler_knows_nothing_of_the_analysis(
    structure,
):
    edges = structure.import_graph(ROOT / "src" / "oscar")
    runtime = structure.union(edges["module"], edges["function"])
    assert structure.cycles(runtime) == []
    scheduler = {m: t for m, t in runtime.items() if m.startswith("oscar.experiments.scheduler")}
    assert len(scheduler) > 5
    for module, targets in scheduler.items():
        assert not [t for t in targets if t.startswith("oscar.experiments.analysis")], module
