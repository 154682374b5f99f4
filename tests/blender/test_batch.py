"""`build` end to end: a capture + its solved skeleton -> a .blend that reopens with the rope
curve, the character set and the aligned skeleton, animated; and a folder of takes in
parallel where one broken take is reported and does not stop the other.

The take is made here: the skeleton of test_recombine (a root, a left hand and a
right foot, BVH written by the test), markers on its joints (a few cm off, as on
skin), distractors, and a rope of 8 markers hanging from the left hand. The BVH
starts 12 capture frames into the take, so the offset to find is known.
"""

from __future__ import annotations

import csv
import importlib.util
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
N_FRAMES = 240
FPS = 120.0
TRIM = 12
ROPE = [f"Unlabeled {2000 + j}" for j in range(8)]


def motion():
    """The skeleton's root path and yaw, 4 times slower than test_recombine's (a rope that can be followed)."""
    from test_recombine import root_motion

    return root_motion(N_FRAMES, 4 * FPS)


def make_take(folder: Path, name: str = "take") -> tuple[Path, Path]:
    """Write folder/name.c3d (capture, cm, Y up) and folder/name.bvh (its skeleton, from TRIM on)."""
    from test_recombine import joint_world, write_bvh

    from ropemocap_addon.core import formats
    from ropemocap_addon.core.session import Session

    pos, yaw = motion()
    joints = joint_world(pos, yaw)  # (F, 3, 3) cm: root, left hand, right foot
    hand = joints[:, 1]
    t = np.arange(N_FRAMES) / FPS
    j = np.arange(len(ROPE))
    # the rope hangs from the fist (2 cm below the hand joint), 12 cm between markers, swaying a little
    sway = 3.0 * np.sin(2.0 * t)[:, None] * (j / len(ROPE))[None]
    rope = hand[:, None, :] + np.stack([sway, -2.0 - 12.0 * j[None].repeat(N_FRAMES, 0),
                                        0.5 * sway], axis=2)
    body = np.stack([joints[:, 0] + [0.0, 0.0, 8.0], hand + [3.0, 0.0, 0.0], joints[:, 2] + [0.0, 0.0, 4.0],
                     joints[:, 0] * [1, 0, 1] + [150.0, 0.0, 0.0], joints[:, 0] * [1, 0, 1] + [-150.0, 10.0, 60.0]],
                    axis=1)
    dense = np.concatenate([rope, body], axis=1).astype(np.float32)
    names = ROPE + [f"Unlabeled {3000 + k}" for k in range(body.shape[1])]
    capture = folder / f"{name}.c3d"
    formats.write(Session.from_dense(dense, names=names, fps=FPS, units="cm", up_axis="Y",
                                     frame_numbers=np.arange(N_FRAMES) + 1), capture)
    bvh = folder / f"{name}.bvh"
    write_bvh(bvh, pos[TRIM:], yaw[TRIM:], FPS)
    return capture, bvh


def build_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "ropemocap_addon", "build", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


SELECT = ["--select-ids", *ROPE, "--init-frame", "1"]


