"""Automatic rope detection (core/tracker/autodetect.py via selection.detect_rope).

Hand-made still scenes whose answer is known by construction, the sample sessions scored
against their ground truth (Truth.point_kind), and real captures with no rope (must refuse).
"""

from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.session import Session
from ropemocap_addon.core.synth import Truth
from ropemocap_addon.core.tracker import RopeSelection, TrackError, TrackParams, autodetect, track
from ropemocap_addon.core.tracker.init_phase import follow_average
from ropemocap_addon.core.tracker.params import resolve
from ropemocap_addon.core.tracker.selection import AUTO_MIN_CONFIDENCE, detect_rope

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_sessions"
DATA = ROOT / "tests" / "data"
SPACING = 0.2  # m


def still_session(points_m, n_frames=40, names=None):
    """One still frame repeated (metres, Y up) -> Session; names default to 'p0', 'p1', ..."""
    pts = np.asarray(points_m, dtype=np.float64)
    names = names or [f"p{i}" for i in range(len(pts))]
    return Session.from_frames([pts] * n_frames, fps=120.0, names=[names] * n_frames, units="m", up_axis="Y")


def detect(session, k=0):
    res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k)
    return detect_rope(session, k, res)


def hanging_then_floor(n_hanging=6, n_floor=6, top=(0.0, 1.1, 0.0)):
    """(R, 3) m, Y up: markers SPACING apart along a rope hanging straight down from `top` and then
    lying along +x on the floor (y = 0.005). The last hanging marker is at y = 0.1; the rope runs
    0.095 m further down and 0.105 m along the floor to the next marker, so the chord across the
    bend is √(0.095² + 0.105²) = 0.142 m, shorter than the 0.2 m of rope between them."""
    x0, y0, z0 = top
    hang = [(x0, y0 - SPACING * j, z0) for j in range(n_hanging)]
    down = (y0 - SPACING * (n_hanging - 1)) - 0.005  # rope still to go down to the floor
    first_floor_x = x0 + (SPACING - down)
    floor = [(first_floor_x + SPACING * j, 0.005, z0) for j in range(n_floor)]
    return np.array(hang + floor)


def hand_cluster(near, offset):
    """4 markers of a hand (within 6 cm of each other) at `offset` from the point `near`."""
    c = np.asarray(near) + np.asarray(offset)
    return c + np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.045, 0.02], [0.03, -0.03, 0.04]])


def body_blob(rng, n=30, centre=(1.5, 1.0, 0.0)):
    """Markers of a standing body: clusters (head, hands, feet, torso) at varied distances."""
    parts = [(0, 1.7, 0), (-0.4, 1.0, 0), (0.4, 1.0, 0), (-0.1, 0.05, 0), (0.1, 0.05, 0), (0, 1.3, 0)]
    pts = [np.asarray(centre) + np.asarray(p) + rng.normal(0, 0.04, 3) for p in parts for _ in range(n // 6)]
    return np.array(pts)


# --- the pieces, on numbers worked out by hand ------------------------------------------------------

def test_edge_weights_straight_bent_and_too_long():
    s = 0.2
    d = np.array([[0.0, 0.2, 0.15, 0.11, 0.215, 0.197]])
    d = np.vstack([d, np.zeros((5, 6))])
    w = autodetect.edge_weights(d, s)[0]
    assert np.isnan(w[0])  # itself
    assert w[1] == 1.0 and w[5] == 1.0  # ≈ s (within 3 % + 4 mm)
    # bent: 0.15 m lies between 0.6·s = 0.12 and s·0.97 − 0.004 = 0.19 -> 0.7·(0.15 − 0.12)/(0.19 − 0.12)
    assert w[2] == pytest.approx(0.7 * 0.03 / 0.07)
    assert np.isnan(w[3])  # shorter than 0.6·s: not consecutive markers
    assert np.isnan(w[4])  # 0.215 > s·1.03 + 0.004 = 0.210: a chord never exceeds the arc


def test_candidate_spacings_include_the_rope_spacing():
    rng = np.random.default_rng(1)
    rope = np.stack([np.zeros(10), 2.0 - 0.17 * np.arange(10), np.zeros(10)], 1)
    pts = np.vstack([rope, body_blob(rng)])
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(2))
    spacings = autodetect.candidate_spacings(d)
    assert len(spacings) <= autodetect.N_SPACINGS
    assert min(abs(c - 0.17) for c in spacings) < 1e-9  # the median of the rope's 18 chords of 0.17 m


def test_crowding_counts_neighbours_within_six_tenths_of_the_spacing():
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [0.5, 0, 0], [0.61, 0, 0]])
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(2))
    assert autodetect.crowding(d, 0.2).tolist() == [1, 1, 1, 1]  # 0.1 and 0.11 < 0.12
    assert autodetect.crowding(d, 0.15).tolist() == [0, 0, 0, 0]  # < 0.09: none


# --- hand-made scenes ---------------------------------------------------------------------------------

