"""The house's layers point one way, and no module imports itself back.

Read from the source with ``ast`` (module-level imports and those inside functions alike):
- the core (``mpcbuilder`` without ``driving`` and ``primitives``) imports neither the
  driving application nor the Table I primitives;
- ``mpcbuilder.primitives`` does not import the driving application;
- nothing in ``mpcbuilder`` imports ``planner`` or ``benchmarks``;
- the import graph of ``mpcbuilder``, ``planner`` and ``benchmarks`` has no cycle, except a
  package ``__init__`` re-exporting its own submodules.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("mpcbuilder", "planner", "benchmarks")


def _modules() -> dict[str, pathlib.Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


def import_graph(mods: dict[str, pathlib.Path]) -> dict[str, set[str]]:
    """Edges module -> project module it imports (the longest known prefix of the name)."""

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for target in targets:
                hit = known(target)
                # a submodule importing its own package's __init__ is Python's import
                # machinery, not a dependency on the package's contents
                if hit and hit != mod and not mod.startswith(hit + "."):
                    edges[mod].add(hit)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
                found.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def _package_reexport(comp: list[str], mods: dict[str, pathlib.Path]) -> bool:
    """A package's ``__init__`` and its own submodules only (``from pkg.sub import X``)."""
    inits = [m for m in comp if mods[m].name == "__init__.py"]
    return len(inits) == 1 and all(m == inits[0] or m.startswith(inits[0] + ".") for m in comp)


def _layer(mod: str) -> str:
    if mod.startswith("mpcbuilder.driving"):
        return "driving"
    if mod.startswith("mpcbuilder.primitives"):
        return "primitives"
    if mod.startswith("mpcbuilder"):
        return "core"
    return mod.split(".")[0]


ALLOWED = {
    "core": {"core"},
    "primitives": {"core", "primitives"},
    "driving": {"core", "primitives", "driving"},
}


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    return mods, import_graph(mods)


def test_layers_point_one_way(graph):
    _, edges = graph
    upward = sorted(
        f"{m} -> {w}"
        for m, ws in edges.items()
        if _layer(m) in ALLOWED
        for w in ws
        if _layer(w) not in ALLOWED[_layer(m)]
    )
    assert upward == []


def test_no_import_cycles(graph):
    mods, edges = graph
    assert [c for c in cycles(edges) if not _package_reexport(c, mods)] == []


def test_the_checker_sees_cycles_and_upward_edges():
    """The checks above can fail: a cycle and an upward edge are found when present."""
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    assert cycles(edges) == [["a", "b", "c"]]
    assert _layer("mpcbuilder.ocp") == "core"
    assert "driving" not in ALLOWED[_layer("mpcbuilder.switcher")]


def test_root_surface_is_what_a_user_composes_and_solves_with():
    import mpcbuilder

    assert len(mpcbuilder.__all__) <= 30
    for knob in ("use_cpus", "use_small_loop_kernels", "StructureCache", "Command"):
        assert knob not in mpcbuilder.__all__
    from mpcbuilder import runtime

    assert callable(runtime.use_cpus) and runtime.StructureCache is not None
