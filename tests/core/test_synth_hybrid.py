"""The real-data hybrid reads ezc3d's Vicon.c3d (kept in tests/data) and holds the rope in its hand."""

import numpy as np
import pytest

from ropemocap_addon.core.synth import generate
from ropemocap_addon.core.synth.corruption import CHARACTER, ROPE
from ropemocap_addon.core.synth.hybrid import HAND_MARKER, HOLD_S, vicon_path

VICON = vicon_path()
pytestmark = pytest.mark.skipif(not VICON.is_file(), reason=f"real capture not found: {VICON} "
                                "($ROPEMOCAP_VICON_C3D names a missing file?)")


@pytest.fixture(scope="module")
def hybrid():
    return generate("vicon_hybrid", seed=0, units="mm")


def _c3d_markers():
    import c3d

    with open(VICON, "rb") as f:
        r = c3d.Reader(f)
        labels = [x.strip() for x in r.point_labels]
        data = np.array([p for _, p, _ in r.read_frames()])
    return labels, data, r


def test_hybrid_body_is_the_real_capture(hybrid):
    session, truth = hybrid
    labels, data, _ = _c3d_markers()
    assert truth.character_names == labels
    hold = int(round(HOLD_S * 100))
    assert session.fps == 100.0 and truth.n_frames == hold + len(data) == hold + 580
    xyz, ok = data[..., :3], data[..., 3] >= 0
    # c3d (x, y, z) Z up, mm  ->  Motive (x, z, -y) Y up, mm
    expect = np.stack([xyz[..., 0], xyz[..., 2], -xyz[..., 1]], axis=-1)
    got = truth.character[hold:]
    np.testing.assert_allclose(got[ok], expect[ok], atol=1e-3)
    assert np.all(np.isnan(got[~ok]))
    np.testing.assert_allclose(truth.character[:hold][:, ok[0]], np.broadcast_to(expect[0][ok[0]],
                                                                               (hold, ok[0].sum(), 3)))


def test_hybrid_missing_real_samples_stay_missing(hybrid):
    session, truth = hybrid
    _, data, _ = _c3d_markers()
    hold = int(round(HOLD_S * 100))
    f = session.point_frame_index
    body = truth.point_kind == CHARACTER
    seen = np.zeros(truth.character.shape[:2], bool)
    seen[f[body], truth.point_marker[body]] = True
    assert not np.any(seen[hold:][data[..., 3] < 0])


def test_hybrid_rope_hangs_from_the_hand_and_moves_with_it(hybrid):
    session, truth = hybrid
    hand = truth.character[:, truth.character_names.index(HAND_MARKER)]
    d = np.linalg.norm(truth.rope[:, 0] - hand, axis=1)  # first rope marker, 7.5 cm down the rope
    assert d.max() < 40 + 75 + 1  # mm: grip 4 cm off the knuckle, then half a marker spacing of rope
    assert np.ptp(truth.rope[:, 0, 1]) > 500  # the real hand lifts the rope by more than half a metre
    idle = truth.rope[: truth.idle_end_index + 1]
    assert np.abs(np.diff(idle, axis=0)).max() < 0.05  # mm per frame: still
    rope_pts = (truth.point_kind == ROPE).sum()
    assert rope_pts > 0.95 * truth.rope.shape[0] * truth.rope.shape[1]
