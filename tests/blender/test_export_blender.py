"""The Blender side of export and pictures: a tracked take's character set and rope traces
written from the scene's empties (C3D, TRC, CSV) and read back; the operators; Workbench
renders, the PNG writer and the contact sheet."""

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

    from ropemocap_addon.blender import export_ops, render
    from ropemocap_addon.core import formats, units
    from ropemocap_addon.core.session import Session
    from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

N_FRAMES = 40


@pytest.fixture
def registered():
    """The add-on registered for the test (left as found)."""
    from ropemocap_addon.blender import registration

    bpy.ops.wm.read_homefile(use_empty=True)
    mine = not hasattr(bpy.types.Scene, "ropemocap")
    if mine:
        registration.register()
    yield
    bpy.ops.wm.read_homefile(use_empty=True)
    if mine:
        registration.unregister()


def tracked_scene():
    """A take (mm, Y up, frames 11..50) with 2 rope points and 3 character markers (one occluded in
    frames 20-24), tracked by hand and built with the add-on's own builders. Returns (take, expected
    character (F, 3, 3) mm, rope (F, 2, 3) mm, rope status (F, 2))."""
    from ropemocap_addon.blender import build_character, build_rope, import_session, session_store

    rng = np.random.default_rng(4)
    k = np.arange(N_FRAMES)[:, None]
    base = rng.uniform(-900, 900, (1, 3, 3)) + [0, 1000, 0]
    character = base + np.stack([3.0 * k, 2.0 * k, -1.0 * k], axis=2)  # (F, 3, 3)
    character[9:14, 2] = np.nan
    rope = np.stack([np.hstack([10.0 * k, 1500 + 0 * k, 0 * k]), np.hstack([10.0 * k, 900 + 0 * k, 4 + 0 * k])],
                    axis=1)
    dense = np.concatenate([rope, character], axis=1).astype(np.float32)
    names = ["Unlabeled 1", "Unlabeled 2", "Unlabeled 3", "Unlabeled 4", "Unlabeled 5"]
    session = Session.from_dense(dense, names=names, frame_numbers=np.arange(N_FRAMES) + 11, fps=100.0,
                                 units="mm", up_axis="Y")
    take = import_session.build_take(bpy.context, session, "T")
    stored, options = session_store.load(take)
    frag = stored.fragment_ids
    point_trace = np.where(frag < 2, frag, -1).astype(np.int32)
    point_track = np.where(frag >= 2, frag - 2, -2).astype(np.int32)
    index = np.full((N_FRAMES, 2), -1, np.int64)
    frame_of = stored.point_frame_index
    for i in np.flatnonzero(point_trace >= 0):
        index[frame_of[i], point_trace[i]] = i
    status = np.full((N_FRAMES, 2), OBSERVED, np.uint8)
    status[30:33, 0] = INVENTED
    result = TrackResult(frame_numbers=stored.frame_numbers, rope=rope.astype(np.float32), rope_status=status,
                         rope_point_index=index, point_trace=point_trace, point_track=point_track,
                         rest_spacing=np.array([600.0]), init_frame=11)
    build_rope.build(bpy.context, take, result, options)
    build_character.build(bpy.context, take, stored, result, options)
    return take, character, rope, status


@pytest.mark.parametrize("ext", [".c3d", ".trc", ".csv"])
def test_character_export_reads_back(registered, tmp_path, ext):
    take, character, _, _ = tracked_scene()
    out = tmp_path / f"body{ext}"
    labelled = export_ops.export_take(take, out, what="character")
    assert labelled.fragment_names == ["Character_001", "Character_002", "Character_003"]
    back = formats.read(out)
    got, names = back.to_dense()
    assert names[:3] == labelled.fragment_names
    np.testing.assert_allclose(got[:, :3], character, atol=2e-3)  # mm: float32 via Blender metres and back
    np.testing.assert_array_equal(back.frame_numbers, np.arange(N_FRAMES) + 11)
    assert back.fps == pytest.approx(100.0) and back.units == "mm"


