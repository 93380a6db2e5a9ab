"""The code's layout: no import circle anywhere (lazy imports and modules named for import_module
counted), and each room of tools/ imports only what its docstring's "May import:" line allows."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lira_hw", "drivers", "sim", "tools")
DOTTED = re.compile(rf"({'|'.join(PACKAGES)})(\.\w+)+")


def _modules() -> dict[str, Path]:
    """Every module of the project by its dotted name (a package by its own name)."""
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _launched(tree: ast.AST) -> set[int]:
    """The string constants run as ``python -m NAME``: another process, not an import."""
    return {
        id(b)
        for node in ast.walk(tree)
        if isinstance(node, ast.List)
        for a, b in zip(node.elts, node.elts[1:], strict=False)
        if isinstance(a, ast.Constant) and a.value == "-m"
    }


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that the module at ``path`` imports anywhere, or names for import_module."""

    def owner(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    tree = ast.parse(path.read_text())
    skip, names = _launched(tree), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules]
            names += subs if len(subs) == len(node.names) else [node.module, *subs]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            names += [node.value] if DOTTED.fullmatch(node.value) else []
    return {m for m in map(owner, names) if m is not None}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, modules) - {name} for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, edges = work[-1]
            w = next(edges, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return found


def test_no_module_imports_itself_round_a_circle() -> None:
    assert _cycles(_graph()) == []


def test_the_cycle_finder_finds_a_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _room(module: str) -> str:
    """``tools.ROOM`` for a module of a room of tools/, else its top package or ``tools.plots``."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "tools" else parts[0]


def test_each_room_of_tools_imports_only_what_its_docstring_allows() -> None:
    graph = _graph()
    rooms = sorted(p.name for p in (ROOT / "tools").iterdir() if (p / "__init__.py").exists())
    assert {"teaching", "experiment", "calibration", "logs", "bench"} <= set(rooms)
    for room in rooms:
        doc = ast.get_docstring(ast.parse((ROOT / "tools" / room / "__init__.py").read_text())) or ""
        allowed = re.search(r"^May import: (.*)\.$", doc, re.MULTILINE)
        assert allowed, f"tools/{room}/__init__.py does not say what it may import"
        may = {name.strip() for name in allowed.group(1).split(",")} | {f"tools.{room}"}
        used = {_room(t) for m, targets in graph.items() if _room(m) == f"tools.{room}" for t in targets}
        assert used <= may, f"tools.{room} imports {sorted(used - may)}, which its docstring does not allow"


def test_the_top_of_tools_holds_its_rooms_and_what_all_of_them_share() -> None:
    loose = sorted(p.name for p in (ROOT / "tools").glob("*.py"))
    assert loose == ["__init__.py", "plots.py"]
    assert {_room(t) for t in _graph()["tools.plots"]} <= {"lira_hw", "sim"}  # it points into no room
