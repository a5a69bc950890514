"""No import cycle between the product packages, none among the modules of ``viewer/``.

Every module of the product packages is parsed (not imported) and every import in it counts:
top-level, inside functions, under ``if TYPE_CHECKING:``. A failure names the cycle and, for each
step of it, the file and line of one import that makes it.
"""

from __future__ import annotations

import ast
import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the packages that ship (``pyproject.toml``), bottom layer first
PRODUCT = ("store", "models", "model", "annotator", "viewer", "sim", "cli", "bench")
#: folders on top of everything that no product module may import
ABOVE_PRODUCT = ("tests", "tools")


@dataclass(frozen=True)
class Import:
    """One import statement's target, as a dotted module name, with where it is written."""

    source: str  # the importing module, e.g. "viewer.panel"
    target: str  # the imported module, e.g. "viewer.model_tab"
    where: str  # "viewer/panel.py:19"


def module_name(path: Path) -> str:
    """``viewer/panel.py`` -> ``viewer.panel``; ``viewer/__init__.py`` -> ``viewer``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules(packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file under ``packages``."""
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "__pycache__" not in path.parts:
                modules[module_name(path)] = path
    return modules


def _resolve(name: str, known: dict[str, Path]) -> str:
    """The longest known module that ``name`` is or lies in (``viewer.app.ClientView`` -> ``viewer.app``)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return name


def imports_of(module: str, path: Path, known: dict[str, Path]) -> Iterator[Import]:
    """Every import written anywhere in ``path`` (module ``module``), resolved to known modules
    where it names one (``from viewer import markup`` -> ``viewer.markup``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    for node in ast.walk(tree):
        where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(module, _resolve(alias.name, known), where)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the importing module's package upwards
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                stem = ".".join([*base, node.module] if node.module else base)
            else:
                stem = node.module or ""
            for alias in node.names:
                yield Import(module, _resolve(f"{stem}.{alias.name}", known), where)


def all_imports() -> list[Import]:
    known = package_modules(PRODUCT)
    return [imp for module, path in known.items() for imp in imports_of(module, path, known)]


def top(name: str) -> str:
    return name.split(".")[0]


def find_cycle(edges: dict[str, dict[str, str]]) -> list[str] | None:
    """One cycle of the directed graph ``edges`` (node -> {successor: evidence}) as its nodes,
    first node repeated at the end; None when it has none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for succ in sorted(edges.get(node, {})):
            if state.get(succ) == 1:
                return [*path[path.index(succ) :], succ]
            if succ not in state and (found := visit(succ)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (found := visit(node)) is not None:
            return found
    return None


def describe(cycle: list[str], edges: dict[str, dict[str, str]]) -> str:
    """``a -> b -> a`` and, per step, the import that makes it."""
    steps = [f"  {a} -> {b}: {edges[a][b]}" for a, b in itertools.pairwise(cycle)]
    return "import cycle " + " -> ".join(cycle) + "\n" + "\n".join(steps)


def graph(imports: Iterable[Import], node) -> dict[str, dict[str, str]]:
    """node(module) -> {node(imported module): "file:line imports target"}, self-edges left out;
    ``node`` returns None for a module that is not part of the graph."""
    edges: dict[str, dict[str, str]] = {}
    for imp in imports:
        a, b = node(imp.source), node(imp.target)
        if a is not None and b is not None and a != b:
            edges.setdefault(a, {}).setdefault(b, f"{imp.where} imports {imp.target}")
    return edges


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return all_imports()


def test_no_cycle_between_packages(imports: list[Import]) -> None:
    edges = graph(imports, lambda m: top(m) if top(m) in PRODUCT else None)
    cycle = find_cycle(edges)
    assert cycle is None, describe(cycle, edges)


def test_no_cycle_inside_viewer(imports: list[Import]) -> None:
    edges = graph(imports, lambda m: m if top(m) == "viewer" else None)
    cycle = find_cycle(edges)
    assert cycle is None, describe(cycle, edges)


def test_no_product_module_imports_tests_or_tools(imports: list[Import]) -> None:
    upward = [f"{imp.where} imports {imp.target}" for imp in imports if top(imp.target) in ABOVE_PRODUCT]
    assert not upward, "the product packages import what is not shipped:\n" + "\n".join(upward)


def test_the_walk_sees_every_kind_of_import() -> None:
    """Function-level, TYPE_CHECKING, relative and ``from package import module`` imports all count,
    and a cycle is found and named."""
    imports = all_imports()
    targets = {(imp.source, imp.target) for imp in imports}
    assert ("cli.serve", "viewer.server") in targets  # inside main()
    assert ("viewer.panel", "viewer.markup") in targets  # from viewer import markup
    edges = {"a": {"b": "a.py:1 imports b"}, "b": {"c": "b.py:2 imports c"}, "c": {"a": "c.py:3 imports a"}}
    cycle = find_cycle(edges)
    assert cycle == ["a", "b", "c", "a"]
    assert "a -> b -> c -> a" in describe(cycle, edges)
    assert find_cycle({"a": {"b": ""}, "b": {}}) is None