@pytest.mark.slow
def test_build_one_take_end_to_end(tmp_path):
    import bpy

    from ropemocap_addon.blender import anim_keys, render
    from ropemocap_addon.core import units

    capture, bvh = make_take(tmp_path)
    out = tmp_path / "out" / "take.blend"
    proc = build_cli(capture, "--out", out, "--skeleton", bvh, "--preview", tmp_path / "preview",
                     "--preview-at", "1", "100", "240", *SELECT)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "skeleton residual" in proc.stdout
    sheet = tmp_path / "preview" / "take_sheet.png"
    assert sorted(p.name for p in (tmp_path / "preview").glob("take_0*.png")) == [
        "take_00001.png", "take_00100.png", "take_00240.png"]  # capture frames 1, 100, 240 = scene frames
    h, w = render.PREVIEW_RESOLUTION[1], render.PREVIEW_RESOLUTION[0]
    assert render.read_image_pixels(sheet).shape == (2 * h + 3 * 4, 2 * w + 3 * 4, 4)

    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    objects = bpy.data.objects
    roles = {}
    for ob in objects:
        roles.setdefault(ob.get("ropemocap_role"), []).append(ob)
    # the rope, hooked to its traces and its two ends, drawn by its Geometry Nodes tube
    (curve,) = roles["rope_curve"]
    traces = sorted(roles["rope_trace"], key=lambda ob: ob["ropemocap_trace"])
    ends = sorted(roles["rope_end"], key=lambda ob: ob["ropemocap_end"])
    assert curve.type == 'MESH' and curve.modifiers["Rope"].type == 'NODES' and len(traces) >= 2
    assert [m.object.name for m in curve.modifiers if m.type == 'HOOK'] == [ob.name for ob in [ends[0], *traces,
                                                                                                ends[1]]]
    # the character set: the 5 body markers, animated
    assert len(roles["character_marker"]) == 5
    assert all(anim_keys.find_fcurve(ob, "location", 0) is not None for ob in roles["character_marker"])
    # the skeleton, aligned: BVH frame 0 is capture frame TRIM (scene frame 1 + TRIM)
    (arm,) = roles["skeleton"]
    assert arm.type == 'ARMATURE'
    assert arm["ropemocap_offset"] == pytest.approx(TRIM)
    # the hand marker sits 3 cm, the foot marker 4 cm off its joint: their mean, and constant
    assert arm["ropemocap_residual_m"] == pytest.approx(0.035, abs=1e-3)
    assert arm["ropemocap_spread_m"] < 1e-3
    from test_recombine import joint_world

    joints = joint_world(*motion())
    heads = []
    for k in (TRIM + 5, 150):
        scene.frame_set(1 + k)
        head = np.array(arm.matrix_world @ arm.pose.bones["LeftHand"].head)
        np.testing.assert_allclose(head, units.file_to_blender(joints[k, 1], "cm", "Y"), atol=1e-3)
        heads.append(head)
    assert np.linalg.norm(heads[0] - heads[1]) > 0.05  # animated
    # the rope's top end (past trace 0) follows the left hand
    top = ends[0]
    holds = [c for c in top.constraints if c.name == "Hold"]
    assert holds and holds[0].target.parent == arm and holds[0].target.parent_bone == "LeftHand"
    scene.frame_set(100)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    top_at = np.array(top.evaluated_get(depsgraph).matrix_world.translation)
    hand_at = units.file_to_blender(joints[99, 1], "cm", "Y")
    assert np.linalg.norm(top_at - hand_at) < 0.04
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.mark.slow
def test_batch_with_a_broken_take(tmp_path):
    takes = tmp_path / "takes"
    takes.mkdir()
    make_take(takes, "good")
    (takes / "broken.csv").write_text("Format Version,1.23\nthis is not a capture\n")
    out = tmp_path / "out"
    proc = build_cli("--jobs", "2", takes, "--out", out, *SELECT)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    with open(out / "summary.csv", newline="") as fh:
        rows = {row["take"]: row for row in csv.DictReader(fh)}
    assert set(rows) == {"good", "broken"}
    assert rows["good"]["status"] == "ok"
    assert int(rows["good"]["frames"]) == N_FRAMES and int(rows["good"]["traces"]) >= 2
    assert float(rows["good"]["residual_mm"]) == pytest.approx(35.0, abs=1.0)  # good.bvh beside it was used
    assert rows["broken"]["status"].startswith("failed: ") and "broken.csv" in rows["broken"]["status"]
    assert (out / "good.blend").is_file() and not (out / "broken.blend").exists()
    assert "broken" in proc.stderr and "1 of 2 takes failed" in proc.stderr
    for field in ("take", "frames", "traces", "invented %", "residual mm", "time s", "status"):
        assert field in proc.stdout  # the table printed at the end


@pytest.mark.slow
def test_build_argument_errors(tmp_path):
    proc = build_cli(tmp_path / "missing.c3d", "--out", tmp_path / "x.blend", "--select-auto")
    assert proc.returncode == 2 and "no such capture file" in proc.stderr and "Traceback" not in proc.stderr
    capture, _ = make_take(tmp_path)
    proc = build_cli(capture, "--out", tmp_path / "x.txt", *SELECT)
    assert proc.returncode == 2 and ".blend" in proc.stderr
    broken = tmp_path / "broken.csv"
    broken.write_text("not,a,capture\n")
    proc = build_cli(broken, "--out", tmp_path / "x.blend", *SELECT)  # a bad take, not a bad argument: 1
    assert proc.returncode == 1 and "broken.csv" in proc.stderr and "Traceback" not in proc.stderr


