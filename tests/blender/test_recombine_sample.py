"""`build` on real sample sessions (the first 4 s of sample_sessions/jump_rope and ribbon_swing)
with their own skeleton BVH, cut so that the offset is known: the BVH starting 37 frames into
the capture, or the capture starting 25 frames into the BVH.

What this guards: the sample's BVH is in metres while the capture is in millimetres, the
character set is whatever the tracker makes of un-indexed fragments, and Blender's importer
starts the BVH on frame 1. The offset must come out to the frame; the residual must be the
known distance of the nearest skin marker from each end joint (core.synth.skeleton.MARKERS,
worked out here from the marker offsets), and that distance must stay constant.

Rope ends: exactly the ends the generator pinned to a hand (its truth's "holders") are
held by that hand bone: both jump rope ends (on 12 cm handles, the end marker 5 to 25 cm
from the wrist), only the held end of the ribbon (its free end is never attached). A held
end of the rope is, at every frame, within 1 cm of where the generator's hand holds it
(the grip it pinned the rope to), and follows the armature when the armature moves.

Names: the character trajectories are named after the bone they ride, and that bone is the
joint the generator fixed the marker to (core.synth.skeleton.MARKERS).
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


def held_ends(scenario: str) -> dict[int, str]:
    """{rope end (0 = first trace, 1 = last): hand bone} for the ends the generator pinned to a hand."""
    from ropemocap_addon.core.synth import Truth

    holders = Truth.load(SAMPLES / f"{scenario}.truth.npz").metadata["holders"]  # e.g. {"end0": "RightHand"}
    out = {}
    for end, holder in holders.items():
        hand = next((word for word in holder.replace(",", " ").split() if word.endswith("Hand")), None)
        if hand is not None:
            out[int(end[-1])] = hand
    return out


def nearest_marker_distance_m(joint: str) -> float:
    """The distance from `joint` to the nearest body marker rigidly placed on it (metres)."""
    from ropemocap_addon.core.synth.skeleton import MARKERS

    return min(float(np.linalg.norm(offset)) for _, on, offset in MARKERS if on == joint)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, bvh_first, capture_first", [("jump_rope", 37, 0), ("ribbon_swing", 0, 25)])
def test_sample_skeleton_aligned_and_rope_ends_attached(tmp_path, scenario, bvh_first, capture_first):
    import bpy

    capture = tmp_path / f"{scenario}.csv"
    cut_session(SAMPLES / f"{scenario}.csv", capture, capture_first, N_FRAMES)
    bvh = tmp_path / f"{scenario}.bvh"
    cut_bvh(SAMPLES / f"{scenario}.bvh", bvh, bvh_first, N_FRAMES)
    out = tmp_path / "take.blend"
    proc = subprocess.run([sys.executable, "-m", "ropemocap_addon", "build", str(capture), "--out", str(out),
                           "--skeleton", str(bvh), "--init-frame", "60",
                           "--select-ids", *readme_rope_names(scenario)],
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

    from ropemocap_addon.blender import recombine
    from ropemocap_addon.core import units
    from ropemocap_addon.core.synth import Truth
    from ropemocap_addon.core.synth.scenarios import HANDLE_OFFSETS
    from ropemocap_addon.core.synth.skeleton import GRIP_OFFSETS, MARKERS, attach

    truth = Truth.load(SAMPLES / f"{scenario}.truth.npz")
    rot, pos = truth.skeleton.world()
    part = slice(capture_first, capture_first + N_FRAMES)  # capture index k = sample frame capture_first + k
    ends = {e: bpy.data.objects[f"{scenario} Rope End {side}"] for e, side in ((0, "A"), (1, "B"))}
    attached = {e: end.constraints["Hold"].target.parent_bone for e, end in ends.items() if "Hold" in end.constraints}
    assert attached == held_ends(scenario)
    offsets = HANDLE_OFFSETS if scenario == "jump_rope" else GRIP_OFFSETS
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def where(end, frame):
        scene.frame_set(frame)
        return np.array(end.evaluated_get(depsgraph).matrix_world.translation)

    first, last = recombine.action_frame_range(arm)  # the frames the cut skeleton has (ribbon: not the last 25)
    frames = np.arange(max(first, scene.frame_start), min(last, scene.frame_end) + 1)
    for e, hand in attached.items():
        grip = units.file_to_blender(attach(rot, pos, hand, offsets[hand])[part], "m", "Y")  # the truth's pin
        off = np.array([np.linalg.norm(where(ends[e], f) - grip[f - scene.frame_start]) for f in frames])
        assert off.max() < 0.01, (e, hand, off.max())  # every frame: within 1 cm of where the hand holds it
    end = ends[min(attached)]
    frame = scene.frame_start + 300
    held_at = where(end, frame)
    arm.location.x += 0.5
    np.testing.assert_allclose(where(end, frame), held_at + [0.5, 0.0, 0.0], atol=1e-3)  # it follows the armature
    arm.location.x -= 0.5

    # the character markers: named after the joint the generator fixed each to
    true_joint = [joint for _, joint, _ in MARKERS]
    body = units.file_to_blender(truth.character[part], truth.units, truth.up_axis)
    markers = [ob for ob in bpy.data.objects if ob.get("ropemocap_role") == "character_marker"]
    samples = range(0, N_FRAMES, 40)
    seen = {ob.name: [] for ob in markers}  # the true marker nearest each trajectory, where it is shown
    for k in samples:
        scene.frame_set(scene.frame_start + k)
        for ob in markers:
            if not ob.hide_viewport:
                seen[ob.name].append(int(np.nanargmin(np.linalg.norm(body[k] - ob.matrix_world.translation, axis=1))))
    lasting = [ob for ob in markers if len(seen[ob.name]) >= 0.8 * len(samples)]  # not a fragment of a second
    named = [ob for ob in markers if "ropemocap_bone" in ob]
    assert len(lasting) >= 30 and all("ropemocap_bone" in ob for ob in lasting)
    right = 0
    for ob in named:
        assert ob.name.split(".")[0] == ob["ropemocap_bone"]
    for ob in lasting:
        votes = seen[ob.name]
        right += true_joint[max(set(votes), key=votes.count)] == ob["ropemocap_bone"]
    # (in 4 s of the ribbon the legs never bend: a thigh marker rides the hips, and the idle hand
    # beside it, as rigidly as its thigh; which wins is then the body's geometry: 34 of 39 right)
    assert right >= 0.85 * len(lasting), f"{right} of {len(lasting)} named after their own joint"
    bpy.ops.wm.read_homefile(use_empty=True)
