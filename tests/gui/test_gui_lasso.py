"""The real-window tier: Blender 4.3.2 (Debian trixie, in a chroot) on Xvfb, driven by real X events.

Runs only with ROPEMOCAP_GUI_TESTS=1 (`./dev test --gui`); it needs root (debootstrap, chroot,
mount) and, the first time, network to the Debian mirror (the root is cached under
~/.cache/ropemocap/trixie-root). When the root cannot be made it is SKIPPED with the reason,
never passed.

What happens (tests/gui/harness.sh -> driver.py in the root -> blender_scenario.py in Blender):
the extension zip built by `python -m ropemocap_addon package` is installed with
`blender --command extension install-file -e` (no --factory-startup: it ignores user extensions);
Blender starts with a window; xdotool clicks the splash away; the scenario imports
sample_sessions/jump_rope.csv (its .truth.npz names the rope's fragments at the idle frame),
opens the sidebar's Rope Mocap tab with real ctrl + wheel events on the tab strip, goes to the
idle frame, deselects with a real Alt+A, and picks the orthographic axis view and lasso
polygons in which the rope's empties are enclosed and the body's are not: the empties'
projected positions (`location_3d_to_region_2d`, made window pixels with the region's
offsets), enclosed by one buffered hull where that suffices, else by concave pieces
(lasso_geometry.py). xdotool draws each polygon with a real ctrl + right-drag, one vertex
per pass of Blender's event loop. The selection those lassos made is read back inside Blender.

The panel's buttons (Set Rope Markers from Selection, Track Rope) are then *invoked from a
timer* after the real lasso, with a context override onto the 3D view (Track Rope with
INVOKE_DEFAULT, so it runs modal with its worker thread as from the button), not clicked:
Blender's Python API does not say where a button is drawn, so clicking one would mean
guessing pixels.

Checks (made inside Blender, written to result.json, gathered by the driver into verdict.json):
the lasso selected exactly the rope's fragments visible at the idle frame; the markers were
stored; tracking finished; the panel's numbers (invented %, longest gap, character trajectories) are
those of the tracker run again on the same selection; Track Rope removed the raw empties and the
panel's Raw Markers toggle brings them back; the result collections, trace empties and one rope
object exist; the rope and the traces move between frames; the curve runs along the rope (no segment longer than
1.5x the true neighbour spacing); a swap of two traces made in the stored result is fixed with a real click, a
real shift-click and Swap Traces, and a real click on a trace's bar in the gap view (a Dope Sheet) goes to that
frame; no Python error in Blender's log. Screenshots land in
tests/gui/out/<scenario>/ (gitignored); ROPEMOCAP_GUI_DOCS=1 copies three to docs/.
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
    assert "rope curve runs along the rope at the idle frame" in names
    assert "Swap Traces gives the traces back their own markers" in names
    assert "a real click on a trace's bar in the gap view goes to that frame" in names


def test_blender_binary_builds_a_take_headless():
    """The README's `blender --background --python tools/blender_build.py -- SESSION ...` with a real
    Blender binary (4.3.2, the root's): import, auto-detected rope, track, skeleton aligned, .blend saved."""
    scenario = "binary-build"
    env = dict(os.environ, ROPEMOCAP_GUI_SCENARIO=scenario, ROPEMOCAP_GUI_OUT=str(OUT / scenario))
    proc = subprocess.run(["bash", str(HERE / "harness.sh"), "run"], env=env, capture_output=True, text=True,
                          timeout=1800)
    if proc.returncode == SKIP_EXIT:
        pytest.skip((OUT / scenario / "skip_reason.txt").read_text().strip())
    log_path = OUT / scenario / "build.log"
    log = log_path.read_text() if log_path.exists() else proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert (OUT / scenario / "jump_rope.blend").stat().st_size > 100_000
    summary = [line for line in log.splitlines() if "rope traces" in line]
    assert summary and "14 rope traces" in summary[-1], log
    assert "offset 0 capture frames (found)" in log, log
    assert "Traceback" not in log, log
