"""The real-window tier: Blender 4.3.2 (Debian trixie, in a chroot) on Xvfb, driven by real X events.

Runs only with ROPEMOCAP_GUI_TESTS=1 (`./dev test --gui`); it needs root (debootstrap, chroot,
mount) and, the first time, network to the Debian mirror (the root is cached under
~/.cache/ropemocap/trixie-root). When the root cannot be made it is SKIPPED with the reason,
never passed.

What happens (tests/gui/harness.sh -> driver.py in the root -> blender_scenario.py in Blender):
the extension zip built by `python -m ropemocap_addon package` is installed with
`blender --command extension install-file -e`; Blender starts with a window; xdotool clicks the
splash away; the scenario imports the sample session, goes to the idle frame and picks the
orthographic axis view in which the rope's empties are farthest from the body's; it writes
the lasso polygon (the empties' projected positions from `location_3d_to_region_2d`, made
window pixels with the region's offsets, hull buffered by 14 px) and xdotool draws it with a
real ctrl + right-drag. The selection that lasso made is read back inside Blender. The panel's
buttons are then *invoked from a timer* after the real lasso (their operators, with a context
override onto the 3D view), not clicked: Blender's Python API does not expose where a button
is drawn, so clicking them would mean guessing pixels. The sidebar tab is opened with a real
click and checked through `region.active_panel_category`.

Checks (all made inside Blender and written to result.json): the lasso selected exactly the
rope's fragments visible at that frame; the result collections and the rope curve exist and
the curve moves between frames; no Python error in Blender's log. Screenshots land in
tests/gui/out/ (gitignored).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"
SKIP_EXIT = 77

pytestmark = [
    pytest.mark.gui,
    pytest.mark.skipif(os.environ.get("ROPEMOCAP_GUI_TESTS") != "1",
                       reason="the real-window tier runs with ROPEMOCAP_GUI_TESTS=1 (./dev test --gui)"),
]


def run_harness(scenario: str) -> dict:
    env = dict(os.environ, ROPEMOCAP_GUI_SCENARIO=scenario, ROPEMOCAP_GUI_OUT=str(OUT / scenario))
    proc = subprocess.run(["bash", str(HERE / "harness.sh"), "run"], env=env, capture_output=True, text=True,
                          timeout=1800)
    output = (proc.stdout + proc.stderr)[-6000:]
    if proc.returncode == SKIP_EXIT:
        reason = (OUT / scenario / "skip_reason.txt")
        pytest.skip(reason.read_text().strip() if reason.exists() else output.strip().splitlines()[-1])
    verdict_path = OUT / scenario / "verdict.json"
    assert verdict_path.exists(), f"the harness wrote no verdict (exit {proc.returncode}):\n{output}"
    verdict = json.loads(verdict_path.read_text())
    assert verdict["passed"], "\n".join(verdict["failures"]) + "\n--- harness output ---\n" + output
    assert proc.returncode == 0, output
    return verdict


def test_lasso_on_plain_empties():
    """The harness alone: a real lasso around 10 of 16 empties selects exactly those 10."""
    verdict = run_harness("empties")
    names = {c["name"] for c in verdict["checks"] if c["ok"]}
    assert "real lasso selects exactly the rope empties" in names


def test_animator_path_through_the_addon():
    """Import, real lasso on the rope at the idle frame, set rope, track: curve and collections exist and move."""
    verdict = run_harness("addon")
    names = {c["name"] for c in verdict["checks"] if c["ok"]}
    assert "real lasso selects exactly the rope's fragments at the idle frame" in names
    assert "rope curve moves between frames" in names