def test_rope_bending_onto_the_floor_is_found_whole():
    rope = hanging_then_floor()
    chord = np.linalg.norm(rope[6] - rope[5])
    assert chord == pytest.approx(np.hypot(0.095, 0.105))
    assert chord < 0.9 * SPACING  # the bend's chord is shorter than the spacing (the old detector broke here)
    rng = np.random.default_rng(0)
    pts = np.vstack([rope, body_blob(rng, centre=(2.5, 0.0, 0.0))])
    idx, note = detect(still_session(pts))
    assert idx.tolist() == list(range(len(rope)))
    assert "confidence" in note and "bend" in note


def test_hand_beside_the_top_end_is_never_taken():
    rope = hanging_then_floor()
    # a hand cluster one spacing above the top end, straight on the rope's line: the chain could run on
    hand = hand_cluster(rope[0], (0.0, SPACING, 0.0))
    rng = np.random.default_rng(2)
    pts = np.vstack([rope, hand, body_blob(rng, centre=(2.5, 0.0, 0.0))])
    idx, note = detect(still_session(pts))
    assert idx.tolist() == list(range(len(rope)))  # every rope marker, no hand marker
    assert "uncertain" in note  # ... and it says that end is next to something


def test_a_chord_longer_than_the_spacing_splits_the_chain():
    # 7 markers 0.2 m apart, then a 0.3 m jump (impossible on a rope: chord > arc), then 4 more
    a = np.stack([np.zeros(7), 2.0 - SPACING * np.arange(7), np.zeros(7)], 1)
    b = a[-1] + np.stack([np.zeros(4), -0.3 - SPACING * np.arange(4), np.zeros(4)], 1)
    det = autodetect.detect_chain(np.vstack([a, b]), up_index=1)
    assert sorted(det.path) == list(range(7))  # the longer piece, not the two joined
    # the other piece (3 straight chords against 6) is a rival: uniqueness 1 − 3/6
    assert det.uniqueness == pytest.approx(0.5)


def test_only_a_body_is_refused_with_what_to_do():
    rng = np.random.default_rng(3)
    with pytest.raises(TrackError, match=r"automatic detection.*--select-ids"):
        detect(still_session(body_blob(rng, n=36)))


def test_moving_points_are_refused():
    rope = hanging_then_floor()
    frames = [rope + np.array([0.02 * k, 0, 0]) for k in range(40)]  # 2 cm a frame: not still
    names = [[f"p{i}" for i in range(len(rope))]] * 40
    s = Session.from_frames(frames, fps=120.0, names=names, units="m", up_axis="Y")
    with pytest.raises(TrackError, match="no still chain"):
        detect(s)


def test_millimetre_z_up_file_gives_the_same_answer():
    rope = hanging_then_floor()
    rng = np.random.default_rng(0)
    pts = np.vstack([rope, body_blob(rng, centre=(2.5, 0.0, 0.0))])
    zup = pts[:, [0, 2, 1]] * np.array([1, -1, 1]) * 1000.0  # Y-up metres -> Z-up millimetres
    s = Session.from_frames([zup] * 40, fps=120.0, names=[[f"p{i}" for i in range(len(pts))]] * 40,
                            units="mm", up_axis="Z")
    idx, _ = detect(s)
    assert idx.tolist() == list(range(len(rope)))


# --- sample sessions against their ground truth ----------------------------------------------------

SCENARIOS = ["jump_rope", "ribbon_swing", "hook_pickup", "whip", "floor_drag", "vicon_hybrid"]


@pytest.fixture(scope="module")
def samples():
    out = {}
    for name in SCENARIOS:
        out[name] = (formats.read(SAMPLES / f"{name}.csv"), Truth.load(SAMPLES / f"{name}.truth.npz"))
    return out


def followable_rope_points(session, truth, k):
    """The truth's rope points at frame index k that the init phase can follow through its window
    (at most max_temp_markers temporary markers): a marker hidden for most of the window cannot be a
    trace, whoever selects it."""
    res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k)
    o0, o1 = int(session.offsets[k]), int(session.offsets[k + 1])
    rope_here = o0 + np.flatnonzero(truth.point_kind[o0:o1] == 0)
    idx, _ = follow_average(session, rope_here, k, res.init_window, res.units(res.gamma_m))
    return rope_here, rope_here[(idx < 0).sum(axis=0) <= res.max_temp_markers]


def precision_recall(session, truth, k):
    """Detect at frame index k -> (precision, recall, confidence, detected rope marker numbers sorted,
    the longest run of consecutive followable rope markers) against the truth, or None when the
    detector refuses. Recall is over the longest followable run: a marker hidden for most of the init
    window cuts the chain there (the shorter piece is left out; the init phase could not follow it)."""
    try:
        idx, note = detect(session, k)
    except TrackError:
        return None
    rope_here, followable = followable_rope_points(session, truth, k)
    markers = np.sort(truth.point_marker[followable])
    runs = np.split(markers, np.flatnonzero(np.diff(markers) != 1) + 1)
    longest = max(runs, key=len)
    got = np.sort(truth.point_marker[idx[np.isin(idx, rope_here)]])
    conf = float(note.split("confidence ")[1].split()[0])
    return np.isin(idx, rope_here).mean(), np.isin(longest, got).mean(), conf, got, longest


