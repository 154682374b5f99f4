"""blender.recombine: a BVH imported by Blender's own importer, aligned in rate and start
frame to the markers it was solved from, and rope ends attached to its hands.

The BVH here is written by the test: a root with a left hand and a right foot,
the root moving along a smooth path and turning about Y. Its joints' world
positions are worked out independently (p + R_y(theta) @ offset) and become the
"capture" markers, together with distractor markers, so the right offset,
matches and residual are known.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import recombine
    from ropemocap_addon.core import units

#: joint -> offset from the root in BVH units (cm), BVH axes (Y up)
CHILDREN = {"LeftHand": (-45.0, 30.0, 10.0), "RightFoot": (12.0, -90.0, 5.0)}


def root_motion(n_frames, fps):
    """(F, 3) root positions (cm) and (F,) yaw angles (degrees) at `fps`."""
    t = np.arange(n_frames) / fps
    pos = np.stack([80 * np.sin(1.3 * t), 95 + 10 * np.sin(2.9 * t + 1), 60 * np.cos(0.9 * t)], axis=1)
    yaw = 70 * np.sin(1.7 * t + 0.4)
    return pos, yaw


def joint_world(pos, yaw_deg):
    """(F, J, 3) world positions in BVH space of [root, LeftHand, RightFoot] (cm)."""
    th = np.radians(yaw_deg)
    c, s = np.cos(th), np.sin(th)
    out = [pos]
    for off in CHILDREN.values():
        x, y, z = off
        # right-handed rotation about +Y: x' = c x + s z, z' = -s x + c z
        out.append(pos + np.stack([c * x + s * z, np.full_like(c, y), -s * x + c * z], axis=1))
    return np.stack(out, axis=1)


def write_bvh(path, pos, yaw, fps):
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0.0 0.0 0.0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for name, (x, y, z) in CHILDREN.items():
        lines += [f"  JOINT {name}", "  {", f"    OFFSET {x} {y} {z}", "    CHANNELS 3 Zrotation Xrotation Yrotation",
                  "    End Site", "    {", f"      OFFSET {x * 0.2} {y * 0.2} {z * 0.2}", "    }", "  }"]
    lines += ["}", "MOTION", f"Frames: {len(pos)}", f"Frame Time: {1.0 / fps:.10f}"]
    for p, a in zip(pos, yaw, strict=True):
        lines.append(f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 0.0 0.0 {a:.6f} " + "0.0 0.0 0.0 " * len(CHILDREN))
    path.write_text("\n".join(lines) + "\n")


def capture(n_frames, fps, noise_cm, seed=0):
    """(F, M, 3) markers in Blender metres: the 3 joints (+noise) and 5 distractors, names."""
    pos, yaw = root_motion(n_frames, fps)
    joints = joint_world(pos, yaw)
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None, None] / fps
    distractors = 50 * np.sin(rng.uniform(0.5, 3, (1, 5, 3)) * t + rng.uniform(0, 6, (1, 5, 3))) + \
        rng.uniform(-100, 100, (1, 5, 3))
    markers_cm = np.concatenate([distractors[:, :2], joints, distractors[:, 2:]], axis=1)
    markers_cm = markers_cm + rng.normal(0, noise_cm, markers_cm.shape)
    markers_cm[100:130, 3] = np.nan  # a gap in the hand marker
    names = ["D1", "D2", "Hips_m", "Hand_m", "Foot_m", "D3", "D4", "D5"]
    return units.file_to_blender(markers_cm, "cm", "Y"), names, joints


@pytest.fixture
def scene(tmp_path):
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


def import_trimmed(tmp_path, trim, skel_fps, capture_fps=120.0, n_frames=360):
    """A BVH starting `trim` capture frames into a take, at `skel_fps`; returns (armature, fps)."""
    step = capture_fps / skel_fps
    pos, yaw = root_motion(n_frames, capture_fps)
    idx = np.arange(trim, n_frames, step).round().astype(int)
    path = tmp_path / "solved.bvh"
    write_bvh(path, pos[idx], yaw[idx], skel_fps)
    return recombine.import_skeleton(bpy.context, path, global_scale=0.01)


@pytest.mark.parametrize("baked", [False, True])
@pytest.mark.parametrize("trim, skel_fps", [(17, 120.0), (10, 60.0)])
def test_bvh_offset_rate_and_residual(scene, tmp_path, trim, skel_fps, baked):
    """Also with the action baked into samples, as a long take's skeleton is (retimed: samples stay one
    per whole frame, moved as they are at the capture's rate, baked again at every frame at 60 fps)."""
    from ropemocap_addon.blender import anim_keys

    markers, names, joints_cm = capture(360, 120.0, noise_cm=0.05)
    arm, fps = import_trimmed(tmp_path, trim, skel_fps)
    if baked:
        anim_keys.bake(anim_keys.fcurves_of(arm), *recombine.action_frame_range(arm))
    assert fps == pytest.approx(skel_fps)
    assert arm.type == 'ARMATURE' and {"Hips", "LeftHand", "RightFoot"} <= set(arm.data.bones.keys())
    result = recombine.align_skeleton(bpy.context, arm, markers, names, capture_fps=120.0, first_frame=1,
                                      skeleton_fps=fps)
    assert result.offset == pytest.approx(trim)  # capture frame index of BVH frame 0, to the frame
    assert result.joints == ["LeftHand", "RightFoot"]
    assert result.matched_markers == ["Hand_m", "Foot_m"]
    assert result.residual_m < 0.002  # 0.5 mm noise per axis
    assert recombine.scene_fps(scene) == pytest.approx(120.0)
    # the skeleton now sits on its markers: BVH frame i at scene frame 1 + trim + i * (120 / fps)
    step = 120.0 / skel_fps
    for i in (3, 40, 100):
        frame = 1 + trim + i * step
        scene.frame_set(int(round(frame)))
        hand = np.array(arm.matrix_world @ arm.pose.bones["LeftHand"].head)
        expected = units.file_to_blender(joints_cm[int(round(trim + i * step)), 1], "cm", "Y")
        np.testing.assert_allclose(hand, expected, atol=1e-4)
    assert arm[recombine.PROP_OFFSET] == pytest.approx(trim)
    if baked:  # still samples, one a frame over what the keys span on the capture's clock
        n_keys = len(range(trim, 360, int(step)))
        for fc in anim_keys.fcurves_of(arm):
            assert len(fc.keyframe_points) == 0 and len(fc.sampled_points) == (n_keys - 1) * step + 1
            assert fc.sampled_points[0].co.x == 1 + trim


