"""blender.import_session: sessions become takes of animated empties, hidden where a fragment is absent.

Expected positions are worked out here by hand from the documented conversion
(Y-up (x, y, z) -> Z-up (x, -z, y), times metres per file unit), not with
core.units, and the real files' facts come from tests/data/README.md.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core.session import Session

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys, import_session, session_store, tags

DATA = Path(__file__).resolve().parents[1] / "data"  # the real exports kept in the repository
SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"


def y_up_cm_to_blender(p):
    x, y, z = np.asarray(p, dtype=np.float64).T
    return np.stack([x, -z, y], axis=-1) * 0.01


def three_fragments():
    """10 frames numbered 10..19 (cm, Y-up): A everywhere, B on frames 2-5 and 8-9, C only on frame 1."""
    frames, names = [], []
    for k in range(10):
        pts, nm = [[k * 1.0, 100.0, 5.0]], ["A"]
        if 2 <= k <= 5 or k >= 8:
            pts.append([50.0, 120.0 + k, -3.0])
            nm.append("B")
        if k == 1:
            pts.insert(0, [7.0, 8.0, 9.0])
            nm.insert(0, "C")
        frames.append(np.array(pts))
        names.append(nm)
    present = {"A": set(range(10)), "B": {2, 3, 4, 5, 8, 9}, "C": {1}}
    return Session.from_frames(frames, frame_numbers=np.arange(10, 20), fps=120.0, names=names, units="cm",
                               up_axis="Y"), present


def markers(take):
    return {ob["ropemocap_fragment"]: ob for ob in take.objects if tags.role_of(ob) == "marker"}


def test_in_memory_take_keys_visibility_and_scene(clean_scene):
    session, present = three_fragments()
    take = import_session.build_take(bpy.context, session, "T1", start_frame=1)
    obs = markers(take)
    assert set(obs) == {"A", "B", "C"} and take.name == "T1"
    # right at once, before any frame change re-evaluates the animation: only A is there at frame 1
    assert [obs[n].hide_viewport for n in "ABC"] == [False, True, True]
    assert tuple(obs["A"].location) == pytest.approx(tuple(y_up_cm_to_blender([0.0, 100.0, 5.0])), abs=1e-6)
    assert clean_scene.render.fps == 120 and (clean_scene.frame_start, clean_scene.frame_end) == (1, 10)
    a_loc = np.stack([anim_keys.read_keys(anim_keys.find_fcurve(obs["A"], "location", i))[1] for i in range(3)], 1)
    assert a_loc == pytest.approx(y_up_cm_to_blender([[k, 100.0, 5.0] for k in range(10)]), abs=1e-6)
    b_frames = anim_keys.read_keys(anim_keys.find_fcurve(obs["B"], "location", 0))[0]
    assert b_frames.tolist() == [3, 4, 5, 6, 9, 10]  # take frame k is scene frame k + 1
    for k in range(10):
        clean_scene.frame_set(k + 1)
        for name, ob in obs.items():
            assert ob.hide_viewport == (k not in present[name]), (name, k)
            assert ob.hide_render == (k not in present[name]), (name, k)
        expected_b = y_up_cm_to_blender([50.0, 120.0 + k, -3.0])
        if k in present["B"]:
            assert tuple(obs["B"].location) == pytest.approx(tuple(expected_b), abs=1e-6)
    # only transitions are keyed, with CONSTANT interpolation
    vis = anim_keys.find_fcurve(obs["B"], "hide_viewport")
    f, v = anim_keys.read_keys(vis)
    assert f.tolist() == [1, 3, 7, 9, 11] and v.tolist() == [1, 0, 1, 0, 1]
    assert {k.interpolation for k in vis.keyframe_points} == {"CONSTANT"}


def test_unit_axis_and_start_frame_options(clean_scene):
    session, _ = three_fragments()
    take = import_session.build_take(bpy.context, session, "T2", units_override="MM", global_scale=2.0,
                                     up_axis_override="Z", start_frame=101, set_scene_fps=False)
    a = markers(take)["A"]
    assert clean_scene.frame_current == 101  # moved onto the take, rest state of frame 101 right away
    assert tuple(a.location) == pytest.approx((0.0, 0.2, 0.01), abs=1e-7) and not a.hide_viewport
    clean_scene.frame_set(101 + 4)
    # treated as millimetres, Z already up: (4, 100, 5) mm * 2 -> metres
    assert tuple(a.location) == pytest.approx((0.008, 0.2, 0.01), abs=1e-7)
    assert clean_scene.render.fps == 24  # the empty start-up scene's rate, left alone
    assert (clean_scene.frame_start, clean_scene.frame_end) == (101, 110)
    assert session_store.options(take) == {"units": "mm", "up_axis": "Z", "scale": 0.002, "start_frame": 101,
                                           "reuse_empties": False, "display_type": "SPHERE", "display_size": 0.02}


def test_slots_pack_fragments_that_never_overlap():
    from ropemocap_addon.blender import marker_slots

    #  A: 0-9, C: 0-2, D: 5-9, E: 3-4, and one fragment with no sample.
    # With a hidden frame required between: E starts right after C ends, so it needs a new slot;
    # D (from 5) can follow C (ended 2). Without: E follows C at once and D follows E.
    first = np.array([0, 0, 5, 3, -1])
    last = np.array([9, 2, 9, 4, -1])
    assert marker_slots.pack(first, last, min_gap=1).tolist() == [0, 1, 1, 2, -1]
    assert marker_slots.pack(first, last, min_gap=0).tolist() == [0, 1, 1, 1, -1]


def test_reuse_empties_shows_each_fragment_in_its_slot(clean_scene):
    # A on every frame, C on frames 0-2, D on frames 5-9: C and D share one empty, hidden on 3-4
    frames, names = [], []
    for k in range(10):
        pts, nm = [[0.0, 0.0, 0.0]], ["A"]
        if k <= 2:
            pts.append([1.0, 0.0, float(k)])
            nm.append("C")
        if k >= 5:
            pts.append([2.0, 0.0, float(k)])
            nm.append("D")
        frames.append(np.array(pts))
        names.append(nm)
    session = Session.from_frames(frames, fps=30.0, names=names, units="m", up_axis="Z")
    take = import_session.build_take(bpy.context, session, "Packed", reuse_empties=True)
    obs = sorted((ob for ob in take.objects if tags.role_of(ob) == "marker"), key=lambda ob: ob["ropemocap_lane"])
    assert [ob.name for ob in obs] == ["Packed Marker 001", "Packed Marker 002"]
    shared = obs[1]
    for k in range(10):
        clean_scene.frame_set(k + 1)
        assert shared.hide_viewport == (k in (3, 4)), k
        if k <= 2:
            assert tuple(shared.location) == pytest.approx((1.0, 0.0, float(k)))
        elif k >= 5:
            assert tuple(shared.location) == pytest.approx((2.0, 0.0, float(k)))
    assert session_store.fragment_lanes(take).tolist() == [0, 1, 1]


def test_session_without_ids_is_linked_into_trajectories(clean_scene):
    # two points moving apart along x, given in a shuffled order per frame and without IDs
    frames = []
    for k in range(6):
        pts = np.array([[0.0, 1.0, 0.01 * k], [1.0, 1.0, -0.01 * k]])
        frames.append(pts[::-1] if k % 2 else pts)
    session = Session.from_frames(frames, fps=100.0, units="m", up_axis="Z")
    take = import_session.build_take(bpy.context, session, "NoIDs")
    obs = list(markers(take).values())
    assert len(obs) == 2
    clean_scene.frame_set(6)
    zs = sorted(round(ob.location.z, 6) for ob in obs)
    assert zs == [-0.05, 0.05]


def test_long_csv_without_names_is_linked_through_the_operator(clean_scene, tmp_path):
    from ropemocap_addon.core import formats

    # two markers 1 m apart rising 1 cm a frame, written with no IDs at all
    frames = [np.array([[0.0, 1.0 + 0.01 * k, 0.0], [1.0, 1.0 + 0.01 * k, 0.0]]) for k in range(8)]
    path = tmp_path / "no_ids.csv"
    formats.write(Session.from_frames(frames, fps=100.0, units="m", up_axis="Y"), str(path), csv_layout="long")
    session = _read(path)
    assert session.fragment_ids is None or np.all(session.fragment_ids < 0)
    assert bpy.ops.ropemocap.import_session(filepath=str(path)) == {"FINISHED"}
    obs = markers(clean_scene.ropemocap.take)
    assert len(obs) == 2
    clean_scene.frame_set(8)
    # Y up -> Z up: height 1.07 m at take frame 7
    assert sorted((round(ob.location.x, 6), round(ob.location.z, 6)) for ob in obs.values()) == \
        [(0.0, 1.07), (1.0, 1.07)]


def test_empty_session_is_refused_and_scene_unchanged(clean_scene):
    session = Session.from_frames([np.zeros((0, 3))] * 4, fps=120.0)
    before = (len(bpy.data.objects), len(bpy.data.collections), len(bpy.data.texts))
    with pytest.raises(import_session.ImportFailed, match="no marker samples"):
        import_session.build_take(bpy.context, session, "Empty")
    assert (len(bpy.data.objects), len(bpy.data.collections), len(bpy.data.texts)) == before


def test_operator_reports_unreadable_file_and_changes_nothing(clean_scene, tmp_path):
    bad = tmp_path / "broken.csv"
    bad.write_text("this is not, a capture\n1,2\n")
    with pytest.raises(RuntimeError, match="broken.csv"):
        bpy.ops.ropemocap.import_session(filepath=str(bad))
    assert len(bpy.data.objects) == 0 and len(bpy.data.collections) == 0


# --- real files ---------------------------------------------------------------------------------------

#: file -> (fragments with samples, frames, fps) from tests/data/README.md (None: not stated there)
REAL_FILES = {
    "optitrack-motive-file-converter/test_markers_enabled.csv": (18, 1353, 360),
    "hmv-s16/sample_optitrack_take.csv": (None, 250, 120),
    "ezc3d/Vicon.c3d": (51, 580, 100),
    "ezc3d/Qualisys.c3d": (55, 340, 200),
    "pyomeca/markers.csv": (51, None, 100),
}


def _need(path):
    if not path.exists():
        pytest.fail(f"missing test data {path}: tests/data is part of the repository (incomplete checkout?)")


def _read(path):
    """core.formats.read, skipping (with the reason) only while that format's reader module is not written."""
    from ropemocap_addon.core import formats
    from ropemocap_addon.core.session import ReadError

    try:
        return formats.read(str(path))
    except ReadError as exc:
        cause = exc.__cause__
        if isinstance(cause, ModuleNotFoundError) and "ropemocap_addon.core.formats" in str(cause):
            pytest.skip(f"the reader for {path.name} is not in core.formats yet ({cause})")
        raise