def idle_frames(session, truth):
    """The idle frame and three others whose whole init window lies in the opening idle stretch."""
    window = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames).init_window
    last = truth.idle_end_index - window + 1
    return [truth.idle_index] + np.linspace(0, last, 3).round().astype(int).tolist()


@pytest.mark.parametrize("name", SCENARIOS)
def test_sample_session_idle_frames_give_exactly_the_rope(samples, name):
    session, truth = samples[name]
    for k in idle_frames(session, truth):
        got = precision_recall(session, truth, k)
        assert got is not None, f"{name}: refused at frame index {k}"
        precision, recall, conf, markers, longest = got
        assert precision == 1.0, f"{name} k={k}: a character marker was taken"
        assert recall == 1.0, f"{name} k={k}: recall {recall:.2f} of the followable rope markers"
        assert markers.tolist() == longest.tolist()  # one unbroken run along the rope
        if k == truth.idle_index:  # every rope marker is seen at and after the idle frame
            assert len(markers) == truth.rope.shape[1]
        assert conf >= AUTO_MIN_CONFIDENCE


@pytest.mark.parametrize("name", SCENARIOS)
def test_sample_session_mid_motion_refuses_or_is_right(samples, name):
    session, truth = samples[name]
    window = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames).init_window
    k = min(session.n_frames - window - 1, (truth.idle_end_index + session.n_frames) // 2)
    got = precision_recall(session, truth, k)
    assert got is None or got[0] == 1.0


def test_track_with_auto_selection_orders_the_jump_rope_like_the_truth(samples):
    session, truth = samples["jump_rope"]
    r = track(session, RopeSelection(kind="auto"), truth.idle_frame, TrackParams(method="thesis", online=True))
    k = truth.idle_index
    names = [session.fragment_names[session.fragment_ids[i]] for i in r.rope_point_index[k]]
    assert names == list(truth.rope_names_at_idle)
    assert any("confidence" in n for n in r.notes)


# --- real captures: no rope there ------------------------------------------------------------------

REAL = ["ezc3d/Vicon.c3d", "ezc3d/Qualisys.c3d", "optitrack-motive-file-converter/test_markers_enabled.csv",
        "hmv-s16/sample_optitrack_take.csv"]


@pytest.mark.parametrize("rel", REAL)
def test_real_captures_without_a_rope_are_refused(rel):
    path = DATA / rel
    session = formats.read(path)
    window = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames).init_window
    for k in np.linspace(0, session.n_frames - window, 4).astype(int).tolist():
        with pytest.raises(TrackError, match=r"automatic detection.*select"):
            detect(session, k)


def test_single_hand_marker_off_the_rope_line_in_the_air_is_not_taken():
    rope = hanging_then_floor()
    # one lone marker exactly one spacing from the top end, at a right angle to the hanging rope (in the
    # air a rope at rest does not turn sharply; only the floor turns it)
    hand = rope[0] + np.array([SPACING, 0.0, 0.0])
    idx, _ = detect(still_session(np.vstack([rope, hand])))
    assert idx.tolist() == list(range(len(rope)))


@pytest.mark.parametrize("n, accepted", [(7, False), (8, True)])
def test_confidence_needs_eight_clean_markers(n, accepted):
    # a clean straight chain: regularity 1, uniqueness 1, markers (n - 3) / 7 -> 0.571 and 0.714
    rope = np.stack([np.zeros(n), 2.0 - SPACING * np.arange(n), np.zeros(n)], 1)
    det = autodetect.detect_chain(rope, up_index=1)
    assert det.confidence == pytest.approx((n - 3) / 7)
    if accepted:
        idx, note = detect(still_session(rope))
        assert len(idx) == n and f"confidence {(n - 3) / 7:.2f}" in note
    else:
        with pytest.raises(TrackError, match="automatic detection is unsure"):
            detect(still_session(rope))


@pytest.mark.parametrize("seed", [0, 4])
def test_rope_inside_a_cloud_of_body_markers_takes_no_body_marker(seed):
    # the kinematic take: 44 body markers scattered around the hanging rope, a hand marker 5 cm
    # from each rope end (those ends are left out: prefer a missing end to a hand marker)
    from ropemocap_addon.core.bench.kinematic_take import make_take

    session, truth = make_take(seconds=1.0, seed=seed)
    k = int(np.searchsorted(session.frame_numbers, truth.idle_frame))
    idx, note = detect(session, k)
    assert np.all(truth.point_kind[idx] == 0)
    markers = np.sort(truth.point_marker[idx])
    assert np.all(np.diff(markers) == 1) and len(markers) >= 9  # one unbroken run along the rope
    assert "uncertain" in note
