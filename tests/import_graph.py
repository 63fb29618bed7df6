"""The import graph of ``pepperlift/`` and ``stages/``, read from the source by AST (nothing is executed).

Every ``import`` statement counts, also those inside functions (a lazy import still runs when the stage
does). Used by ``test_dvc_deps.py`` (DVC deps match the imports) and ``test_layers.py`` (no circle).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def module_path(name: str, root: Path = ROOT) -> Path | None:
    """The repository file of an importable name (``pepperlift.x`` or a stage script), else None."""
    parts = name.split(".")
    if parts[0] == "pepperlift":
        base = root.joinpath(*parts)
        for candidate in (base.with_suffix(".py"), base / "__init__.py"):
            if candidate.is_file():
                return candidate
        return None
    if len(parts) == 1 and (root / "stages" / f"{name}.py").is_file():  # stages import each other by name
        return root / "stages" / f"{name}.py"
    return None


def direct_imports(path: Path, root: Path = ROOT) -> set[Path]:
    """Repository files that ``path`` imports directly."""
    found: set[Path] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        for name in names:
            target = module_path(name, root)
            if target is not None and target != path and target.name != "__init__.py":
                found.add(target)
    return found


def closure(path: Path, root: Path = ROOT) -> set[Path]:
    """``path`` and every repository file it imports, directly or not."""
    seen: set[Path] = set()
    todo = [path]
    while todo:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        todo.extend(direct_imports(current, root) - seen)
    return seen


def cycles(files: list[Path], root: Path = ROOT) -> list[list[str]]:
    """Strongly connected groups of more than one file (import circles), as sorted relative names."""
    graph = {f: direct_imports(f, root) for f in files}
    index: dict[Path, int] = {}
    low: dict[Path, int] = {}
    stack: list[Path] = []
    on_stack: set[Path] = set()
    groups: list[list[str]] = []

    def visit(node: Path) -> None:  # Tarjan's algorithm
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in graph:
                continue
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = []
            while True:
                item = stack.pop()
                on_stack.discard(item)
                group.append(item)
                if item == node:
                    break
            if len(group) > 1:
                groups.append(sorted(str(p.relative_to(root)) for p in group))

    for f in files:
        if f not in index:
            visit(f)
    return groups