def test_long_bvh_through_import_skeleton_is_baked_and_aligned(scene, tmp_path):
    """A BVH longer than a long take's threshold comes in a stretch at a time, baked, and aligns as a short one."""
    from ropemocap_addon.blender import anim_keys, empties

    n_frames, trim = empties.BAKE_ABOVE_FRAMES + 400, 17
    pos, yaw = root_motion(n_frames, 120.0)
    path = tmp_path / "solved.bvh"
    write_bvh(path, pos[trim:], yaw[trim:], 120.0)
    arm, fps = recombine.import_skeleton(bpy.context, path, global_scale=0.01)
    assert fps == pytest.approx(120.0)
    for fc in anim_keys.fcurves_of(arm):
        assert len(fc.keyframe_points) == 0 and len(fc.sampled_points) == n_frames - trim
    assert recombine.action_frame_range(arm) == (1, n_frames - trim)
    markers, names, _ = capture(n_frames, 120.0, noise_cm=0.05)
    result = recombine.align_skeleton(bpy.context, arm, markers.astype(np.float32), names, capture_fps=120.0,
                                      first_frame=1, skeleton_fps=fps)
    assert result.offset == pytest.approx(trim)
    assert result.matched_markers == ["Hand_m", "Foot_m"]
    joints_cm = joint_world(pos, yaw)
    for k in (trim, 5000, n_frames - 1):
        scene.frame_set(1 + k)
        hand = np.array(arm.matrix_world @ arm.pose.bones["LeftHand"].head)
        np.testing.assert_allclose(hand, units.file_to_blender(joints_cm[k, 1], "cm", "Y"), atol=1e-4)