@pytest.mark.parametrize("rel", sorted(REAL_FILES))
def test_real_file_imports(clean_scene, rel):
    path = DATA / rel
    _need(path)
    n_fragments, n_frames, fps = REAL_FILES[rel]
    session = _read(path)
    assert bpy.ops.ropemocap.import_session(filepath=str(path)) == {"FINISHED"}
    take = clean_scene.ropemocap.take
    obs = markers(take)
    with_samples = sorted({session.fragment_names[i] for i in np.unique(session.fragment_ids) if i >= 0})
    assert sorted(obs) == with_samples
    if n_fragments is not None:
        assert len(obs) == n_fragments
    if n_frames is not None:
        assert clean_scene.frame_end - clean_scene.frame_start + 1 == n_frames
    assert clean_scene.render.fps == fps
    # sampled keys equal the file's points after unit + axis conversion (worked out here)
    factor = {"m": 1.0, "cm": 0.01, "mm": 0.001}[session.units]
    rot = {"Y": lambda p: np.stack([p[:, 0], -p[:, 2], p[:, 1]], 1), "Z": lambda p: p}[session.up_axis]
    rng = np.random.default_rng(0)
    frame_of = session.point_frame_index
    for i in rng.choice(session.n_points, size=min(40, session.n_points), replace=False):
        ob = obs[session.fragment_names[session.fragment_ids[i]]]
        scene_frame = 1 + int(session.frame_numbers[frame_of[i]] - session.frame_numbers[0])
        clean_scene.frame_set(scene_frame)
        assert not ob.hide_viewport
        assert tuple(ob.location) == pytest.approx(tuple(rot(session.points[i:i + 1] * factor)[0]), abs=1e-5)
    # visibility: a fragment absent from a frame is hidden there
    k_sample = rng.choice(session.n_frames, size=min(15, session.n_frames), replace=False)
    for k in k_sample:
        here = {session.fragment_names[j] for j in session.fragment_ids[session.offsets[k]:session.offsets[k + 1]]}
        clean_scene.frame_set(1 + int(session.frame_numbers[k] - session.frame_numbers[0]))
        for name, ob in obs.items():
            assert ob.hide_viewport == (name not in here), (name, int(k))


