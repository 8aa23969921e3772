"""The layout rules of docs/architecture.md, checked on the source: which package may import
which, and no import circles, not even through function-local or ``TYPE_CHECKING`` imports.

The checker reads every module with :mod:`ast` (nothing is imported), so a forbidden import
anywhere in a file, at any depth, fails the test. It is tested on a small synthetic tree too,
so that it cannot pass by finding nothing.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOP_PACKAGES = ("roombots", "db", "server", "viewer", "cli")

MAY_IMPORT: Mapping[str, frozenset[str]] = {
    "roombots": frozenset({"roombots"}),
    "db": frozenset({"roombots", "db"}),
    "server": frozenset({"roombots", "db", "server"}),
    "viewer": frozenset({"roombots", "viewer"}),
    "cli": frozenset(TOP_PACKAGES),
}
"""The top-level packages each package may import (DESIGN.md: roombots <- db <- server,
roombots <- viewer; cli imports them all)."""

CORE_ORDER = ("model", "clouds", "planning", "programs", "room")
"""Inside ``roombots``: each subpackage may import those before it in this order."""

CORE_SHARED = frozenset({"roombots", "roombots._jit"})
"""Modules of ``roombots`` outside the capability packages: the package itself and the numba
flags; every subpackage may import them and they import no subpackage."""


@dataclass(frozen=True)
class Violation:
    """A forbidden import: ``importer`` imports ``imported`` (at ``line``), and why not."""

    importer: str
    imported: str
    line: int
    why: str

    def __str__(self) -> str:
        return f"{self.importer}:{self.line} imports {self.imported}: {self.why}"


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of a file under ``root`` (``a/b/__init__.py`` -> ``a.b``)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def read_sources(root: Path, packages: Iterable[str] = TOP_PACKAGES) -> dict[str, str]:
    """Source text of every module of ``packages`` under ``root``, by dotted name."""
    out: dict[str, str] = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" not in path.parts:
                out[module_name(path, root)] = path.read_text()
    return out


def imports_of(name: str, source: str, modules: Mapping[str, str]) -> list[tuple[str, int]]:
    """Every project module that ``name`` imports, anywhere in its text, with the line.

    ``from a import b`` counts as importing ``a.b`` when that is a module, else ``a``;
    relative imports are resolved against ``name``'s package."""
    is_pkg = any(m.startswith(name + ".") for m in modules)
    package = name if is_pkg else name.rpartition(".")[0]
    out: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in TOP_PACKAGES:
                    out.append((alias.name, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] not in TOP_PACKAGES:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append((sub if sub in modules else target, node.lineno))
    return out


def _core_rank(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) >= 2 and parts[0] == "roombots" and parts[1] in CORE_ORDER:
        return CORE_ORDER.index(parts[1])
    return None


def check_layers(modules: Mapping[str, str]) -> list[Violation]:
    """Every import that breaks the package rules above."""
    bad: list[Violation] = []
    for name, source in modules.items():
        top = name.split(".")[0]
        for imported, line in imports_of(name, source, modules):
            itop = imported.split(".")[0]
            if itop not in MAY_IMPORT.get(top, frozenset()):
                bad.append(Violation(name, imported, line,
                                     f"{top} may import only {sorted(MAY_IMPORT[top])}"))
                continue
            if top != "roombots":
                continue
            rank, irank = _core_rank(name), _core_rank(imported)
            if name in CORE_SHARED and irank is not None:
                bad.append(Violation(name, imported, line,
                                     "a shared core module may import no capability package"))
            elif rank is not None and irank is not None and irank > rank:
                bad.append(Violation(name, imported, line,
                                     f"roombots.{CORE_ORDER[rank]} may import only "
                                     f"{['roombots.' + p for p in CORE_ORDER[: rank + 1]]}"))
            elif rank is not None and irank is None and imported not in CORE_SHARED:
                bad.append(Violation(name, imported, line, "not a module of the core"))
    return bad


def import_cycles(modules: Mapping[str, str]) -> list[list[str]]:
    """The strongly connected groups of more than one module (or a module importing itself)
    of the import graph, function-local imports included (Tarjan's algorithm)."""
    graph = {n: sorted({m for m, _ in imports_of(n, s, modules) if m in modules})
             for n, s in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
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
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph[v]:
                groups.append(sorted(group))

    for v in graph:
        if v not in index:
            visit(v)
    return groups


def test_every_import_follows_the_layers() -> None:
    bad = check_layers(read_sources(REPO))
    assert not bad, "forbidden imports:\n" + "\n".join(map(str, bad))


def test_no_import_circles() -> None:
    cycles = import_cycles(read_sources(REPO))
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_store_does_not_import_the_builder() -> None:
    modules = read_sources(REPO, ["db"])
    assert "db.build" not in {m for m, _ in imports_of("db.store", modules["db.store"], modules)}


def test_the_checker_finds_forbidden_imports_and_circles() -> None:
    tree = {
        "roombots": "",
        "roombots.model": "",
        "roombots.model.kinematics": "import numpy\nfrom roombots.model import grid\n",
        "roombots.model.grid": "def f():\n    from roombots.clouds import api\n",
        "roombots.clouds": "",
        "roombots.clouds.api": "from roombots.model import kinematics\n"
                               "def g():\n    from roombots.model import grid\n",
        "roombots.planning": "",
        "roombots.planning.x": "from . import y\nfrom ..clouds import api\n",
        "roombots.planning.y": "from roombots.planning import x\n",
        "db": "",
        "db.store": "from server import app\n",
        "server": "",
        "server.app": "from db import store\nfrom viewer import scene\n",
        "viewer": "",
        "viewer.scene": "",
    }
    bad = {(v.importer, v.imported) for v in check_layers(tree)}
    assert bad == {
        ("roombots.model.grid", "roombots.clouds.api"),  # function-local, still forbidden
        ("db.store", "server.app"),
        ("server.app", "viewer.scene"),
    }
    cycles = import_cycles(tree)
    assert ["roombots.planning.x", "roombots.planning.y"] in cycles  # relative imports resolved
    assert ["db.store", "server.app"] in cycles
    assert any("roombots.model.grid" in c and "roombots.clouds.api" in c for c in cycles)
