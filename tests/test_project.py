"""Project-wide rules that every change must keep."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "ropemocap_addon" / "core"
FORBIDDEN_IN_CORE = {"bpy", "mathutils", "bpy_extras", "gpu", "blf", "scipy", "pandas", "numba"}


def imported_top_level_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_the_scanner_sees_imports_inside_functions(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    import bpy\n    from mathutils import Vector\n")
    assert imported_top_level_modules(probe) == {"bpy", "mathutils"}


# Benchmarks may use the dev tools (pandas, scipy, pycpd) that Blender does not ship;
# everything else in the core must run inside Blender with numpy and the bundled c3d wheel.
BENCH_MAY_USE = {"scipy", "pandas"}


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_never_imports_blender_or_dev_only_packages(path):
    forbidden = FORBIDDEN_IN_CORE - (BENCH_MAY_USE if "bench" in path.parts else set())
    assert not (imported_top_level_modules(path) & forbidden)


def test_core_imports_without_bpy():
    """The core and the CLI load in a Python where bpy cannot be imported at all."""
    code = (
        "import sys; sys.modules['bpy'] = None; sys.modules['mathutils'] = None\n"
        "import importlib, pkgutil, ropemocap_addon.core as core\n"
        "for m in pkgutil.walk_packages(core.__path__, 'ropemocap_addon.core.'):\n"
        "    if '.bench.' not in m.name: importlib.import_module(m.name)\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


@pytest.mark.skipif(shutil.which("ruff") is None and not (Path(sys.executable).parent / "ruff").exists(),
                    reason="ruff is a pinned dev dependency; not installed in this Python")
def test_ruff_is_clean():
    ruff = Path(sys.executable).parent / "ruff"
    result = subprocess.run([str(ruff) if ruff.exists() else "ruff", "check", "."], cwd=ROOT,
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