def test_real_empty_export_is_refused(clean_scene):
    path = DATA / "optitrack-motive-file-converter/test_default.csv"
    _need(path)
    with pytest.raises(RuntimeError):
        bpy.ops.ropemocap.import_session(filepath=str(path))
    assert len(bpy.data.objects) == 0 and len(bpy.data.collections) == 0


def _sample_files():
    return sorted(p for p in SAMPLES.glob("*") if p.suffix.lower() in (".csv", ".c3d", ".tsv")) \
        if SAMPLES.exists() else []


@pytest.mark.parametrize("path", _sample_files(), ids=lambda p: p.name)
def test_sample_session_imports(clean_scene, path):
    session = _read(path)
    assert bpy.ops.ropemocap.import_session(filepath=str(path)) == {"FINISHED"}
    take = clean_scene.ropemocap.take
    stored, _opts = session_store.load(take)
    assert stored.n_points == session.n_points
    assert len(markers(take)) >= 1
    assert clean_scene.frame_end - clean_scene.frame_start == int(session.frame_numbers[-1]
                                                                    - session.frame_numbers[0])


def test_asset_markers_option_reaches_the_reader(clean_scene):
    from ropemocap_addon.core import formats

    path = DATA / "hmv-s16/sample_optitrack_take.csv"
    _need(path)
    plain = formats.read(str(path))
    full = formats.read(str(path), include_asset_markers=True)
    extra = len(set(full.fragment_names) - set(plain.fragment_names))
    assert extra > 0  # the README: one rigid body with its markers
    bpy.ops.ropemocap.import_session(filepath=str(path))
    n_plain = len(markers(clean_scene.ropemocap.take))
    bpy.ops.ropemocap.import_session(filepath=str(path), include_asset_markers=True)
    n_full = len(markers(clean_scene.ropemocap.take))
    with_samples = {full.fragment_names[i] for i in np.unique(full.fragment_ids) if i >= 0}
    assert n_full == len(with_samples) and n_full > n_plain
    assert clean_scene.ropemocap.take.name.startswith("Take 2016-01-05")  # the file's own take name