@pytest.mark.filterwarnings("ignore:No analog data found")
def test_c3d_from_the_scene_read_by_the_c3d_package(registered, tmp_path):
    import c3d

    take, character, _, _ = tracked_scene()
    out = tmp_path / "body.c3d"
    export_ops.export_take(take, out, what="character")
    with open(out, "rb") as fh:
        reader = c3d.Reader(fh)
        assert [label.strip() for label in reader.point_labels] == ["Character_001", "Character_002",
                                                                     "Character_003"]
        assert reader.point_rate == pytest.approx(100.0) and reader.first_frame == 11
        pts = np.array([p for _i, p, _a in reader.read_frames()])
    present = pts[:, :, 3] >= 0
    np.testing.assert_array_equal(present, np.isfinite(character[:, :, 0]))
    np.testing.assert_allclose(pts[:, :, :3][present], character[present], atol=2e-3)


def test_rope_export_blender_axes_and_observed_only(registered, tmp_path):
    take, _, rope, status = tracked_scene()
    labelled = export_ops.export_take(take, tmp_path / "rope.trc", what="rope", axes="blender", observed_only=True)
    assert labelled.fragment_names == ["Rope_01", "Rope_02"] and (labelled.units, labelled.up_axis) == ("m", "Z")
    got = formats.read(tmp_path / "rope.trc").to_dense()[0]
    want = units.file_to_blender(rope, "mm", "Y")
    want[status == INVENTED] = np.nan
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_operators(registered, tmp_path):
    take, character, _, _ = tracked_scene()
    bpy.context.scene.ropemocap.take = take
    out = tmp_path / "from_operator.trc"
    assert bpy.ops.ropemocap.export_trajectories(filepath=str(out), what="character",
                                                 file_format=".trc") == {'FINISHED'}
    np.testing.assert_allclose(formats.read(out).to_dense()[0], character, atol=2e-3)
    # no skeleton yet: attaching is not offered; a missing skeleton file is one clear error
    assert not bpy.ops.ropemocap.attach_rope_ends.poll()
    with pytest.raises(RuntimeError, match="no such skeleton file"):
        bpy.ops.ropemocap.import_skeleton(filepath=str(tmp_path / "none.bvh"))
    assert bpy.types.ROPEMOCAP_PT_recombine.bl_parent_id == "ROPEMOCAP_PT_main"


def test_png_writer_round_trip(tmp_path):
    rgba = np.random.default_rng(0).integers(0, 256, (7, 11, 4), dtype=np.uint8)
    path = render.write_png(tmp_path / "x.png", rgba)
    back = render.read_image_pixels(path)  # Blender's own PNG reader
    np.testing.assert_array_equal(np.rint(back * 255).astype(np.uint8), rgba)


def test_contact_sheet_layout(tmp_path):
    tiles = []
    for i in range(3):
        tile = np.zeros((5, 6, 4), np.uint8)
        tile[..., i] = 255
        tile[..., 3] = 255
        tiles.append(render.write_png(tmp_path / f"t{i}.png", tile))
    sheet = render.read_image_pixels(render.contact_sheet(tiles, tmp_path / "sheet.png", columns=2, gutter=2))
    assert sheet.shape == (2 * 5 + 3 * 2, 2 * 6 + 3 * 2, 4)
    assert np.allclose(sheet[2:7, 2:8, :3], [1, 0, 0])  # tile 0 top left
    assert np.allclose(sheet[2:7, 10:16, :3], [0, 1, 0])  # tile 1 top right
    assert np.allclose(sheet[9:14, 2:8, :3], [0, 0, 1])  # tile 2 second row
    assert np.allclose(sheet[0, :, :3], 1.0)  # white gutter


def test_workbench_render_shows_the_rope_and_leaves_the_scene_as_it_was(registered, tmp_path):
    tracked_scene()
    scene = bpy.context.scene
    engine, camera, n_objects = scene.render.engine, scene.camera, len(bpy.data.objects)
    paths = render.render_frames(bpy.context, [11, 40], tmp_path, resolution=(160, 120))
    assert [p.name for p in paths] == ["frame_00011.png", "frame_00040.png"]
    img = render.read_image_pixels(paths[0])
    assert img.shape == (120, 160, 4)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 0.4) & (r > 1.25 * g) & (g > 1.5 * b)  # the rope's tube (palette "rope"), seen, shaded
    blue = (b > r + 0.1) & (b > g)  # the character's markers (palette "character_marker")
    assert orange.sum() > 5 and blue.sum() > 2
    assert (scene.render.engine, scene.camera, len(bpy.data.objects)) == (engine, camera, n_objects)
