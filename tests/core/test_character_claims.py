"""Offline, a rope trace's claim of a body marker's fragment is found from the fragments around it.

Hand-made takes: a slow body marker seen as three fragments (a Motive-style new ID after each
short gap), a rope marker gone for a while; the rope trace is made to ride the body marker's middle
fragment, as the tracker did on the sample sessions when the rope swung past the chest.
"""

import numpy as np

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker import TrackParams
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED
from ropemocap_addon.core.tracker.character import link_character, rope_claims_on_character
from ropemocap_addon.core.tracker.params import resolve
from ropemocap_addon.core.tracker.state import RopeArrays
from ropemocap_addon.core.tracker.tracklets import build

F = 60
FPS = 120.0


def _take(fragments):
    """fragments: name -> (first, last, (F, 3) path) -> (Session, column of each name)."""
    names = list(fragments)
    dense = np.full((F, len(names), 3), np.nan)
    for c, name in enumerate(names):
        first, last, path = fragments[name]
        dense[first:last + 1, c] = path[first:last + 1]
    return Session.from_dense(dense, names=names, fps=FPS, units="m", up_axis="Y"), names


def _points_of(session, name):
    ids = session.fragment_ids
    return np.flatnonzero(np.asarray(session.fragment_names)[ids] == name)


def _claims(session, rope_fragments, trace_observed, selected=()):
    """point_trace with trace 0 on the named fragments; observed (F, 1) from trace_observed (frames)."""
    res = resolve(TrackParams(), FPS, 1.0, F)
    tracklets = build(session, res.units(res.jump_m))
    point_trace = np.full(session.n_points, -1, np.int32)
    for name in rope_fragments:
        point_trace[_points_of(session, name)] = 0
    observed = np.zeros((F, 1), bool)
    observed[trace_observed, 0] = True
    return rope_claims_on_character(session.points, session.offsets, tracklets, point_trace, observed, res,
                                    selected=selected), \
        tracklets, point_trace, res


t = np.arange(F)
BODY = np.stack([1.0 + 0.002 * t + 2e-5 * t * t, 1.2 + 0.001 * t, np.zeros(F)], axis=1)  # 0.24 m/s, speeding up
ROPE = np.stack([0.5 + 0.02 * t, 1.0 + 0.01 * np.sin(t / 5.0), np.zeros(F)], axis=1)  # a swing


def test_a_body_marker_ridden_through_the_ropes_occlusion_is_let_go():
    session, _ = _take({"C1": (0, 19, BODY), "C2": (21, 38, BODY), "C3": (40, 59, BODY),
                        "R1": (0, 9, ROPE), "R2": (50, 59, ROPE)})
    observed = np.r_[0:10, 21:39, 50:60]
    flagged, tracklets, point_trace, res = _claims(session, ["R1", "C2", "R2"], observed)
    np.testing.assert_array_equal(np.flatnonzero(flagged), _points_of(session, "C2"))
    # released, the body marker is one character trajectory again
    arrays = RopeArrays(F, 1, session.n_points)
    arrays.point_trace[:] = point_trace
    arrays.status[observed, 0] = OBSERVED
    arrays.pidx[:] = -1
    arrays.release_points(np.flatnonzero(flagged), session.offsets)
    assert (arrays.status[21:39, 0] == INVENTED).all() and (arrays.status[50:, 0] == OBSERVED).all()
    track = link_character(session.points, session.offsets, tracklets, arrays.point_trace, res)
    body = np.concatenate([_points_of(session, n) for n in ("C1", "C2", "C3")])
    assert len(np.unique(track[body])) == 1 and track[body[0]] >= 0


def test_claims_that_are_the_ropes_own_are_kept():
    # the rope's own fragments, the body marker nowhere near
    session, _ = _take({"C1": (0, 59, BODY), "R1": (0, 19, ROPE), "R2": (21, 38, ROPE), "R3": (40, 59, ROPE)})
    flagged, *_ = _claims(session, ["R1", "R2", "R3"], np.r_[0:20, 21:39, 40:60])
    assert not flagged.any()
    # the body marker's middle fragment, but taken right after the trace's own sample: its marker's next
    # fragment as far as this test can tell (a rope end flickering beside its hand)
    session, _ = _take({"C1": (0, 19, BODY), "C2": (21, 38, BODY), "C3": (40, 59, BODY), "R1": (0, 20, ROPE)})
    flagged, *_ = _claims(session, ["R1", "C2"], np.r_[0:21, 21:39])
    assert not flagged.any()
    # a fragment with nothing off the rope before it: kept
    session, _ = _take({"C2": (21, 38, BODY), "C3": (40, 59, BODY), "R1": (0, 9, ROPE)})
    flagged, *_ = _claims(session, ["R1", "C2"], np.r_[0:10, 21:39])
    assert not flagged.any()



def test_ribbon_swing_body_marker_ridden_in_a_held_back_gap_stays_off_the_rope():
    """The sample session where this was found: markers 6-7 of the ribbon held back 100 frames from frame
    580; the trace of marker 6 took the chest marker passing where marker 6 would be, 57 frames. Those
    were samples a claim had filled back to before itself, left behind when the claim was reverted; the
    revert now undoes them (test_tracker_default), and the release above need not act here. Nothing the
    rope keeps is a body point, and the gap is repaired near the truth."""
    from ropemocap_addon.core.bench import accuracy, gaps, labelling
    from ropemocap_addon.core.bench.gaps import Gap
    from ropemocap_addon.core.tracker import RopeSelection, track

    session, truth = accuracy.load_sample(accuracy.find_sessions(["ribbon_swing"])[0])
    table = gaps.rope_point_table(session.point_frame_index, truth.point_kind, truth.point_marker,
                                  truth.point_merged, session.n_frames, truth.rope.shape[1], alone=True)
    start = int(np.searchsorted(session.frame_numbers, 580))
    gapped, keep = gaps.hold_back(session, table, [Gap(first_marker=6, n_markers=2, start=start, length=100)])
    result = track(gapped, RopeSelection(kind="ids", names=list(truth.rope_names_at_idle)), int(truth.idle_frame),
                   TrackParams(method="default", online=False))
    kind = truth.point_kind[keep]
    assert not ((result.point_trace >= 0) & (kind != 0)).any()
    # ... and the gap is repaired near the truth rather than along the chest marker
    _, marker_trace = labelling.match_traces(result.point_trace, kind, truth.point_marker[keep], result.n_traces,
                                             truth.rope.shape[1])
    err = np.linalg.norm(result.rope[start:start + 100, marker_trace[6]] - truth.rope[start:start + 100, 6], axis=1)
    assert err.max() * session.metres_per_unit < 0.5


def test_the_users_selected_fragment_is_never_let_go():
    """A trace that got nothing but its selected fragment: invented before and after it, the fragment joined on
    both sides to its own marker's unlabelled fragments, just as a body marker ridden through an occlusion.
    Unselected, that claim is let go; the user's selection is kept."""
    session, _ = _take({"M1": (0, 19, ROPE), "M2": (21, 38, ROPE), "M3": (40, 59, ROPE)})
    flagged, *_ = _claims(session, ["M2"], np.r_[21:39])
    np.testing.assert_array_equal(np.flatnonzero(flagged), _points_of(session, "M2"))
    picked = _points_of(session, "M2")[5]
    flagged, *_ = _claims(session, ["M2"], np.r_[21:39], selected=[picked])
    assert not flagged.any()
