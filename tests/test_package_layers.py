"""The packages of ``imengine_core`` form layers: each imports only from the layers below it.

Read from the source with ``ast`` (function-local and relative imports included), so a lazy
import cannot hide an upward dependency. ``docs/architecture.md`` draws the same layers.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_layers import CORE, _imports_of, module_name

# Bottom to top. Packages of one layer may not import each other.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "blas", "atomic", "_autoload", "geometry"),
    ("assets",),
    ("edit",),
    ("manifest",),
    ("sim",),
    ("robots",),
    ("perception", "physics"),
    ("trajectory",),
    ("dataset",),
    ("sealed",),
    ("simulated",),
    ("backends",),
    ("evaluation",),
)
LEVEL = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}
MAX_LINES = 500


def _package(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "imengine_core":
        return None
    return parts[1] if len(parts) > 1 else "(root)"


def _core_files() -> list[Path]:
    return sorted(p for p in CORE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_package_has_a_layer():
    packages = {_package(module_name(p)) for p in _core_files()} - {"(root)"}
    assert sorted(packages - set(LEVEL)) == []


def test_no_package_imports_from_its_own_layer_or_above():
    bad = []
    for path in _core_files():
        mine = _package(module_name(path))
        if mine not in LEVEL:
            continue
        for name in _imports_of(path):
            other = _package(name)
            if other in (None, "(root)", mine):
                continue
            if other in LEVEL and LEVEL[other] >= LEVEL[mine]:
                bad.append(f"{path.relative_to(CORE.parent)}: {mine} -> {other}")
    assert sorted(set(bad)) == []


def test_no_module_is_longer_than_the_limit():
    long = [f"{p.relative_to(CORE.parent)}: {n}" for p in _core_files()
            if (n := len(p.read_text().splitlines())) > MAX_LINES]
    assert long == []


@pytest.mark.parametrize("pkg", ["tasks", "flows"])
def test_the_core_never_imports_the_orchestration(pkg):
    hits = [str(p.relative_to(CORE.parent)) for p in _core_files()
            if any(n == pkg or n.startswith(pkg + ".") or n.startswith("prefect") for n in _imports_of(p))]
    assert hits == []


def _module_scope_imports(path: Path) -> set[str]:
    """Modules imported at module scope (what runs on import; function-local imports excluded)."""
    import ast

    module = module_name(path)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    out: set[str] = set()
    tree = ast.parse(path.read_text())
    for node in tree.body:
        nodes = [node]
        if isinstance(node, ast.If):  # ``if TYPE_CHECKING:`` blocks do not run
            continue
        for n in nodes:
            if isinstance(n, ast.Import):
                out.update(a.name for a in n.names)
            elif isinstance(n, ast.ImportFrom):
                base = package[: len(package) - (n.level - 1)] if n.level > 1 else package
                base_name = ".".join(base + ([n.module] if n.module else [])) if n.level else (n.module or "")
                out.add(base_name)
                out.update(f"{base_name}.{a.name}" for a in n.names)
    return out


def test_no_import_cycle_between_modules():
    files = {module_name(p): p for p in _core_files()}
    graph = {m: sorted(n for n in _module_scope_imports(p) if n in files and n != m) for m, p in files.items()}
    # A package's __init__ importing its own submodules (registration) is not a cycle of concern.
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for n in graph[m]:
            if state.get(n) == 1 and not m.startswith(n + "."):
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert cycles == []
