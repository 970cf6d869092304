"""No import cycle among skingrip_cli's modules.

The graph has an edge A -> B when module A imports module B. Two graphs are checked:

* **at import time**: the import statements that run while A itself is being imported, those at
  module level (including inside ``if``/``try``/``with`` blocks and class bodies). A cycle here
  is a latent crash: which module a command happens to import first decides whether
  ``from B import name`` finds ``name`` defined yet or fails with "cannot import name ... (most
  likely due to a circular import)".
* **with the lazy imports**: the imports inside functions too. They run when the function is
  called, after every module has loaded, so they never meet a half-initialised module, and the
  package defers heavy or optional libraries (cv2, matplotlib, pyarrow, stretch_body) that way on
  purpose. But a lazy import that closes a loop between two of the package's own modules only
  hides the cycle: the two modules still need each other, and cannot be read, tested or changed
  one without the other. So they count too.

Imports under ``if TYPE_CHECKING:`` never run and are no edges in either graph: annotations may
name a type of a module that imports this one.

``import P.Q`` and ``from P.Q import name`` are edges to P.Q (and to the packages above it that
are not the importer's own: importing P.Q runs ``P/__init__.py`` first); ``from P import N`` is an
edge to P.N when that is a module of the package, else to P. Relative imports are resolved against
the importer's package. Other packages' modules are no nodes.

The strongly connected components come from scipy's ``csgraph`` (Tarjan); each one with more than
one module is a cycle, named with one concrete import loop through it (``graphlib``'s CycleError).
"""

from __future__ import annotations

import ast
import graphlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

import skingrip_cli

PACKAGE_DIR = Path(skingrip_cli.__file__).parent


@dataclass(frozen=True)
class Cycle:
    """Modules that import each other at import time (one strongly connected component)."""

    modules: tuple[str, ...]  # sorted
    loop: tuple[str, ...]  # one loop through them: loop[0] imports loop[1] ... imports loop[0]

    def __str__(self) -> str:
        return " -> ".join(self.loop + self.loop[:1])


def module_names(root: Path, package: str) -> dict[str, Path]:
    """``{dotted module name: file}`` for every .py file under ``root`` (the package ``package``)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join((package, *parts))] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(tree: ast.Module, *, lazy: bool) -> list[ast.Import | ast.ImportFrom]:
    """The import statements that run when the module is imported, and with ``lazy`` those in
    its functions too; never those under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def walk(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.append(node)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if lazy:
                    walk(node.body)
            elif isinstance(node, ast.If) and _is_type_checking(node.test):
                walk(node.orelse)
            else:
                for field in ("body", "orelse", "finalbody", "handlers", "cases"):
                    for child in getattr(node, field, None) or []:
                        walk(child.body if isinstance(child, (ast.ExceptHandler, ast.match_case)) else [child])
    walk(tree.body)
    return found


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def module_imports(name: str, path: Path, files: dict[str, Path], *, lazy: bool) -> set[str]:
    """The package's modules that module ``name`` (the file ``path``) imports."""
    here = name if path.name == "__init__.py" else name.rpartition(".")[0]  # what relative imports start from
    own = {*_ancestors(name), name}  # being imported already when this module runs
    out: set[str] = set()

    def add(target: str) -> None:
        if target in files and target != name:
            out.add(target)
        out.update(p for p in _ancestors(target) if p in files and p not in own)

    for node in imports(ast.parse(path.read_text(encoding="utf-8"), str(path)), lazy=lazy):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
            continue
        if node.level:
            parts = here.split(".")
            base = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        for alias in node.names:
            submodule = f"{base}.{alias.name}"
            add(submodule if submodule in files else base)  # else a name that base defines
    return out


def import_graph(root: Path, package: str, *, lazy: bool) -> dict[str, set[str]]:
    """``{module: modules it imports}`` for the package in ``root``: at import time, and with
    ``lazy`` inside its functions too."""
    files = module_names(root, package)
    return {name: module_imports(name, path, files, lazy=lazy) for name, path in files.items()}


def find_cycles(graph: dict[str, set[str]]) -> list[Cycle]:
    """Every strongly connected component of more than one module, with one loop through it."""
    names = sorted(graph)
    index = {n: i for i, n in enumerate(names)}
    rows = [index[a] for a in names for b in graph[a]]
    cols = [index[b] for a in names for b in graph[a]]
    matrix = csr_array((np.ones(len(rows)), (rows, cols)), shape=(len(names), len(names)))
    _, labels = connected_components(matrix, directed=True, connection="strong")
    cycles = []
    for label in sorted(set(labels)):
        members = tuple(n for n in names if labels[index[n]] == label)
        if len(members) < 2:
            continue
        inside = {m: graph[m] & set(members) for m in members}
        try:
            graphlib.TopologicalSorter(inside).prepare()
        except graphlib.CycleError as exc:
            # graphlib's cycle runs against the import direction (it sorts dependencies first)
            loop = tuple(reversed(exc.args[1][:-1]))
        else:  # pragma: no cover - a strongly connected component of two or more always has a cycle
            raise AssertionError(f"no cycle found in the component {members}")
        cycles.append(Cycle(members, loop))
    return cycles


def _report(cycles: list[Cycle]) -> str:
    return "\n".join(f"  {c}   (component: {', '.join(c.modules)})" for c in cycles)


def test_no_import_cycle_at_import_time():
    graph = import_graph(PACKAGE_DIR, "skingrip_cli", lazy=False)
    assert len(graph) > 100 and graph["skingrip_cli.export"] >= {"skingrip_cli.export.tables", "skingrip_cli.export.writers"}
    cycles = find_cycles(graph)
    assert not cycles, "import cycles among skingrip_cli's modules at import time:\n" + _report(cycles)


def test_no_import_cycle_counting_lazy_imports():
    cycles = find_cycles(import_graph(PACKAGE_DIR, "skingrip_cli", lazy=True))
    assert not cycles, "import cycles among skingrip_cli's modules (imports inside functions included):\n" + _report(cycles)


# ---------------------------------------------------------------- the checker itself


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


def test_a_cycle_is_found_and_named(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from pkg import b\n",
        "b.py": "import pkg.sub.c\n",
        "sub/__init__.py": "",
        "sub/c.py": "from ..a import thing\n",  # relative, two levels up: pkg.a
        "d.py": "from pkg import a\n",  # imports into the cycle, is not in it
    })
    cycles = find_cycles(import_graph(root, "pkg", lazy=False))
    assert [c.modules for c in cycles] == [("pkg.a", "pkg.b", "pkg.sub.c")]
    loop = cycles[0].loop
    start = loop.index("pkg.a")
    assert loop[start:] + loop[:start] == ("pkg.a", "pkg.b", "pkg.sub.c")
    assert str(cycles[0]).count(" -> ") == 3