def test_manual_offset_override(scene, tmp_path):
    markers, names, _ = capture(360, 120.0, noise_cm=0.05)
    arm, fps = import_trimmed(tmp_path, 17, 120.0)
    result = recombine.align_skeleton(bpy.context, arm, markers, names, capture_fps=120.0, first_frame=1,
                                      skeleton_fps=fps, offset=25)
    assert result.offset == 25 and not result.automatic
    assert result.residual_m > 0.01  # 8 frames late: the hand is centimetres off its marker
    first, _ = recombine.action_frame_range(arm)
    assert first == 1 + 25  # BVH frame 0 at scene frame 1 + 25


def test_missing_or_wrong_file_is_a_clear_error(scene, tmp_path):
    with pytest.raises(recombine.SkeletonError, match="no such skeleton file"):
        recombine.import_skeleton(bpy.context, tmp_path / "nope.bvh")
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(recombine.SkeletonError, match="bad.bvh"):
        recombine.import_skeleton(bpy.context, bad)


def held_in_bone(scene, arm, bone, frames, offset):
    """(G, 3) world path of a point fixed at `offset` in the space a child of `bone` lives in (its tail)."""
    from ropemocap_addon.blender.pose_sampling import sample_bone_world_matrices
    from ropemocap_addon.core import rigid

    index = list(arm.pose.bones.keys()).index(bone)
    spaces = sample_bone_world_matrices(scene, arm, frames)[:, index]
    spaces = spaces @ np.array([[1, 0, 0, 0], [0, 1, 0, arm.pose.bones[bone].bone.length], [0, 0, 1, 0],
                                [0, 0, 0, 1.0]])
    return rigid.to_world(spaces, offset)


def test_rope_end_held_by_a_hand_follows_the_bone_at_one_offset(scene, tmp_path):
    from ropemocap_addon.blender import anim_keys, hand_holds

    markers, names, _joints = capture(360, 120.0, noise_cm=0.0)
    arm, fps = import_trimmed(tmp_path, 0, 120.0)
    recombine.align_skeleton(bpy.context, arm, markers, names, capture_fps=120.0, first_frame=1, skeleton_fps=fps)
    frames = np.arange(1, 361)
    # end A rides the hand 3 cm off (the fist holding a handle), with 2 mm of capture noise, from frame 41;
    # end B stays a metre away
    grip = held_in_bone(scene, arm, "LeftHand", frames, [0.01, 0.02, 0.02])
    path_a = grip + np.random.default_rng(0).normal(0.0, 0.002, grip.shape)
    path_a[:40] += 0.5
    hand_path = recombine.sample_bone_heads(scene, arm, ["LeftHand"], frames)[:, 0]
    ends = []
    for name, path in (("Rope end A", path_a), ("Rope end B", hand_path + 1.0)):
        ob = bpy.data.objects.new(name, None)
        scene.collection.objects.link(ob)
        anim_keys.key_vector(ob, "location", frames, path)
        ends.append(ob)
    # (the hand bone is 11 cm long: its tail, where the grip hangs, is further from its head than that)
    attached = recombine.attach_rope_ends(bpy.context, arm, ends, frames, radius_m=0.2)
    assert [(a.rope_end, a.bone) for a in attached] == [("Rope end A", "LeftHand")]
    assert attached[0].fraction == pytest.approx(320 / 360)
    end = ends[0]
    (hold,) = [ob for ob in bpy.data.objects if ob.name == f"Rope end A {hand_holds.HOLD}"]
    assert hold.parent == arm and hold.parent_bone == "LeftHand"
    assert hold.animation_data is None  # one constant offset, not keyed per frame
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def where(ob, frame):
        scene.frame_set(frame)
        return np.array(ob.evaluated_get(depsgraph).matrix_world.translation)

    for frame in range(41, 361, 7):  # held: at the grip in the hand, every frame (the noise averaged out)
        assert np.linalg.norm(where(end, frame) - grip[frame - 1]) < 1e-3
    np.testing.assert_allclose(where(end, 10), path_a[9], atol=1e-6)  # not held yet: where it was tracked
    # move the skeleton: the held end goes with it; the end before the hold and the other end do not
    before_b = where(ends[1], 200)
    arm.location.x += 1.0
    assert np.linalg.norm(where(end, 200) - (grip[199] + [1.0, 0.0, 0.0])) < 1e-3
    np.testing.assert_allclose(where(end, 10), path_a[9], atol=1e-6)
    np.testing.assert_allclose(where(ends[1], 200), before_b)


