"""The import graph of the package code: no cycle, no private name used across modules.

Every module of ``swarm_env``, ``baselines`` and ``train`` is parsed (never imported); every
``import`` statement counts, at module level, inside functions and under ``TYPE_CHECKING``
alike. An edge goes to the module a statement names: ``from a.b import c`` reaches ``a.b.c``
when that is a module, else ``a.b``. A package's ``__init__`` is not an implicit target (every
package init importing its own submodules would otherwise be a cycle).

Private means a name with one leading underscore (dunders are public protocol): a module may
not ``from x import _name``, read ``module._name`` or ``obj._attr`` (nor ``getattr(obj,
"_attr")``) except on ``self`` or ``cls``. The checker runs on planted sources first, so that a
clean result on the package cannot be a checker that finds nothing.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("swarm_env", "baselines", "train")
#: Receivers whose underscored attributes are the object's own.
OWN = ("self", "cls")
#: Underscored names that are public API of the standard library (``namedtuple``'s methods).
STDLIB_PUBLIC = frozenset({"_replace", "_asdict", "_fields", "_make", "_field_defaults"})


@dataclass(frozen=True)
class Edge:
    """``source`` imports ``target`` at ``line``."""

    source: str
    target: str
    line: int


def module_map(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file under the ``packages`` in ``root``."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` names (relative imports resolved against ``module``)."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[Edge]:
    """The project modules ``module`` imports, anywhere in its file."""
    edges = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(module, path, node)
            targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source for a in node.names]
        edges += [Edge(module, t, node.lineno) for t in dict.fromkeys(targets) if t in modules and t != module]
    return edges


def cycles(edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.source, set()).add(e.target)
        graph.setdefault(e.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def private_uses(module: str, path: Path, root: Path) -> list[str]:
    """``file:line: what`` for every private name ``module`` (at ``path``) takes from another module or object."""
    found = []
    where = f"{path.relative_to(root).as_posix()}:"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            source = _absolute(module, path, node)
            for alias in node.names:
                if _is_private(alias.name):
                    found.append(f"{where}{node.lineno}: from {source} import {alias.name}")
        elif isinstance(node, ast.Attribute) and _is_private(node.attr) and node.attr not in STDLIB_PUBLIC:
            if not (isinstance(node.value, ast.Name) and node.value.id in OWN):
                found.append(f"{where}{node.lineno}: {ast.unparse(node)}")
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id in ("getattr", "setattr", "hasattr", "delattr")
            and len(node.args) >= 2
            and isinstance(node.args[1], ast.Constant)
            and isinstance(node.args[1].value, str)
            and _is_private(node.args[1].value)
            and not (isinstance(node.args[0], ast.Name) and node.args[0].id in OWN)
        ):
            found.append(f"{where}{node.lineno}: {ast.unparse(node)}")
    return found


def _graph(root: Path, packages: tuple[str, ...]) -> tuple[dict[str, Path], list[Edge]]:
    modules = module_map(root, packages)
    return modules, [e for name, path in modules.items() for e in imports_of(name, path, modules)]


def _plant(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


# -- the checker on planted sources ---------------------------------------------------------


def test_checker_finds_a_cycle_through_a_function_level_and_a_relative_import(tmp_path):
    _plant(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "from pkg import b\n",
            "pkg/b.py": "def f():\n    from .sub import c\n",
            "pkg/sub/__init__.py": "",
            "pkg/sub/c.py": "import pkg.a as again\n",
            "pkg/d.py": "from pkg.a import b\n",  # a name of pkg.a, not a module: an edge to pkg.a only
        },
    )
    modules, edges = _graph(tmp_path, ("pkg",))
    assert set(modules) == {"pkg", "pkg.a", "pkg.b", "pkg.sub", "pkg.sub.c", "pkg.d"}
    assert {(e.source, e.target) for e in edges} == {
        ("pkg.a", "pkg.b"),
        ("pkg.b", "pkg.sub.c"),
        ("pkg.sub.c", "pkg.a"),
        ("pkg.d", "pkg.a"),
    }
    assert cycles(edges) == [["pkg.a", "pkg.b", "pkg.sub.c"]]


def test_checker_finds_no_cycle_in_a_chain_or_a_package_importing_its_submodules(tmp_path):
    _plant(tmp_path, {"pkg/__init__.py": "from pkg.a import x\n", "pkg/a.py": "import pkg.b\nx = 1\n", "pkg/b.py": ""})
    modules, edges = _graph(tmp_path, ("pkg",))
    assert len(edges) == 2 and cycles(edges) == []


def test_checker_finds_every_kind_of_private_use_and_allows_self_cls_and_dunders(tmp_path):
    source = (
        "import pkg.a\n"
        "from pkg.a import _hidden, public\n"
        "from . import _also\n"
        "class C:\n"
        "    def m(self, other):\n"
        "        self._mine = other.__class__\n"
        "        return other._theirs, type(self).__name__, public._replace()\n"
        "    @classmethod\n"
        "    def k(cls):\n"
        "        return cls._shared, getattr(cls, '_shared'), getattr(pkg, '_x'), getattr(pkg, '__doc__')\n"
        "y = pkg.a._secret\n"
    )
    _plant(tmp_path, {"pkg/__init__.py": "", "pkg/a.py": "_hidden = _secret = public = 1\n", "pkg/b.py": source})
    modules = module_map(tmp_path, ("pkg",))
    found = private_uses("pkg.b", modules["pkg.b"], tmp_path)
    assert sorted(found) == [
        "pkg/b.py:10: getattr(pkg, '_x')",
        "pkg/b.py:11: pkg.a._secret",
        "pkg/b.py:2: from pkg.a import _hidden",
        "pkg/b.py:3: from pkg import _also",
        "pkg/b.py:7: other._theirs",
    ]
    assert private_uses("pkg.a", modules["pkg.a"], tmp_path) == []


# -- the package code ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def graph() -> tuple[dict[str, Path], list[Edge]]:
    return _graph(ROOT, PACKAGES)


def test_the_graph_covers_the_package_code(graph):
    modules, edges = graph
    assert {"swarm_env.env", "baselines.problem", "baselines.search", "train.safety"} <= set(modules)
    sources = {e.source for e in edges}
    assert len(modules) > 40 and len(edges) > 100 and {"baselines.mpc", "train.safety"} <= sources


def test_no_import_cycle_in_package_code(graph):
    _, edges = graph
    found = cycles(edges)
    detail = [
        " -> ".join(c) + "  (" + ", ".join(f"{e.source}:{e.line} imports {e.target}" for e in edges
                                            if e.source in c and e.target in c) + ")"
        for c in found
    ]  # fmt: skip
    assert not found, "import cycles:\n" + "\n".join(detail)


def test_no_private_name_across_modules(graph):
    modules, _ = graph
    found = [use for name, path in modules.items() for use in private_uses(name, path, ROOT)]
    assert not found, "private names used across modules:\n" + "\n".join(found)
