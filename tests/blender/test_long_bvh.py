"""blender.long_bvh: a BVH imported by Blender's importer a stretch at a time gives what one import gives.

The BVH here turns every joint through several whole turns on all three axes
(and its root in another rotation order), so the importer's Euler continuity
has to be carried across every stretch boundary: a stretch that started from
its own choice of angles would jump by a turn, or flip, at the boundary.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy
    from mathutils import Euler

    from ropemocap_addon.blender import anim_keys, long_bvh

JOINTS = (("Spine", "0.0 10.0 0.0", "Zrotation Xrotation Yrotation"),
          ("LeftHand", "-40.0 20.0 5.0", "Xrotation Yrotation Zrotation"),
          ("RightFoot", "10.0 -80.0 3.0", "Yrotation Zrotation Xrotation"))


def write_bvh(path, n_frames, seed=0, blank_lines=False):
    """A BVH whose every joint keeps turning (random walks of up to 1000 degrees), root order ZXY."""
    rng = np.random.default_rng(seed)
    angles = np.cumsum(rng.normal(0, 9.0, (n_frames, 1 + len(JOINTS), 3)), axis=0)
    angles[:, :, 1] = 85 * np.sin(np.arange(n_frames)[:, None] / 23.0 + np.arange(1 + len(JOINTS)))  # near gimbal
    pos = np.cumsum(rng.normal(0, 1.0, (n_frames, 3)), axis=0) + [0, 90, 0]
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0.0 0.0 0.0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for name, offset, channels in JOINTS:
        lines += [f"  JOINT {name}", "  {", f"    OFFSET {offset}", f"    CHANNELS 3 {channels}",
                  "    End Site", "    {", "      OFFSET 0.0 5.0 0.0", "    }", "  }"]
    lines += ["}", "MOTION", f"Frames: {n_frames}", "Frame Time: 0.0083333333"]
    for k in range(n_frames):
        words = [f"{v:.5f}" for v in pos[k]] + [f"{v:.5f}" for v in angles[k].ravel()]
        lines.append(" ".join(words))
        if blank_lines and k % 50 == 7:
            lines.append("")
    path.write_text("\n".join(lines) + "\n")


def import_file(path):
    before = set(bpy.data.objects)
    bpy.ops.import_anim.bvh(filepath=str(path), target='ARMATURE', global_scale=0.01, frame_start=1,
                            use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                            rotate_mode='NATIVE', axis_forward='-Z', axis_up='Y')
    return next(ob for ob in bpy.data.objects if ob not in before and ob.type == 'ARMATURE')


def curves(armature):
    """{(data_path, index): (frames, values)} of the armature's keys or samples."""
    return {(fc.data_path, fc.array_index): anim_keys.read_keys(fc) for fc in anim_keys.fcurves_of(armature)}


@pytest.fixture
def scene():
    import addon_utils

    bpy.ops.wm.read_homefile(use_empty=True)
    addon_utils.enable("io_anim_bvh", default_set=False)
    return bpy.context.scene


def test_frame_count_and_stretches(tmp_path):
    path = tmp_path / "take.bvh"
    write_bvh(path, 25, blank_lines=True)
    assert long_bvh.frame_count(path) == 25
    parts = list(long_bvh.stretches(path, 10))
    assert [first for first, _ in parts] == [0, 9, 18]  # one frame shared with the stretch before
    original = path.read_text().splitlines()
    motion = [line for line in original[original.index("MOTION") + 3:] if line.strip()]
    assert len(motion) == 25
    for first, text in parts:
        lines = text.splitlines()
        at = lines.index("MOTION")
        count = int(lines[at + 1].split()[1])
        assert lines[:at] == original[:at]  # the hierarchy as it is
        assert lines[at + 2].startswith("Frame Time:")
        assert lines[at + 3:] == motion[first:first + count]
    assert sum(int(t.splitlines()[t.splitlines().index("MOTION") + 1].split()[1]) for _, t in parts) == 25 + 2
    # a file of exactly one stretch plus the shared frame gives no stretch of one frame
    write_bvh(path, 19)
    assert [first for first, _ in long_bvh.stretches(path, 10)] == [0, 9]


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_flip_is_the_same_rotation(order):
    rng = np.random.default_rng(3)
    for angles in rng.uniform(-7, 7, (20, 3)):
        flipped = long_bvh.euler_flip(angles, order)
        assert not np.allclose(flipped, angles)
        a = np.array(Euler(angles, order).to_matrix())
        b = np.array(Euler(flipped, order).to_matrix())
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_continue_euler_picks_the_turn_and_flip():
    previous = np.array([0.3, 1.2, -2.9])
    same = np.array([[0.3 + 4 * math.pi, 1.2 - 2 * math.pi, -2.9], [0.4 + 4 * math.pi, 1.1 - 2 * math.pi, -2.8]])
    np.testing.assert_allclose(long_bvh.continue_euler(previous, same, "XYZ")[0], previous, atol=1e-9)
    np.testing.assert_allclose(np.diff(long_bvh.continue_euler(previous, same, "XYZ"), axis=0), np.diff(same, axis=0))
    flipped = long_bvh.euler_flip(same, "ZXY")
    np.testing.assert_allclose(long_bvh.continue_euler(previous, flipped, "ZXY"), same - same[0] + previous,
                               atol=1e-9)


@pytest.mark.parametrize("bake", [False, True])
def test_stretches_give_what_one_import_gives(scene, tmp_path, bake):
    path = tmp_path / "take.bvh"
    write_bvh(path, 400)
    whole = import_file(path)
    expected = curves(whole)
    name = whole.name
    long_bvh.remove_armature(whole)
    armature = long_bvh.import_in_stretches(path, import_file, length=37, bake=bake)
    assert armature.name == name  # as one import names it; the other stretches' armatures are gone
    assert [ob for ob in bpy.data.objects if ob.type == 'ARMATURE'] == [armature]
    assert len(bpy.data.actions) == 1
    got = curves(armature)
    assert got.keys() == expected.keys()
    for key, (frames, values) in expected.items():
        np.testing.assert_array_equal(got[key][0], frames)
        np.testing.assert_allclose(got[key][1], values, atol=2e-4, err_msg=str(key))
    for fc in anim_keys.fcurves_of(armature):
        if bake:
            assert len(fc.keyframe_points) == 0 and len(fc.sampled_points) == 400
        else:
            assert len(fc.keyframe_points) == 400 and {kp.interpolation for kp in fc.keyframe_points} == {'LINEAR'}

