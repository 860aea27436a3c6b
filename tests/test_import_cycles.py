"""No import cycles in ``hilmd/``: the import graph read with ``ast`` from every file of the package,
imports inside functions included (an import deferred into a function hides a cycle, it does not
remove it).

Edges: ``import a.b`` -> ``a.b``; ``from a import n`` -> ``a.n`` where ``a.n`` is a module of the
package (a submodule is imported), else -> ``a``; relative imports resolved against the file's
package. Only modules of the package count. A cycle fails the test, named module by module with
the file and line of each import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def package_modules(package_dir: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``package_dir`` (a package is its
    ``__init__.py``)."""
    out = {}
    base = package_dir.parent
    for path in sorted(package_dir.rglob("*.py")):
        parts = list(path.relative_to(base).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module name a ``from ... import`` names (relative levels resolved)."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    if node.level - 1 > len(package) - 1:
        raise ValueError(f"{path}:{node.lineno}: relative import beyond the top-level package")
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _internal(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is a module of the package (``import a.b.c`` of a
    module ``a.b`` whose ``c`` is an attribute), or None for a module outside it."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        if ".".join(parts[:i]) in modules:
            return ".".join(parts[:i])
    return None


def import_graph(package_dir: Path) -> dict[str, dict[str, tuple[Path, int]]]:
    """module -> {imported module of the package: (file, line of the first such import)}."""
    modules = package_modules(package_dir)
    graph: dict[str, dict[str, tuple[Path, int]]] = {m: {} for m in modules}
    for module, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                source = _absolute(module, path, node)
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.append(sub if alias.name != "*" and sub in modules else source)
            for target in targets:
                hit = _internal(target, modules)
                if hit is not None and hit not in graph[module]:
                    graph[module][hit] = (path, node.lineno)
    return graph


def cycles(graph: dict[str, dict[str, tuple[Path, int]]]) -> list[list[str]]:
    """One cycle (a module path back to its start) per strongly connected component that has one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    out = []
    for comp in components:
        # the shortest way back to the component's first module (breadth-first inside it)
        start, members = comp[0], set(comp)
        prev: dict[str, str] = {}
        frontier = [start]
        while frontier and start not in prev:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w in members and w not in prev:
                        prev[w] = v
                        nxt.append(w)
            frontier = nxt
        path = [start]
        v = prev[start]
        while v != start:
            path.append(v)
            v = prev[v]
        out.append([start, *reversed(path[1:]), start])
    return out


def describe(cycle: list[str], graph) -> str:
    """``a -> b (file:line) ; b -> a (file:line)``: each import of the cycle where it is written."""
    steps = []
    for a, b in zip(cycle, cycle[1:]):
        path, line = graph[a][b]
        shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        steps.append(f"{a} -> {b} ({shown}:{line})")
    return " ; ".join(steps)


def test_hilmd_has_no_import_cycle():
    graph = import_graph(ROOT / "hilmd")
    assert len(graph) > 50 and sum(map(len, graph.values())) > 100  # the walk saw the package
    found = cycles(graph)
    assert not found, "import cycles in hilmd/:\n" + "\n".join(describe(c, graph) for c in found)


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        f = tmp_path / "pkg" / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path / "pkg"


@pytest.mark.parametrize(
    "files, expected",
    [
        # a cycle hidden by an import inside a function, through a relative import
        ({"__init__.py": "", "a.py": "from .b import g\n",
          "b.py": "def g():\n    from .a import f\n    return f\n"}, ["pkg.a", "pkg.b", "pkg.a"]),
        # `from pkg.sub import module` imports the submodule; absolute and two-level relative
        ({"__init__.py": "", "sub/__init__.py": "", "sub/x.py": "from ..y import z\n",
          "y.py": "def z():\n    from pkg.sub import x\n    return x\n"}, ["pkg.sub.x", "pkg.y", "pkg.sub.x"]),
        # `import pkg.c` inside a method, three modules round
        ({"__init__.py": "", "a.py": "import pkg.b\n", "b.py": "from pkg import c\n",
          "c.py": "class C:\n    def m(self):\n        import pkg.a\n"}, ["pkg.a", "pkg.b", "pkg.c", "pkg.a"]),
        # a package's __init__ and a module that takes a name from it
        ({"__init__.py": "from .m import f\n", "m.py": "def f():\n    from pkg import VERSION\n"},
         ["pkg", "pkg.m", "pkg"]),
    ],
)
def test_planted_cycles_are_found(tmp_path, files, expected):
    graph = import_graph(_package(tmp_path, files))
    assert cycles(graph) == [expected]
    assert describe(expected, graph).startswith(f"{expected[0]} -> {expected[1]} (")


def test_no_cycle_no_false_alarm(tmp_path):
    # the package's __init__ importing its modules, which import each other one way, is no cycle;
    # a name that is not a submodule (`from .a import b` where b is a function) points at `a` only
    graph = import_graph(_package(tmp_path, {
        "__init__.py": "from .a import f\nfrom .b import b\n", "a.py": "import os\n\ndef f(): pass\ndef b(): pass\n",
        "b.py": "from .a import b as _b\n\ndef b():\n    from . import a\n    return a\n",
    }))
    assert graph["pkg.b"] == {"pkg.a": (tmp_path / "pkg" / "b.py", 1)}
    assert cycles(graph) == []
