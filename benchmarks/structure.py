"""Structure facts of a source tree: import cycles, long files, `# fmt: skip` lines.

1. Import cycles in the package (`src/oscar` by default), from its own imports read with `ast`
   (nothing is imported): an edge A -> B for every `import B`, `from B import x` and `from
   B.x import y` in module A that names a module of the package (`from P import name` is an
   edge to P.name where that is a module, else to P), relative imports resolved. Two graphs:
   the module-level imports alone (what runs when a module is imported), and those with the
   imports inside functions added (deferred imports that close a circle at call time);
   imports under `if TYPE_CHECKING:` are in neither (they never run). A cycle is a strongly
   connected component of more than one module (or a module that imports itself); each is
   printed with its members and one shortest circle through them. A third count adds the
   `if TYPE_CHECKING:` imports (circles for a type checker only).
2. Files of the package over `--max-lines` lines (600).
3. Lines that end in a `# fmt: skip` comment under src/, tests/ and benchmarks/ of the
   repository (the formatter leaves those statements as written).

    python benchmarks/structure.py [--root REPO] [--package src/oscar] [--max-lines 600]

It ends with `key = value` headlines: `import_cycles` (module-level and deferred imports
together), `import_cycles_module_level`, `import_cycles_type_checking_included`,
`files_over_600_lines`, `longest_file_lines`,
`fmt_skip_lines`.
"""

from __future__ import annotations

import argparse
import ast
from collections import deque
from collections.abc import Iterable
from pathlib import Path

FMT_SKIP = "# fmt: skip"
FMT_SKIP_ROOTS = ("src", "tests", "benchmarks")


def module_name(path: Path, package_dir: Path) -> str:
    """The dotted module name of a file of the package (`oscar.sim.backend`; a package's
    `__init__.py` is the package)."""
    parts = [package_dir.name, *path.relative_to(package_dir).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(tree: ast.Module) -> Iterable[tuple[ast.Import | ast.ImportFrom, str]]:
    """Every import statement of a module with where it stands: "module" (runs when the module
    is imported), "function" (inside a function: runs when it is called) or "type_checking"
    (under `if TYPE_CHECKING:`, never run; inside a function counts as "function")."""

    def walk(node: ast.AST, where: str) -> Iterable[tuple[ast.Import | ast.ImportFrom, str]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                yield child, where
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for inner in child.body:
                    yield from walk(
                        ast.Module(body=[inner], type_ignores=[]),
                        "function" if where == "function" else "type_checking",
                    )
                for inner in child.orelse:
                    yield from walk(ast.Module(body=[inner], type_ignores=[]), where)
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
                yield from walk(child, "function")
            else:
                yield from walk(child, where)

    yield from walk(tree, "module")


def import_targets(
    node: ast.Import | ast.ImportFrom, module: str, is_package: bool, modules: set[str]
) -> set[str]:
    """The package's modules an import statement of `module` names."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
        return {_known(n, modules) for n in names} - {None}  # type: ignore[operator]
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    out = set()
    for alias in node.names:
        sub = f"{source}.{alias.name}"
        target = sub if sub in modules else _known(source, modules)
        if target is not None:
            out.add(target)
    return out


def _known(name: str, modules: set[str]) -> str | None:
    """`name` or its longest prefix that is a module of the package (None: outside it)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in modules:
            return candidate
    return None


def import_graph(package_dir: Path) -> dict[str, dict[str, set[str]]]:
    """Where -> module -> the package's modules it imports there ("module", "function",
    "type_checking", as `imports` says)."""
    files = {module_name(p, package_dir): p for p in sorted(package_dir.rglob("*.py"))}
    modules = set(files)
    graph: dict[str, dict[str, set[str]]] = {
        where: {m: set() for m in modules} for where in ("module", "function", "type_checking")
    }
    for mod, path in files.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node, where in imports(tree):
            graph[where][mod] |= import_targets(node, mod, path.name == "__init__.py", modules)
    return graph


def union(*graphs: dict[str, set[str]]) -> dict[str, set[str]]:
    return {m: set().union(*(g[m] for g in graphs)) for m in graphs[0]}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with a cycle (Tarjan), each sorted, largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out, key=lambda c: (-len(c), c))


def shortest_circle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest circle through the component's first module (breadth first)."""
    start, members = component[0], set(component)
    parent: dict[str, str | None] = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph.get(v, ())):
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(parent[path[-1]])  # type: ignore[arg-type]
                return [*reversed(path), start]
            if w in members and w not in parent:
                parent[w] = v
                queue.append(w)
    return component


def line_counts(package_dir: Path) -> dict[Path, int]:
    return {p: len(p.read_text().splitlines()) for p in sorted(package_dir.rglob("*.py"))}


def fmt_skip_lines(root: Path) -> dict[str, int]:
    """Lines ending in `# fmt: skip` per top folder (src, tests, benchmarks)."""
    return {
        name: sum(
            sum(line.rstrip().endswith(FMT_SKIP) for line in p.read_text().splitlines())
            for p in (root / name).rglob("*.py")
        )
        for name in FMT_SKIP_ROOTS
        if (root / name).is_dir()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--package", default="src/oscar")
    parser.add_argument("--max-lines", type=int, default=600)
    args = parser.parse_args()
    root = args.root.resolve()
    package_dir = root / args.package
    if not (package_dir / "__init__.py").is_file():
        parser.error(f"{package_dir} is not a package (no __init__.py)")

    edges = import_graph(package_dir)
    graphs = {
        "module level": edges["module"],
        "module level and in functions": union(edges["module"], edges["function"]),
        "all, `if TYPE_CHECKING:` included": union(*edges.values()),
    }
    print(
        f"import graph of {package_dir.relative_to(root)}: {len(edges['module'])} modules; "
        + ", ".join(f"{sum(map(len, g.values()))} {w} edges" for w, g in edges.items())
    )
    found = {what: cycles(graph) for what, graph in graphs.items()}
    for what, comps in found.items():
        graph = graphs[what]
        print(f"\nimport cycles, {what}: {len(comps)}")
        for comp in comps:
            print(f"  {len(comp)} modules: {', '.join(comp)}")
            print(f"    e.g. {' -> '.join(shortest_circle(graph, comp))}")

    counts = line_counts(package_dir)
    long = {p: n for p, n in counts.items() if n > args.max_lines}
    print(f"\nfiles over {args.max_lines} lines: {len(long)}")
    print("| file | lines |\n|---|---|")
    for p, n in sorted(counts.items(), key=lambda kv: -kv[1])[: max(len(long), 5)]:
        mark = "" if n > args.max_lines else " (under)"
        print(f"| {p.relative_to(root)} | {n}{mark} |")

    skips = fmt_skip_lines(root)
    print("\n`# fmt: skip` lines: " + ", ".join(f"{k} {v}" for k, v in skips.items()))

    print(f"\nimport_cycles = {len(found['module level and in functions'])}")
    print(f"import_cycles_module_level = {len(found['module level'])}")
    print(
        f"import_cycles_type_checking_included = {len(found['all, `if TYPE_CHECKING:` included'])}"
    )
    print(f"files_over_{args.max_lines}_lines = {len(long)}")
    print(f"longest_file_lines = {max(counts.values())}")
    print(f"fmt_skip_lines = {sum(skips.values())}")


if __name__ == "__main__":
    main()
