"""The house's rules, checked on the source: imports point down (``bench`` -> ``iwip_lab`` ->
``server`` -> ``sim_core``), no import cycle between modules (imports inside functions
included; ``if TYPE_CHECKING:`` blocks, which never run, left out), no module over 600 lines,
no function over 80 lines, and every package and module says in a docstring what it is."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("sim_core", "server", "iwip_lab", "bench")  # each may import only those before it
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for layer in LAYERS:
        for path in sorted((ROOT / layer).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _runtime_nodes(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node but those under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack.extend(node.orelse)
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


def _imports(name: str) -> set[str]:
    """The project modules ``name`` imports at run time (a ``from package import module`` names the module)."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    return _imported(path.read_text(), package) - {name}


def _imported(source: str, package: str) -> set[str]:
    """The project modules that ``source`` (a module of ``package``) imports at run time."""
    found = set()
    for node in _runtime_nodes(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in MODULES}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                if f"{base}.{alias.name}" in MODULES:
                    found.add(f"{base}.{alias.name}")
                elif base in MODULES:
                    found.add(base)
    return found


GRAPH = {name: _imports(name) for name in MODULES}


def _upward(graph: dict[str, set[str]]) -> list[str]:
    """Every import of a module of a higher layer than the importer's."""
    return [
        f"{a} imports {b}"
        for a, targets in sorted(graph.items())
        for b in sorted(targets)
        if LAYERS.index(b.split(".")[0]) > LAYERS.index(a.split(".")[0])
    ]


def test_imports_point_down() -> None:
    assert _upward(GRAPH) == []


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module in ``graph`` (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles() -> None:
    assert _cycles(GRAPH) == []


SAMPLE = """
from typing import TYPE_CHECKING

from sim_core.engine import layout as Lo
from sim_core.config.values import resolve

if TYPE_CHECKING:
    from server.settings import Settings


def later() -> None:
    from sim_core.engine.simulation import Simulation
"""


def test_the_checks_see_a_cycle_and_an_upward_import() -> None:
    """The checks are not vacuous: they find a planted cycle and an upward import, the parser
    sees imports inside functions (not those for type checking only), and the graph is the
    real one (a known edge, hundreds in all)."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}) == [["a", "b", "c"]]
    planted = {"sim_core.model.plant": {"server.settings"}, "server.settings": {"sim_core.model.plant"}}
    assert _upward(planted) == ["sim_core.model.plant imports server.settings"]
    assert _imported(SAMPLE, "sim_core.tuning") == {
        "sim_core.engine.layout",
        "sim_core.config.values",
        "sim_core.engine.simulation",
    }
    assert "sim_core.engine.kernel" in GRAPH["sim_core.engine.simulation"]
    assert "sim_core.config.presets" in GRAPH["sim_core.tuning.wizard"]  # imported inside WizardState.for_preset
    assert sum(len(targets) for targets in GRAPH.values()) > 500


@pytest.mark.parametrize("name", sorted(MODULES))
def test_a_module_is_short_and_says_what_it_is(name: str) -> None:
    source = MODULES[name].read_text()
    tree = ast.parse(source)
    assert source.count("\n") <= MAX_MODULE_LINES, f"{name}: {source.count(chr(10))} lines"
    assert ast.get_docstring(tree) or name.endswith("__main__"), f"{name} has no docstring"
    long = [
        f"{node.name}: {node.end_lineno - node.lineno + 1} lines"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno is not None
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert long == [], f"{name}: {long}"