def test_character_markers_named_after_the_bone_they_ride(scene, tmp_path):
    from ropemocap_addon.blender import build_character, name_markers, tags

    markers, names, _joints = capture(360, 120.0, noise_cm=0.0)
    arm, fps = import_trimmed(tmp_path, 0, 120.0)
    recombine.align_skeleton(bpy.context, arm, markers, names, capture_fps=120.0, first_frame=1, skeleton_fps=fps)
    frames = np.arange(1, 361)
    take = bpy.data.collections.new("T")
    tags.tag(take, "take")
    scene.collection.children.link(take)
    paths = [held_in_bone(scene, arm, "Hips", frames, [0.1, 0.0, 0.05]),  # two markers on the hips
             held_in_bone(scene, arm, "Hips", frames, [-0.1, 0.02, 0.05]),
             held_in_bone(scene, arm, "RightFoot", frames, [0.0, 0.03, 0.02]),
             recombine.sample_bone_heads(scene, arm, ["Hips"], frames)[:, 0] + np.c_[np.linspace(0, 1, 360),
                                                                                     np.zeros((360, 2))]]
    paths[2][100:150] = np.nan  # a gap
    for c in range(len(paths)):
        ob = bpy.data.objects.new(build_character.character_name("T", c), None)
        tags.tag(ob, "character_marker", take)
        ob["ropemocap_trajectory"] = c
        scene.collection.objects.link(ob)
    named = name_markers.name_after_bones(bpy.context, take, arm, np.stack(paths, axis=1), frames)
    objects = name_markers.character_objects(take)
    assert sorted(objects[c].name for c in (0, 1)) == ["Hips", "Hips.001"]
    assert objects[2].name == "RightFoot" and objects[2][name_markers.PROP_BONE] == "RightFoot"
    assert objects[3].name == "T Character 004"  # slides a metre over the hips: rides no bone
    assert set(named) == {"Hips", "Hips.001", "RightFoot"} and max(named.values()) < 1e-3
    assert objects[0][name_markers.PROP_RESIDUAL] < 1e-3


