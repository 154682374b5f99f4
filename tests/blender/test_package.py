"""The built extension zip installs into real Blender, registers its operators, and uninstalls cleanly.

`package` builds dist/ropemocap-<version>.zip with Blender's own builder and
validator; then a fresh Python (bpy needs a clean process: its user resources
folder is fixed at `import bpy`, and the extension system keeps state) installs it
with `bpy.ops.extensions.package_install_files`, the same operator as Preferences
▸ Get Extensions ▸ Install from Disk, into a temporary BLENDER_USER_RESOURCES.
The probe reports each step as JSON so a failure says which step broke and why.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from ropemocap_addon.core.commands import package
from ropemocap_addon.core.errors import CommandError

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy (Blender's builder ships in it)"),
]

REPO = Path(__file__).resolve().parents[2]
MANIFEST = tomllib.loads((REPO / "blender_manifest.toml").read_text(encoding="utf-8"))

#: Runs in a fresh interpreter: argv = [zip, user_resources, result.json].
PROBE = r'''
import importlib.abc, importlib.machinery, json, os, sys
zip_path, resources, result_path = sys.argv[1:4]
os.environ["BLENDER_USER_RESOURCES"] = resources   # must be set before bpy starts
result = {}

def save():
    with open(result_path, "w") as f:
        json.dump(result, f, indent=1)

class BundledOnly(importlib.abc.MetaPathFinder):
    """Resolve `c3d` only from the extension's own site-packages, never from the venv (which has c3d too)."""
    def find_spec(self, name, path=None, target=None):
        if name != "c3d":
            return None
        ours = [p for p in sys.path if p.startswith(resources)]
        spec = importlib.machinery.PathFinder.find_spec(name, ours)
        if spec is None:
            raise ImportError("c3d is not in the extension's site-packages " + repr(ours))
        return spec

sys.meta_path.insert(0, BundledOnly())
import bpy, addon_utils

def op_exists(idname):
    prefix, name = idname.split(".")
    try:
        getattr(getattr(bpy.ops, prefix), name).get_rna_type()
        return True
    except KeyError:
        return False

