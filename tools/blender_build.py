"""Run `build` inside a Blender binary, headless.

    blender --background --python tools/blender_build.py -- SESSION --out OUT.blend [build options]
    blender --background --python tools/blender_build.py -- --jobs 2 TAKES_DIR --out OUT_DIR

Everything after ``--`` is what ``python -m ropemocap_addon build`` takes (see
``python -m ropemocap_addon build --help``). The repository is put on
sys.path, so the same code runs as with Python's bpy module; Blender exits
with the command's exit code (0 when every take was built).
"""

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from ropemocap_addon.core import cli  # noqa: E402  (needs the path above)


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    return cli.main(["build", *argv])


if __name__ == "__main__":
    sys.exit(main())
