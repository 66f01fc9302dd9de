"""The layers of the code base, checked from its source: every import statement counts.

Layers, bottom to top: the detector ``ahfd``; the application infrastructure ``infra``;
the applications ``pair``, ``stitch`` and ``register`` (independent of each other); the
evaluation ``bench``; the command line ``cli``. A module may import its own package and
the layers below it, never one above, and no set of modules may import each other in a
cycle. Imports inside functions and under ``TYPE_CHECKING`` count like any other: a
deferred import still ties the modules together.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layer of each top-level package; a package may import only packages of a lower layer.
LAYERS = {"ahfd": 0, "infra": 1, "pair": 2, "stitch": 2, "register": 2, "bench": 3, "cli": 4}
#: The program's entry point lives beside the detector (``python -m ahfd``) but is not imported
#: by it: it belongs to the top layer.
ENTRY_POINTS = {"ahfd.__main__": "cli"}
#: What the detector must work without: the application's optional and command-line dependencies.
NOT_IN_THE_DETECTOR = ("rerun", "dask", "distributed", "typer", "matplotlib", "rich", "click")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    """Every module of the layered packages, by dotted name."""
    found: dict[str, Path] = {}
    for top in LAYERS:
        single = ROOT / f"{top}.py"
        if single.is_file():
            found[top] = single
        for path in sorted((ROOT / top).rglob("*.py")) if (ROOT / top).is_dir() else []:
            found[_module_name(path)] = path
    return found


def _imports(name: str, path: Path) -> Iterator[tuple[str, int]]:
    """(imported module or name, line) for every import statement of the module, wherever it stands."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            for alias in node.names:  # a submodule, or a name in ``stem`` (resolved by the caller)
                yield f"{stem}.{alias.name}", node.lineno


def import_graph() -> dict[str, dict[str, int]]:
    """Module -> {project module it imports: line}."""
    modules = project_modules()
    graph: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        edges: dict[str, int] = {}
        for target, line in _imports(name, path):
            # ``from pkg import name`` names a module only if it is one; else it is ``pkg`` itself.
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                edges.setdefault(target, line)
        graph[name] = edges
    return graph


def _layer(module: str) -> tuple[str, int]:
    top = ENTRY_POINTS.get(module, module.split(".")[0])
    return top, LAYERS[top]


def test_the_graph_sees_every_package() -> None:
    graph = import_graph()
    assert {m.split(".")[0] for m in graph} == set(LAYERS)
    assert "ahfd.pipeline" in graph["ahfd"]


def test_no_module_imports_a_layer_above_or_a_sibling_application() -> None:
    wrong = []
    for module, edges in import_graph().items():
        top, rank = _layer(module)
        for target, line in edges.items():
            other, other_rank = _layer(target)
            if other != top and other_rank >= rank:
                wrong.append(f"{module}:{line} imports {target} ({other} is not below {top})")
    assert not wrong, "\n".join(wrong)


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            for nxt in edges:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(graph[nxt])))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def test_no_import_cycles_deferred_or_not() -> None:
    graph = import_graph()
    cycles = _cycles(graph)
    assert not cycles, "\n".join(
        " <-> ".join(c) + ": " + ", ".join(f"{a}:{graph[a][b]} -> {b}" for a in c for b in graph[a] if b in c)
        for c in cycles
    )


def test_the_cycle_finder_finds_cycles() -> None:
    graph = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}, "e": {}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b": 1}, "b": {}}) == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from .config import X", {"ahfd.config"}),
        ("from . import config", {"ahfd.config"}),
        ("import ahfd.match", {"ahfd.match"}),
        ("def f():\n    from infra.io import read_image", {"infra.io"}),
        ("if TYPE_CHECKING:\n    from .types import Features", {"ahfd.types"}),
    ],
)
def test_every_kind_of_import_is_seen(source: str, expected: set[str], tmp_path: Path) -> None:
    path = tmp_path / "mod.py"
    path.write_text(source)
    modules = project_modules()
    seen = set()
    for target, _ in _imports("ahfd.pipeline", path):
        while target and target not in modules:
            target = target.rpartition(".")[0]
        seen.add(target)
    assert expected <= seen


def test_the_detector_loads_none_of_the_application_dependencies() -> None:
    code = (
        "import sys, numpy as np, ahfd\n"
        "image = (np.random.default_rng(0).random((96, 128)) * 255).astype(np.uint8)\n"
        "ahfd.match(ahfd.extract(image), ahfd.extract(image))\n"
        f"print(','.join(sorted({{m.split('.')[0] for m in sys.modules}} & set({NOT_IN_THE_DETECTOR!r}))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""