ext_id = result["ext_id"] = "ropemocap"
repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
module_name = "bl_ext.user_default." + ext_id
try:
    result["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True))
except RuntimeError as exc:  # the operator raises when the add-on's register() fails
    result["install"] = ["ERROR"]
    result["install_error"] = str(exc).strip()
result["install_dir"] = os.path.join(repo.directory, ext_id)
result["installed_files"] = sorted(os.listdir(result["install_dir"])) if os.path.isdir(result["install_dir"]) else []
result["enabled"] = module_name in bpy.context.preferences.addons
result["module_loaded"] = module_name in sys.modules
save()

# Every operator class that the add-on's own modules define and registered.
def all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from all_subclasses(sub)

ops = []
for cls in set(all_subclasses(bpy.types.Operator)):
    if cls.__module__.startswith(module_name) and getattr(cls, "is_registered", False):
        idname = cls.bl_idname
        if "_OT_" in idname:
            prefix, name = idname.split("_OT_", 1)
            idname = prefix.lower() + "." + name
        ops.append(idname)
result["operators"] = sorted(ops)
result["registered_after_install"] = {op: op_exists(op) for op in ops + ["ropemocap.import_session"]}
save()

try:
    import c3d
    result["c3d_file"] = c3d.__file__
except ImportError as exc:
    result["c3d_error"] = str(exc)
save()

result["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(repo_directory=repo.directory, pkg_id=ext_id))
result["enabled_after_uninstall"] = module_name in bpy.context.preferences.addons
result["registered_after_uninstall"] = {op: op_exists(op) for op in ops + ["ropemocap.import_session"]}
result["install_dir_exists_after"] = os.path.exists(result["install_dir"])
site = [p for p in sys.path if p.startswith(resources) and "site-packages" in p]
result["wheel_files_after"] = sorted(n for p in site if os.path.isdir(p) for n in os.listdir(p) if "c3d" in n)
result["done"] = True
save()
'''


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> Path:
    return package.build_package(tmp_path_factory.mktemp("dist"))


def test_zip_has_the_extension_at_its_root(built_zip):
    assert built_zip.name == f"{MANIFEST['id']}-{MANIFEST['version']}.zip"
    names = set(zipfile.ZipFile(built_zip).namelist())
    assert {"__init__.py", "blender_manifest.toml"} <= names
    for wheel in MANIFEST["wheels"]:
        assert wheel.removeprefix("./") in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    assert "core/session.py" in names and "core/commands/package.py" in names


def test_package_command_prints_the_zip(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ropemocap_addon", "package", "--out", str(tmp_path / "d")],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    printed = Path(proc.stdout.strip().splitlines()[-1])
    assert printed == (tmp_path / "d" / f"ropemocap-{MANIFEST['version']}.zip").resolve()
    assert printed.is_file()


def test_missing_builder_is_a_clear_error(tmp_path):
    with pytest.raises(CommandError, match="no such file"):
        package.build_package(tmp_path, builder=tmp_path / "nope" / "blender_ext.py")


def test_no_bpy_is_a_clear_error(tmp_path, monkeypatch):
    real_find_spec = importlib.util.find_spec

    def find_spec_without_bpy(name, *args):
        return None if name == "bpy" else real_find_spec(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec_without_bpy)
    with pytest.raises(CommandError, match=r"has no bpy: run './dev package'"):
        package.build_package(tmp_path)
    assert not list(tmp_path.iterdir())  # nothing half-built


def test_builder_rejects_an_invalid_manifest(tmp_path):
    """The validator really runs: a manifest with a tag outside Blender's list is refused."""
    fake_pkg = tmp_path / "repo" / "ropemocap_addon"
    fake_pkg.mkdir(parents=True)
    (fake_pkg / "__init__.py").write_text("def register(): pass\ndef unregister(): pass\n")
    text = (REPO / "blender_manifest.toml").read_text(encoding="utf-8")
    text = text.replace('tags = ["Animation", "Import-Export"]', 'tags = ["Mocap"]')
    text = text.replace('"./wheels/c3d-0.6.0-py3-none-any.whl",', "")
    assert 'tags = ["Mocap"]' in text
    (tmp_path / "repo" / "blender_manifest.toml").write_text(text)
    with pytest.raises(CommandError, match="Mocap"):
        package.build_package(tmp_path / "dist", package_dir=fake_pkg)


def test_zip_installs_registers_and_uninstalls(built_zip, tmp_path):
    resources = tmp_path / "user_resources"
    resources.mkdir()
    result_path = tmp_path / "probe.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the probe must not see the repo's package
    proc = subprocess.run([sys.executable, "-c", PROBE, str(built_zip), str(resources), str(result_path)],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=240)
    log = (proc.stdout + proc.stderr)[-4000:]
    assert result_path.is_file(), f"the probe died before installing:\n{log}"
    r = json.loads(result_path.read_text())

    assert r["install"] == ["FINISHED"], f"install/enable failed: {r.get('install_error')}\n{log}"
    assert "__init__.py" in r["installed_files"] and "blender_manifest.toml" in r["installed_files"]
    assert r["enabled"] and r["module_loaded"], f"installed but not enabled (register() failed?):\n{log}"
    assert r["operators"], f"the add-on registered no operator classes at all:\n{log}"
    assert "ropemocap.import_session" in r["operators"], r["operators"]
    missing = [op for op, ok in r["registered_after_install"].items() if not ok]
    assert not missing, f"operators not registered after install: {missing}\n{log}"
    assert "c3d_file" in r, f"bundled c3d wheel not importable: {r.get('c3d_error')}"
    assert r["c3d_file"].startswith(str(resources)), r["c3d_file"]

    assert r.get("done"), f"the probe stopped during uninstall:\n{log}"
    assert r["uninstall"] == ["FINISHED"], log
    assert not r["enabled_after_uninstall"]
    still = [op for op, ok in r["registered_after_uninstall"].items() if ok]
    assert not still, f"operators still registered after uninstall: {still}"
    assert not r["install_dir_exists_after"], f"{r['install_dir']} left behind"
    assert not r["wheel_files_after"], f"bundled wheel files left behind: {r['wheel_files_after']}"
