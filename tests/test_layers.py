"""Import layering of ``imengine_core``, read from the source with ``ast`` (nothing is imported).

* perception, physics and trajectory never import the offline stand-ins
  (``imengine_core.simulated``), the sealed ground truth or the ground-truth side (``imengine_core.evaluation``),
  at module level or inside a function, absolutely or relatively;
* outside ``simulated`` and ``evaluation`` no core module imports the sealed ground truth
  (``imengine_core.sealed``: the editors' records and the edit's true-depth sidecar);
* the editor contract (``edit/protocol.py``) imports none of its backends nor the factory
  (``imengine_core/backends.py``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "imengine_core"
LOWER = ("perception", "physics", "trajectory")
FORBIDDEN_BELOW = ("imengine_core.simulated", "imengine_core.sealed", "imengine_core.evaluation")
SEALED = ("imengine_core.sealed",)
SEALED_READERS = ("simulated", "evaluation")


def module_name(path: Path) -> str:
    parts = path.relative_to(CORE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str, module: str, is_package: bool = False) -> set[str]:
    """Every module an import statement anywhere in ``source`` names (``from a import b`` gives
    ``a`` and ``a.b``; relative imports resolved against ``module``), plus the string argument
    of ``importlib.import_module`` calls."""
    package = module.split(".") if is_package else module.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
        elif (isinstance(node, ast.Call)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.add(node.args[0].value)
    return out


def _imports_of(path: Path) -> set[str]:
    return imported_modules(path.read_text(), module_name(path), path.name == "__init__.py")


def _hits(names: set[str], prefixes: tuple[str, ...]) -> list[str]:
    return sorted(n for n in names if any(n == p or n.startswith(p + ".") for p in prefixes))


def _modules(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (CORE / pkg).rglob("*.py"))


@pytest.mark.parametrize("package", LOWER)
def test_lower_layers_import_neither_simulated_nor_evaluation(package):
    files = _modules(package)
    assert files, f"no modules under imengine_core/{package}"
    bad = {str(f.relative_to(CORE.parent)): _hits(_imports_of(f), FORBIDDEN_BELOW) for f in files}
    assert not {k: v for k, v in bad.items() if v}


def test_only_simulated_and_evaluation_read_sealed_data():
    readers = {CORE / pkg for pkg in (*SEALED_READERS, "sealed")}
    bad = {}
    for f in sorted(CORE.rglob("*.py")):
        if any(r in f.parents for r in readers):
            continue
        hits = _hits(_imports_of(f), SEALED)
        if hits:
            bad[str(f.relative_to(CORE.parent))] = hits
    assert not bad


def test_editor_protocol_imports_no_backend():
    """protocol ← backends (edit/gemini.py, simulated/) ← factory (backends.py): the contract imports
    neither, nor any other editor module."""
    hits = _hits(_imports_of(CORE / "edit" / "protocol.py"),
                 ("imengine_core.edit", "imengine_core.simulated", "imengine_core.backends"))
    assert not hits


def test_the_parser_sees_local_and_relative_imports():
    src = (
        "import imengine_core.simulated.depth\n"
        "from ..sealed.record import read_record\n"
        "from .alignment import align_depth\n"
        "def f():\n"
        "    from .. import evaluation\n"
        "    import importlib\n"
        "    importlib.import_module('imengine_core.simulated.hand')\n"
    )
    names = imported_modules(src, "imengine_core.perception.goal")
    assert "imengine_core.perception.alignment" in names
    assert _hits(names, FORBIDDEN_BELOW) == [
        "imengine_core.evaluation", "imengine_core.sealed.record", "imengine_core.sealed.record.read_record",
        "imengine_core.simulated.depth", "imengine_core.simulated.hand",
    ]
    assert _hits({"imengine_core.sim", "imengine_core.simulatedx"}, FORBIDDEN_BELOW) == []