def test_two_cycles_are_two_components(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from . import b\n",
        "b.py": "from .a import x\n",
        "c.py": "import pkg.d\n",
        "d.py": "try:\n    from pkg.c import y\nexcept ImportError:\n    pass\n",
    })
    assert [c.modules for c in find_cycles(import_graph(root, "pkg", lazy=False))] == [("pkg.a", "pkg.b"), ("pkg.c", "pkg.d")]


def test_lazy_imports_count_only_in_the_lazy_graph_and_type_checking_ones_in_neither(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from typing import TYPE_CHECKING\nimport pkg.b\nif TYPE_CHECKING:\n    from pkg.c import C\n",
        "b.py": "class B:\n    def f(self):\n        from pkg import a\n        return a\n",
        "c.py": "import typing\nif typing.TYPE_CHECKING:\n    pass\nelse:\n    import pkg.a\n",
    })
    graph = import_graph(root, "pkg", lazy=False)
    assert graph == {"pkg": set(), "pkg.a": {"pkg.b"}, "pkg.b": set(), "pkg.c": {"pkg.a"}}  # c: the else branch runs
    assert find_cycles(graph) == []
    lazy = import_graph(root, "pkg", lazy=True)
    assert lazy["pkg.b"] == {"pkg.a"}
    assert [c.modules for c in find_cycles(lazy)] == [("pkg.a", "pkg.b")]


def test_a_package_init_is_a_module_and_its_submodules_import_it_implicitly(tmp_path):
    root = _package(tmp_path, {
        "__init__.py": "",
        "x/__init__.py": "from .y import Y\n",
        "x/y.py": "class Y:\n    pass\n",
        "z.py": "from pkg.x.y import Y\n",  # runs pkg/x/__init__.py first
        "w.py": "import pkg.z\nimport numpy\n",
    })
    graph = import_graph(root, "pkg", lazy=False)
    assert graph["pkg.x"] == {"pkg.x.y"}
    assert graph["pkg.x.y"] == set()  # its own package is being imported already: no edge
    assert graph["pkg.z"] == {"pkg.x", "pkg.x.y"}
    assert graph["pkg.w"] == {"pkg.z"}  # numpy is no node
    assert find_cycles(graph) == []
