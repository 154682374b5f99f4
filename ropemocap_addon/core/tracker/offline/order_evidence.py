"""The rope order judged again after the labelling, by the fragments the labelling refused.

At init the order is the path with the least total *longest chord* the selected fragments show
(init_phase.init_from_selection). Where the rope lies in a heap or a U at the init frame and those
fragments end before it stretches out, two markers far apart along the rope can look like neighbours:
their chords never told. The labelling that follows keeps each trace on its own marker, but holds every
two traces within the reach that order gives them, so it refuses the fragments that would show the rope
longer between them than the order says: a trace's returning marker, once the rope pulls out.

Those refusals are chords too, once it is known whose marker the refused fragment is without the order:
a fragment that begins (or ends) within a few frames of its trace's own labelled sample, where that
sample's own velocity puts it, within a bound under half the spacing to the trace's neighbours and
with no other point of that frame as near, is that trace's marker (the marker's own motion says so,
which the order does not enter). Its distances to the labelled traces over its life are chords of the
rope between them. The order is read again from the longest chords with those added
(:func:`order_with_refusals`); when it changes, the take is labelled again in that order, and the
labelling that explains more of the take's samples is kept (methods._track_fragments).
"""

from __future__ import annotations

import numpy as np

from ..chain import END_TIE_M, chain_order_from_distances, orient_high_end_first


def own_motion_marker(lab, t: int, j: int) -> bool:
    """Whether fragment t is trace j's marker by j's own motion alone: at t's first (last) frame, j's
    labelled sample just before (after) it, moved on by its own velocity, puts it within a bound
    (marker noise + ½·a_max·gap², FragmentLabeller.own_extrapolation) under half j's spacing, and no
    other point of that frame is as near."""
    tl = lab.tl
    for side, k in ((-1, int(tl.first[t])), (1, int(tl.last[t]))):
        got = lab.own_extrapolation(j, k, side)
        if got is None:
            continue
        _kb, guess, bound, moving = got
        if not moving or bound >= 0.5 * lab.spacing[j]:
            continue
        x = tl.positions(lab.points, [t], [k])[0, 0]
        if np.sqrt(np.sum((x - guess) ** 2)) > bound:
            continue
        frame = lab.points[lab.offsets[k]:lab.offsets[k + 1]].astype(np.float64)
        near = np.sqrt(np.sum((frame - guess) ** 2, axis=1)) <= bound
        if np.count_nonzero(near) == 1:
            return True
    return False


def refused_chords(lab) -> np.ndarray:
    """(R, R) float64 the longest chord between two traces shown by fragments the labeller `lab` refused
    for reach alone and that are their trace's marker by its own motion (:func:`own_motion_marker`), less
    the marker noise; 0 where none shows one."""
    n = lab.n_traces
    chords = np.zeros((n, n))
    for t, j in lab.reach_refused:
        if lab.label[t] >= 0 or lab.held_on(j, int(lab.tl.first[t]), int(lab.tl.last[t])) \
                or not own_motion_marker(lab, t, j):
            continue
        _x, _frames, _held, chord = lab.evidence(t)
        longest = np.max(np.where(np.isfinite(chord), chord, -np.inf), axis=0) - lab.noise  # (R,)
        longest[j] = 0.0
        chords[j] = np.maximum(chords[j], longest)
        chords[:, j] = np.maximum(chords[:, j], longest)
    return chords


def order_with_refusals(lab, init, session):
    """((R,) the traces' order (indices into `init`'s), (R, R) the longest chords it was read from): the
    longest chords of the selection and those the labelling `lab` refused; (None, that) when the order is
    `init`'s own (either way along the rope)."""
    longest = np.maximum(init.longest, refused_chords(lab))
    pts0 = session.points[init.init_points].astype(np.float64)
    order = orient_high_end_first(chain_order_from_distances(longest), pts0, session.up_index,
                                  END_TIE_M / session.metres_per_unit)
    same = np.arange(len(order))
    if np.array_equal(order, same) or np.array_equal(order, same[::-1]):
        return None, longest
    return order, longest