def test_a_long_take_keeps_its_motion_as_baked_samples(clean_scene):
    """Above empties.BAKE_ABOVE_FRAMES frames the marker empties' motion is baked (16 bytes a frame and
    channel instead of a 72-byte key): it plays exactly as the keys would, and the raw empties' hidden
    stretches stay hidden."""
    from ropemocap_addon.blender import anim_keys, empties, pose_sampling

    n = empties.BAKE_ABOVE_FRAMES + 10
    t = np.arange(n, dtype=np.float64)
    dense = np.stack([np.c_[t * 0.01, 1000 + 0 * t, 5 * np.sin(t / 50)], np.c_[200 + 0 * t, t * 0.02, 0 * t]], axis=1)
    dense[100:140, 1] = np.nan  # marker B hidden a while
    session = Session.from_dense(dense.astype(np.float32), names=["A", "B"], fps=120.0, units="mm", up_axis="Z")
    take = import_session.build_take(bpy.context, session, "Long", reuse_empties=False)
    a, b = sorted((ob for ob in take.objects if tags.role_of(ob) == "marker"), key=lambda ob: ob.name)
    fc = anim_keys.find_fcurve(a, "location", 0)
    assert len(fc.keyframe_points) == 0 and len(fc.sampled_points) == n  # baked, one sample per frame
    for k in (0, 77, 120, n - 1):
        clean_scene.frame_set(1 + k)
        assert tuple(a.location) == pytest.approx(tuple(dense[k, 0] / 1000.0), abs=1e-6)
        assert b.hide_viewport == (100 <= k < 140)
    paths = pose_sampling.keyed_paths([a, b], np.arange(1, n + 1))
    assert np.isnan(paths[100:140, 1]).all() and not np.isnan(paths[:100, 1]).any()
    np.testing.assert_allclose(paths[:100, 1], dense[:100, 1] / 1000.0, atol=1e-6)
