"""`package [--out dist]`: build dist/ropemocap-<version>.zip with Blender's own extension builder.

The zip's root is the extension: ``__init__.py``, ``blender_manifest.toml``
(copied from the repository's top level), ``wheels/`` and the rest of the
``ropemocap_addon`` package. We do not write the zip ourselves: Blender's
builder (``bl_pkg/cli/blender_ext.py``, shipped inside the bpy wheel) builds it
and then validates it against Blender's list of tags, so what we ship is what
Blender's "Install from Disk" accepts. The builder is plain CPython; it runs in
a subprocess with this same interpreter, and bpy is never imported here.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from ..errors import CommandError

#: The package directory (ropemocap_addon/) and the repository root above it.
PACKAGE_DIR = Path(__file__).resolve().parents[2]
REPO_ROOT = PACKAGE_DIR.parent
MANIFEST_NAME = "blender_manifest.toml"

#: Names never copied into the staged package (caches, editor and OS litter).
IGNORED_NAMES = ("__pycache__", "*.pyc", "*.pyo", ".*", "*~", "*.orig", "*.rej")


def add_arguments(parser):
    parser.add_argument("--out", default="dist", metavar="DIR",
                        help="folder for the zip (created if missing; default: dist)")
    parser.add_argument("--builder", default=None, metavar="BLENDER_EXT_PY",
                        help="path to Blender's bl_pkg/cli/blender_ext.py (default: the one inside the installed bpy)")


def run(args) -> int:
    zip_path = build_package(Path(args.out), builder=Path(args.builder) if args.builder else None)
    print(zip_path)
    return 0


def find_builder() -> tuple[Path, Path]:
    """Locate Blender's extension builder and its tags list inside the installed bpy wheel.

    Returns ``(blender_ext.py, tags.py)``. The version folder (``bpy/5.0``,
    ``bpy/4.2``, ...) is found by glob so any bpy wheel works. Raises
    CommandError with what to do when bpy is not installed.
    """
    spec = importlib.util.find_spec("bpy")  # locates bpy without importing (and starting) Blender
    if spec is None or not spec.submodule_search_locations:
        raise CommandError(
            "building the extension needs Blender's builder, which ships in the bpy wheel, and this Python "
            f"({sys.executable}) has no bpy: run './dev package' (makes .venv/ with bpy==5.0.1), "
            "or pass --builder PATH/TO/bl_pkg/cli/blender_ext.py")
    for bpy_dir in map(Path, spec.submodule_search_locations):
        builders = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if builders:
            builder = builders[-1]
            return builder, tags_for(builder)
    raise CommandError(f"bpy is installed in {spec.submodule_search_locations[0]} but has no "
                       "scripts/addons_core/bl_pkg/cli/blender_ext.py: reinstall it (./dev setup)")


def tags_for(builder: Path) -> Path:
    """The tags list that belongs to a builder at <ver>/scripts/addons_core/bl_pkg/cli/blender_ext.py."""
    scripts = builder.parents[3]
    tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    if not tags.is_file():
        raise CommandError(f"Blender's tags list is missing next to the builder: {tags} (reinstall bpy: ./dev setup)")
    return tags


def read_version(manifest: Path) -> tuple[str, str]:
    """(id, version) from the manifest, with a clear error when it cannot be read."""
    try:
        data = tomllib.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CommandError(f"{manifest}: the extension manifest is missing") from None
    except tomllib.TOMLDecodeError as exc:
        raise CommandError(f"{manifest}: not valid TOML ({exc})") from None
    try:
        return str(data["id"]), str(data["version"])
    except KeyError as exc:
        raise CommandError(f"{manifest}: missing required field {exc.args[0]!r}") from None


def stage(stage_dir: Path, package_dir: Path = PACKAGE_DIR, manifest: Path | None = None) -> Path:
    """Copy the package and the manifest into stage_dir/ropemocap (the future zip root) and return it."""
    manifest = manifest or package_dir.parent / MANIFEST_NAME
    root = stage_dir / "ropemocap"
    shutil.copytree(package_dir, root, ignore=shutil.ignore_patterns(*IGNORED_NAMES))
    shutil.copy2(manifest, root / MANIFEST_NAME)
    return root


def _run_builder(builder: Path, *arguments: str) -> str:
    proc = subprocess.run([sys.executable, str(builder), *arguments], capture_output=True, text=True)
    output = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        last = output.splitlines()[-1] if output else f"exit code {proc.returncode}"
        raise CommandError(f"Blender's extension builder refused the package ({arguments[0]}): {last}\n{output}")
    return output


def build_package(out_dir: Path, builder: Path | None = None, package_dir: Path = PACKAGE_DIR) -> Path:
    """Stage, build and validate the extension; return the zip's path (out_dir/<id>-<version>.zip)."""
    manifest = package_dir.parent / MANIFEST_NAME
    ext_id, version = read_version(manifest)
    if builder is None:
        builder, tags = find_builder()
    else:
        if not builder.is_file():
            raise CommandError(f"--builder {builder}: no such file")
        tags = tags_for(builder)
    out_dir.mkdir(parents=True, exist_ok=True)
    zip_path = out_dir.resolve() / f"{ext_id}-{version}.zip"
    with tempfile.TemporaryDirectory(prefix="ropemocap-stage-") as tmp:
        root = stage(Path(tmp), package_dir, manifest)
        zip_path.unlink(missing_ok=True)  # a stale zip must not pass for a fresh build
        _run_builder(builder, "build", "--source-dir", str(root), "--output-dir", str(zip_path.parent),
                     "--valid-tags", str(tags))
    if not zip_path.is_file():
        raise CommandError(f"Blender's builder finished but wrote no {zip_path}")
    _run_builder(builder, "validate", str(zip_path), "--valid-tags", str(tags))
    return zip_path