def test_panel_path_import_skeleton_and_attach_operators(tmp_path):
    """The operators on a take built by the add-on: markers sampled from the character empties
    (gaps from their keyed visibility), the hold offered, then attached by the second operator."""
    from ropemocap_addon.blender import build_character, build_rope, import_session, session_store
    from ropemocap_addon.core.session import Session
    from ropemocap_addon.core.tracker.api import OBSERVED, TrackResult

    bpy.ops.wm.read_homefile(use_empty=True)
    n = 300
    pos, yaw = root_motion(n, 120.0)
    joints = joint_world(pos, yaw)  # (F, 3, 3) cm
    body = np.stack([joints[:, 0] + [0, 0, 8.0], joints[:, 1] + [3.0, 0, 0], joints[:, 2] + [0, 0, 4.0]], axis=1)
    body[50:70, 1] = np.nan  # the hand marker is occluded for a while
    rope = np.stack([joints[:, 1] + [0, -2.0, 0], joints[:, 1] + [0, -60.0, 0]], axis=1)  # end 0 in the fist
    dense = np.concatenate([rope, body], axis=1).astype(np.float32)
    session = Session.from_dense(dense, names=[f"Unlabeled {i}" for i in range(5)], fps=120.0, units="cm",
                                 up_axis="Y", frame_numbers=np.arange(n) + 1)
    take = import_session.build_take(bpy.context, session, "T")
    stored, options = session_store.load(take)
    frag = stored.fragment_ids
    point_trace = np.where(frag < 2, frag, -1).astype(np.int32)
    index = np.full((n, 2), -1, np.int64)
    for i in np.flatnonzero(point_trace >= 0):
        index[stored.point_frame_index[i], point_trace[i]] = i
    result = TrackResult(frame_numbers=stored.frame_numbers, rope=rope.astype(np.float32),
                         rope_status=np.full((n, 2), OBSERVED, np.uint8), rope_point_index=index,
                         point_trace=point_trace, point_track=np.where(frag >= 2, frag - 2, -2).astype(np.int32),
                         rest_spacing=np.array([58.0]), init_frame=1)
    build_rope.build(bpy.context, take, result, options)
    build_character.build(bpy.context, take, stored, result, options)
    bpy.context.scene.ropemocap.take = take

    idx = np.arange(15, n)
    path = tmp_path / "solved.bvh"
    write_bvh(path, pos[idx], yaw[idx], 120.0)
    assert bpy.ops.ropemocap.import_skeleton(filepath=str(path), scale_mode="CUSTOM", scale=0.01) == {'FINISHED'}
    arm = recombine.skeleton_of(take)
    assert arm[recombine.PROP_OFFSET] == pytest.approx(15)
    assert arm[recombine.PROP_RESIDUAL] == pytest.approx(0.035, abs=1e-3)  # 3 cm hand, 4 cm foot marker
    assert "T Rope 01 -> LeftHand" in arm[recombine.PROP_HOLDS]  # offered, not attached yet
    # the armature under its own name, in the take's collection for it
    assert arm.name == "T Skeleton" and [c.name for c in arm.users_collection] == ["T Skeleton"]
    end = bpy.data.objects["T Rope End A"]  # the rope's end past trace 01 follows the hand
    assert not end.constraints
    assert bpy.ops.ropemocap.attach_rope_ends() == {'FINISHED'}
    assert [c.name for c in end.constraints] == ["Hold"] and end.constraints[0].target.parent_bone == "LeftHand"
    assert not bpy.data.objects["T Rope 01"].constraints  # the trace keeps its tracked keys
    # a second import replaces the skeleton and its hold instead of piling them up
    assert bpy.ops.ropemocap.import_skeleton(filepath=str(path), scale_mode="CUSTOM", scale=0.01) == {'FINISHED'}
    assert len([ob for ob in bpy.data.objects if ob.type == 'ARMATURE']) == 1
    assert not end.constraints and not any(ob.name.endswith(" Hold") for ob in bpy.data.objects)


def test_fbx_at_half_rate(tmp_path):
    """An FBX (written by Blender's FBX exporter from a 60 fps BVH) into a 120 fps take: the FBX
    importer sets the scene to the file's rate; we read it, put the capture's back and resample."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    recombine.set_scene_fps(scene, 60.0)
    arm, _ = import_trimmed(tmp_path, 10, 60.0)  # BVH frame 0 = capture frame 10
    scene.frame_start, scene.frame_end = recombine.action_frame_range(arm)
    bpy.ops.object.select_all(action='DESELECT')
    arm.select_set(True)
    fbx = tmp_path / "solved.fbx"
    assert bpy.ops.export_scene.fbx(filepath=str(fbx), use_selection=True, bake_anim=True, add_leaf_bones=False,
                                    bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                    bake_anim_simplify_factor=0.0) == {'FINISHED'}

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    recombine.set_scene_fps(scene, 120.0)
    arm, fps = recombine.import_skeleton(bpy.context, fbx)
    assert fps == pytest.approx(60.0) and recombine.scene_fps(scene) == pytest.approx(120.0)
    first_key, _ = recombine.action_frame_range(arm)  # the FBX frame (at 60 fps) holding BVH frame 0
    markers, names, _ = capture(360, 120.0, noise_cm=0.05)
    result = recombine.align_skeleton(bpy.context, arm, markers, names, capture_fps=120.0, first_frame=1,
                                      skeleton_fps=fps)
    # the offset is the capture frame of the FBX's time 0: `first_key` 60 fps frames before capture frame 10
    assert result.offset == pytest.approx(10 - 2 * first_key)
    assert result.residual_m < 0.002
    assert recombine.action_frame_range(arm)[0] == 1 + 10  # BVH frame 0 lands on capture frame 10