def test_blender_binary_script_runs_the_same_build(tmp_path):
    """tools/blender_build.py as Blender would run it (arguments after --), here with Python's bpy."""
    capture, _ = make_take(tmp_path)
    out = tmp_path / "via_script.blend"
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "blender_build.py"), "--", str(capture),
                           "--out", str(out), *SELECT], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()


@pytest.mark.slow
def test_build_synthetic_sample_with_its_skeleton(tmp_path):
    """The synthetic jump rope (core.synth) as a Motive CSV and its character's BVH starting 9 frames in."""
    import dataclasses

    import bpy

    from ropemocap_addon.core import formats
    from ropemocap_addon.core.synth import generate, write_bvh

    session, truth = generate("jump_rope", seed=2, seconds=2.0, units="mm")
    capture = tmp_path / "jump.csv"
    formats.write(session, capture)
    motion = truth.skeleton
    write_bvh(dataclasses.replace(motion, root_position=motion.root_position[9:],
                                  local_rotations=motion.local_rotations[9:]), tmp_path / "jump.bvh", units="mm")
    out = tmp_path / "jump.blend"
    proc = build_cli(capture, "--out", out, "--skeleton", tmp_path / "jump.bvh", "--init-frame", truth.idle_frame,
                     "--select-ids", *truth.rope_names_at_idle)
    assert proc.returncode == 0, proc.stderr
    bpy.ops.wm.open_mainfile(filepath=str(out))
    (arm,) = [ob for ob in bpy.data.objects if ob.get("ropemocap_role") == "skeleton"]
    assert arm["ropemocap_offset"] == 9
    assert arm["ropemocap_spread_m"] < 0.002  # tracked (fragmented) character trajectories, rigid on the bones
    assert 0.02 < arm["ropemocap_residual_m"] < 0.045  # skin markers 2.8-4.0 cm off the joint centres
    assert any(ob.get("ropemocap_role") == "rope_curve" for ob in bpy.data.objects)
    bpy.ops.wm.read_homefile(use_empty=True)


def test_character_paths_made_a_stretch_at_a_time_equal_the_whole_take_at_once(monkeypatch):
    """batch._character_markers builds the (G, C, 3) character paths a few thousand frames at a time (a
    ten-minute take's index arrays at once cost 180 MB): stretch boundaries, a trajectory that starts in
    a later stretch and missing frame numbers must give what one stretch gives."""
    from types import SimpleNamespace

    from ropemocap_addon.blender import batch
    from ropemocap_addon.blender.import_session import to_blender
    from ropemocap_addon.core.commands.export import character_dense
    from ropemocap_addon.core.session import Session

    rng = np.random.default_rng(5)
    counts = rng.integers(0, 6, size=40)  # (F,) points per frame, some frames empty
    offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    n = int(offsets[-1])
    frame_numbers = np.concatenate((np.arange(10, 30), np.arange(35, 55)))  # five frame numbers missing
    session = Session(points=rng.normal(0, 100, (n, 3)).astype(np.float32), offsets=offsets,
                      frame_numbers=frame_numbers, fps=120.0, units="mm", up_axis="Y")
    frame_of = np.repeat(np.arange(40), counts)
    # trajectory = slot within the frame, -2 (rope) and -1 (noise) mixed in; trajectory 7 only after frame 25
    point_track = (np.arange(n) - offsets[frame_of]).astype(np.int32)
    point_track[rng.random(n) < 0.2] = -2
    point_track[rng.random(n) < 0.1] = -1
    point_track[(frame_of > 25) & (point_track == 0)] = 7
    result = SimpleNamespace(point_track=point_track)
    options = {"units": "mm", "up_axis": "Y", "scale": 1.0}
    take = SimpleNamespace(name="T")

    whole, names = batch._character_markers(take, session, result, options)
    monkeypatch.setattr(batch, "CHARACTER_STRETCH", 7)
    stretched, names_stretched = batch._character_markers(take, session, result, options)

    expected = np.full((45, 8, 3), np.nan, dtype=np.float32)  # the grid: frame numbers 10 .. 54
    expected[frame_numbers - 10] = to_blender(character_dense(session, result), options)
    assert whole.shape == stretched.shape == (45, 8, 3)
    np.testing.assert_array_equal(stretched, expected)
    np.testing.assert_array_equal(whole, expected)
    assert names == names_stretched == [f"T Character {c:03d}" for c in range(1, 9)]
