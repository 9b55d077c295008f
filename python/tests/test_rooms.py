"""The package's modules import each other in one direction (as tests/e2e/rooms.rs checks the Rust
crates'): no module reaches back to itself, counting every import that runs, deferred ones inside
functions too. An import only for annotations (under ``if TYPE_CHECKING:``) runs never and is no
arrow."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "src" / "s2gate"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def runtime_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:``."""
    pending = [tree]
    while pending:
        node = pending.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            pending.extend(node.orelse)
            continue
        yield node
        pending.extend(ast.iter_child_nodes(node))


def imports() -> dict:
    """Each module of the package and the package's modules it imports."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in runtime_nodes(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                named = [f"{base}.{alias.name}" for alias in node.names]
                # `from . import x` names modules (a package's own `__init__` always runs first,
                # for every submodule: no arrow); `from .x import y`, module x's names.
                targets = [t for t in named if t in modules] if node.module is None else named
            for target in targets:
                # The longest known module the name starts with: `s2gate.spec.job_dict` is `s2gate.spec`.
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    found.add(target)
        graph[name] = found
    return graph


def cycle_from(graph: dict, path: list):
    for nxt in sorted(graph.get(path[-1], ())):
        if nxt == path[0]:
            return path + [nxt]
        if nxt not in path:
            found = cycle_from(graph, path + [nxt])
            if found:
                return found
    return None


def test_no_module_of_the_package_imports_itself_back():
    graph = imports()
    assert len(graph) >= 15, graph
    # The scan sees real edges, deferred ones too.
    assert "s2gate.spec" in graph["s2gate.lab"] and "s2gate.plots" in graph["s2gate.result"], graph
    circles = {" → ".join(c) for c in (cycle_from(graph, [m]) for m in graph) if c}
    assert not circles, "import circles:\n" + "\n".join(sorted(circles))
