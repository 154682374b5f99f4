"""`build` on a real sample session (the first 4 s of sample_sessions/jump_rope) with its own
skeleton BVH, cut so that the offset is known: the BVH starting 37 frames into the capture,
or the capture starting 25 frames into the BVH.

What this guards: the sample's BVH is in metres while the capture is in millimetres, the
character set is whatever the tracker makes of un-indexed fragments, and Blender's importer
starts the BVH on frame 1. The offset must come out to the frame; the residual must be the
known distance of the nearest skin marker from each end joint (core.synth.skeleton.MARKERS,
worked out here from the marker offsets), and that distance must stay constant.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_sessions"
SCENARIO = "jump_rope"
N_FRAMES = 480  # 4 s at 120 fps: the idle stretch (init frame 60) and a few turns of the rope
END_JOINTS = ("LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftToe", "RightToe")


def readme_rope_names(scenario: str) -> list[str]:
    """The rope fragment names at the idle frame, from sample_sessions/README.md's table."""
    for line in (SAMPLES / "README.md").read_text(encoding="utf-8").splitlines():
        if line.startswith(f"| {scenario} |"):
            return re.findall(r"`([^`]+)`", line)
    raise AssertionError(f"{scenario} is not in sample_sessions/README.md")


def cut_bvh(src: Path, dst: Path, first: int, count: int) -> None:
    """Write the BVH's motion frames first .. first + count - 1 to `dst` (hierarchy unchanged)."""
    lines = src.read_text(encoding="utf-8").splitlines()
    at = next(i for i, line in enumerate(lines) if line.lower().startswith("frame time"))
    motion = [line for line in lines[at + 1:] if line.strip()][first:first + count]
    header = [f"Frames: {len(motion)}" if line.lower().startswith("frames:") else line for line in lines[:at + 1]]
    dst.write_text("\n".join(header + motion) + "\n", encoding="utf-8")


def cut_session(src: Path, dst: Path, first: int, count: int) -> None:
    """Write capture frames first .. first + count - 1 of `src` (frame numbers and fragment names kept)."""
    from ropemocap_addon.core import formats
    from ropemocap_addon.core.session import Session

    session = formats.read(src)
    dense, names = session.to_dense()
    part = slice(first, first + count)
    formats.write(Session.from_dense(dense[part], names=names, frame_numbers=session.frame_numbers[part],
                                     fps=session.fps, units=session.units, up_axis=session.up_axis), dst)


def nearest_marker_distance_m(joint: str) -> float:
    """The distance from `joint` to the nearest body marker rigidly placed on it (metres)."""
    from ropemocap_addon.core.synth.skeleton import MARKERS

    return min(float(np.linalg.norm(offset)) for _, on, offset in MARKERS if on == joint)


@pytest.mark.slow
@pytest.mark.parametrize("bvh_first, capture_first", [(37, 0), (0, 25)])
def test_sample_skeleton_offset_found_to_the_frame(tmp_path, bvh_first, capture_first):
    import bpy

    capture = tmp_path / f"{SCENARIO}.csv"
    cut_session(SAMPLES / f"{SCENARIO}.csv", capture, capture_first, N_FRAMES)
    bvh = tmp_path / f"{SCENARIO}.bvh"
    cut_bvh(SAMPLES / f"{SCENARIO}.bvh", bvh, bvh_first, N_FRAMES)
    out = tmp_path / "take.blend"
    proc = subprocess.run([sys.executable, "-m", "ropemocap_addon", "build", str(capture), "--out", str(out),
                           "--skeleton", str(bvh), "--init-frame", "60",
                           "--select-ids", *readme_rope_names(SCENARIO)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "BVH unit m " in proc.stdout, proc.stdout  # metres, though the capture is in millimetres

    bpy.ops.wm.open_mainfile(filepath=str(out))
    (arm,) = [ob for ob in bpy.data.objects if ob.get("ropemocap_role") == "skeleton"]
    # BVH frame 0 is sample frame bvh_first; capture index 0 is sample frame capture_first
    assert arm["ropemocap_offset"] == bvh_first - capture_first
    joints = [j.split(" -> ")[0] for j in arm["ropemocap_matches"].split("; ")]
    assert sorted(joints) == sorted(END_JOINTS)
    expected = np.mean([nearest_marker_distance_m(j) for j in joints])  # 32.8 mm
    assert arm["ropemocap_residual_m"] == pytest.approx(expected, abs=2e-3)
    assert arm["ropemocap_spread_m"] < 2e-3  # a rigid marker: the distance barely varies
    # the armature is in metres: the left hand bone is a real hand's size, not a thousandth of it
    assert 0.03 < arm.data.bones["LeftHand"].length < 0.3
    bpy.ops.wm.read_homefile(use_empty=True)
