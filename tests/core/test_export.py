"""core.commands.export: character / rope trajectories from a hand-made tracking, written to
C3D, TRC and Motive CSV and read back (our readers, and the independent `c3d` package)."""

from __future__ import annotations

import numpy as np
import pytest

from ropemocap_addon.core import formats, units
from ropemocap_addon.core.commands import export
from ropemocap_addon.core.errors import CommandError
from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

FORMATS = [".c3d", ".trc", ".csv"]


def tracked_take(n_frames=30, first_frame=101):
    """A capture with 2 rope points, 3 character markers (one absent for a while) and a noise
    point per frame, and the TrackResult a tracker would give for it. Millimetres, Y up."""
    rng = np.random.default_rng(3)
    frames, names, track, trace = [], [], [], []
    char = rng.uniform(-800, 800, (3, 3)) + np.array([0, 1000, 0])
    for k in range(n_frames):
        pts, nm, tr, rp = [], [], [], []
        rope = np.array([[10.0 * k, 1500.0, 0.0], [10.0 * k, 1400.0, 5.0]])
        for j in range(2):
            pts.append(rope[j])
            nm.append(f"Unlabeled {2000 + j}")
            tr.append(-2)
            rp.append(j)
        for c in range(3):
            if c == 2 and 10 <= k < 15:
                continue  # marker 2 occluded
            pts.append(char[c] + [0.0, 2.0 * k, -1.5 * k * c])
            nm.append(f"Unlabeled {3000 + c + (k // 10) * 10}")  # fragments change every 10 frames
            tr.append(c)
            rp.append(-1)
        pts.append(rng.uniform(-2000, 2000, 3))
        nm.append(None)
        tr.append(-1)
        rp.append(-1)
        order = rng.permutation(len(pts))  # un-indexed: any order within a frame
        frames.append(np.array(pts)[order])
        names.append([nm[i] for i in order])
        track += [tr[i] for i in order]
        trace += [rp[i] for i in order]
    session = Session.from_frames(frames, frame_numbers=np.arange(n_frames) + first_frame, fps=120.0, names=names,
                                  units="mm", up_axis="Y")
    track = np.array(track, dtype=np.int32)
    trace = np.array(trace, dtype=np.int32)
    rope = np.zeros((n_frames, 2, 3), dtype=np.float32)
    status = np.full((n_frames, 2), OBSERVED, dtype=np.uint8)
    index = np.full((n_frames, 2), -1, dtype=np.int64)
    frame_of = session.point_frame_index
    for i in np.flatnonzero(trace >= 0):
        rope[frame_of[i], trace[i]] = session.points[i]
        index[frame_of[i], trace[i]] = i
    status[5:8, 1] = INVENTED
    result = TrackResult(frame_numbers=session.frame_numbers, rope=rope, rope_status=status, rope_point_index=index,
                         point_trace=trace, point_track=track, rest_spacing=np.array([100.0]),
                         init_frame=first_frame)
    # the expected character trajectories, worked out from the construction
    expected = np.full((n_frames, 3, 3), np.nan)
    for k in range(n_frames):
        for c in range(3):
            if not (c == 2 and 10 <= k < 15):
                expected[k, c] = char[c] + [0.0, 2.0 * k, -1.5 * k * c]
    return session, result, expected


def test_character_session_from_tracking():
    session, result, expected = tracked_take()
    labelled = export.character_session(session, result)
    dense, names = labelled.to_dense()
    assert names == ["Character_001", "Character_002", "Character_003"]
    np.testing.assert_allclose(dense, expected, atol=1e-3)
    np.testing.assert_array_equal(labelled.frame_numbers, session.frame_numbers)
    assert (labelled.fps, labelled.units, labelled.up_axis) == (120.0, "mm", "Y")


def test_character_dense_of_a_stretch_is_that_stretch_of_the_whole():
    session, result, _ = tracked_take()
    whole = export.character_dense(session, result)
    for k0, k1 in ((0, 30), (8, 17), (10, 15), (29, 30), (4, 4)):
        np.testing.assert_array_equal(export.character_dense(session, result, frames=(k0, k1)), whole[k0:k1])
    assert export.character_dense(session, result, frames=(0, 0)).shape == (0, 3, 3)  # every trajectory's column


def test_labelled_input_keeps_its_labels():
    dense = np.random.default_rng(0).normal(size=(4, 2, 3)).astype(np.float32)
    session = Session.from_dense(dense, names=["LWRA", "RWRA"], fps=100.0, units="m", up_axis="Z")
    result = TrackResult(frame_numbers=session.frame_numbers, rope=np.zeros((4, 0, 3), np.float32),
                         rope_status=np.zeros((4, 0), np.uint8), rope_point_index=np.zeros((4, 0), np.int64),
                         point_trace=np.full(session.n_points, -1, np.int32),
                         point_track=session.fragment_ids.copy(), rest_spacing=np.zeros(0), init_frame=0)
    assert export.character_session(session, result).fragment_names == ["LWRA", "RWRA"]


def test_rope_session_and_observed_only():
    session, result, _ = tracked_take()
    rope = export.rope_session(session, result)
    dense, names = rope.to_dense()
    assert names == ["Rope_01", "Rope_02"]
    np.testing.assert_allclose(dense, result.rope)
    observed = export.rope_session(session, result, observed_only=True).to_dense()[0]
    assert np.isnan(observed[5:8, 1]).all() and np.isfinite(observed[:5, 1]).all()
    np.testing.assert_allclose(observed[:, 0], result.rope[:, 0])


