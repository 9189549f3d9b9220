"""The layout rules of docs/architecture.md that import-linter's layer contract does not cover: no
import circle between two files, wherever they lie, and no file over 450 lines."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
MAX_LINES = 450


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "a2j").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the a2j modules it imports, anywhere in the file (functions included, TYPE_CHECKING not)."""

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
                names = subs if len(subs) == len(node.names) else [*subs, base]
            else:
                continue
            targets |= {t for n in names if n.startswith("a2j") and (t := resolve(n)) and t != name}
        graph[name] = targets
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_circle_finder_finds_a_planted_circle() -> None:
    graph = {"a2j.x": {"a2j.y"}, "a2j.y": {"a2j.z"}, "a2j.z": {"a2j.x"}, "a2j.w": {"a2j.x"}}
    assert circles(graph) == [["a2j.x", "a2j.y", "a2j.z"]]
    assert circles({"a2j.x": {"a2j.y"}, "a2j.y": set()}) == []


def test_no_import_circle_between_files() -> None:
    modules = _modules()
    graph = import_graph(modules)
    assert graph["a2j.inference.predictor"] >= {"a2j.checkpoint", "a2j.runtime.runners"}  # the graph is read
    assert circles(graph) == []


def test_no_file_over_450_lines() -> None:
    long = {str(p.relative_to(SRC)): n for p in _modules().values()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}