def test_blender_axes():
    session, result, expected = tracked_take()
    labelled = export.export_session(session, result, what="character", axes="blender")
    assert (labelled.units, labelled.up_axis) == ("m", "Z")
    # Y up mm -> Z up m: (x, y, z) -> (x, -z, y) / 1000, worked out by hand
    by_hand = np.stack([expected[..., 0], -expected[..., 2], expected[..., 1]], axis=-1) / 1000.0
    np.testing.assert_allclose(labelled.to_dense()[0], by_hand, atol=1e-6)
    np.testing.assert_allclose(by_hand, units.file_to_blender(expected, "mm", "Y"), atol=1e-12)


@pytest.mark.parametrize("ext", FORMATS)
@pytest.mark.parametrize("what", ["character", "rope"])
def test_export_round_trip(tmp_path, ext, what):
    session, result, _ = tracked_take()
    labelled = export.export_session(session, result, what=what)
    out = export.write_export(labelled, tmp_path / f"out{ext}")
    back = formats.read(out)
    want, want_names = labelled.to_dense()
    got, got_names = back.to_dense()
    assert got_names[:len(want_names)] == want_names
    np.testing.assert_allclose(got[:, :len(want_names)], want, atol=1e-3 if ext != ".c3d" else 1e-4)
    np.testing.assert_array_equal(back.frame_numbers, labelled.frame_numbers)
    assert back.fps == pytest.approx(120.0)
    assert back.units == "mm"


@pytest.mark.filterwarnings("ignore:No analog data found")
def test_c3d_export_read_by_the_c3d_package(tmp_path):
    import c3d

    session, result, expected = tracked_take()
    out = export.write_export(export.character_session(session, result), tmp_path / "body.c3d")
    with open(out, "rb") as fh:
        reader = c3d.Reader(fh)
        labels = [label.strip() for label in reader.point_labels]
        assert labels == ["Character_001", "Character_002", "Character_003"]
        assert reader.point_rate == pytest.approx(120.0)
        assert reader.first_frame == 101 and reader.last_frame == 130
        assert reader.get("POINT:UNITS").string_value.strip() == "mm"
        rows = [points for _i, points, _analog in reader.read_frames()]
    pts = np.array(rows)  # (F, M, 5): x, y, z, residual, cameras
    present = pts[:, :, 3] >= 0
    np.testing.assert_array_equal(present, np.isfinite(expected[:, :, 0]))
    np.testing.assert_allclose(pts[:, :, :3][present], expected[present], atol=1e-3)


def test_bad_requests_are_clear(tmp_path):
    session, result, _ = tracked_take()
    labelled = export.character_session(session, result)
    with pytest.raises(CommandError, match="unknown export format"):
        export.write_export(labelled, tmp_path / "x.bvh")
    with pytest.raises(CommandError, match="--what"):
        export.export_session(session, result, what="skeleton")
    other = Session.from_frames([np.zeros((1, 3))], fps=120.0)
    with pytest.raises(CommandError, match="was it made from this capture file"):
        export.character_dense(other, result)


def remap(result, old, new):
    """`result` (made for session `old`) for session `new`: the same points in another order."""
    from dataclasses import replace

    trace = np.full(new.n_points, -1, np.int32)
    track = np.full(new.n_points, -2, np.int32)
    index = result.rope_point_index.copy()
    for k in range(old.n_frames):
        a, b = old.frame_points(k), new.frame_points(k)
        same = np.all(a[:, None, :] == b[None, :, :], axis=2)  # (q_old, q_new) exact float32 equality
        assert same.sum() == len(a) == len(b)
        i_old, i_new = np.nonzero(same)
        i_old, i_new = i_old + old.offsets[k], i_new + new.offsets[k]
        trace[i_new] = result.point_trace[i_old]
        track[i_new] = result.point_track[i_old]
        for j in range(index.shape[1]):
            if index[k, j] >= 0:
                index[k, j] = i_new[list(i_old).index(index[k, j])]
    return replace(result, point_trace=trace, point_track=track, rope_point_index=index)


def test_export_command_from_a_track_folder(tmp_path):
    from ropemocap_addon.core import cli
    from ropemocap_addon.core.commands.track import write_track_outputs

    session, result, expected = tracked_take()
    capture = tmp_path / "take.c3d"
    formats.write(session, capture)
    read_back = formats.read(capture)  # what `track` saw: the file's own points (own order) and its path
    track_dir = write_track_outputs(remap(result, session, read_back), read_back, tmp_path / "tracked")
    out = tmp_path / "body.trc"
    assert cli.main(["export", str(track_dir), "--out", str(out)]) == 0  # the capture found via report.json
    back = formats.read(out)
    assert back.to_dense()[1] == ["Character_001", "Character_002", "Character_003"]
    np.testing.assert_allclose(back.to_dense()[0], expected, atol=1e-3)
    rope_out = tmp_path / "rope.csv"
    assert cli.main(["export", str(track_dir), "--session", str(capture), "--out", str(rope_out),
                     "--what", "rope", "--axes", "blender"]) == 0
    rope = formats.read(rope_out)
    assert rope.units == "m"
    np.testing.assert_allclose(rope.to_dense()[0], units.file_to_blender(result.rope, "mm", "Y"), atol=1e-5)


def test_export_command_errors_are_one_line(tmp_path, capsys):
    from ropemocap_addon.core import cli

    assert cli.main(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.c3d")]) == 2
    err = capsys.readouterr().err
    assert "not a 'track' output folder" in err and "Traceback" not in err
