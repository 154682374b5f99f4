"""The tracking methods as objects: what each does at init and while tracking, and which offline stages
follow it. The pipeline asks :func:`method_for` and never branches on a method's name.

* :data:`THESIS` -- Porter (2012) chapter 3 as written (:mod:`.thesis.tracking`): its own init (traces with too
  many temporary markers in the window are dropped), online, nothing offline.
* :data:`CAUSAL` -- the default online method (:mod:`.online.tracking`): every selected point kept, each frame
  decided from the past only (what a live preview needs).
* :data:`FRAGMENTS` -- the default offline method (:mod:`.offline.fragment_labelling`): every selected point kept,
  whole fragments labelled the surest first (and again in the order the refused markers show, when that
  labelling explains more: :mod:`.offline.order_evidence`), then the body markers the rope rode let go and
  the gaps repaired from both sides.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import Cancelled
from .init_phase import init_from_selection, initialise
from .offline.fragment_labelling import label_fragments
from .offline.order_evidence import order_with_refusals
from .online.tracking import track_default
from .state import refine_rest_spacing
from .thesis.tracking import track_thesis


@dataclass(frozen=True)
class Method:
    """One way of tracking. `initialise(session, points, k0, res, tracklets) -> InitResult`;
    `track(session, tracklets, init, res, arrays, k0, progress)` fills the RopeArrays and returns the
    InitResult it tracked from (None: `init` itself; a method may put the traces in another order)."""

    name: str
    initialise: Callable
    track: Callable
    #: offline stages after tracking: body-marker claims let go, gap repair from both sides
    offline: bool
    #: the rest spacing re-measured from the chords the tracking observed (it keeps every selected
    #: marker, so its spacing estimate at init may come from a single frame)
    refine_rest: bool


def _track_thesis(session, tracklets, init, res, arrays, k0, progress):
    track_thesis(session, init, res, arrays, k0, progress)


def _track_fragments(session, tracklets, init, res, arrays, k0, progress):
    """Label (:func:`_label`); then, where the fragments the labelling refused read the rope order
    otherwise (offline/order_evidence.py), label again in that order and keep the labelling that explains
    more of the take's samples. Returns the InitResult of the order kept."""
    reached = [0.0]

    def tick(share):  # the pipeline's rope stage is 0 .. 0.7 of the progress; False there cancels
        reached[0] = max(reached[0], share)  # a labelling in another order does not move the bar back
        if progress is not None and progress(0.7 * reached[0]) is False:
            raise Cancelled()

    lab = _label(session, tracklets, init, res, arrays, tick)
    kept = init
    for _ in range(REORDER_ROUNDS):
        order, longest = order_with_refusals(lab, kept, session)
        what = "rope order"
        if order is None:
            # the order stands; its rest spacings are lower bounds the labelling gated the reach with, and
            # the refused markers may show a link longer than that (their chords are less the marker noise)
            if not np.any(np.diagonal(longest, 1) > kept.rest_spacing):
                break
            order, what = np.arange(len(kept.init_points)), "rest spacing"
        other = dataclasses.replace(kept, longest=longest).reordered(order, session.metres_per_unit)
        arrays.reset(0, session.n_frames)
        lab_other = _label(session, tracklets, other, res, arrays, tick)
        if lab_other.held_samples() <= lab.held_samples():
            arrays.reset(0, session.n_frames)
            lab.write(arrays)
            break
        note = (f"init: {what} read again from the markers the labelling refused before "
                "(it labels more of the take)")
        if note not in other.notes:
            other.notes.append(note)
        kept, lab = other, lab_other
    return kept


#: the order is read again at most this many times
REORDER_ROUNDS = 3


def _label(session, tracklets, init, res, arrays, tick):
    """Label, and once more if the labelling saw the rope longer between two markers than the init frame
    said: a chord at the init frame is only a lower bound on the rope between two markers (a rope hanging
    in a curve is longer), and a bound too short refuses the markers of that rope once it is pulled taut.
    Returns the last FragmentLabeller (its labelling is in `arrays`)."""
    rest = init.rest_spacing.astype(np.float64)
    for _ in range(RELABEL_PASSES):
        lab = label_fragments(session, tracklets, init.init_points, rest, res, arrays, tick)
        longer = refine_rest_spacing(arrays, rest)
        if not np.any(longer > rest + res.units(res.spacing_tol_m)):
            return lab
        arrays.reset(0, session.n_frames)
        rest = longer
    return label_fragments(session, tracklets, init.init_points, rest, res, arrays, tick)


#: the labelling is redone at most this many times with the spacing it measured (each pass can only
#: lengthen it: it converges in one or two)
RELABEL_PASSES = 3


THESIS = Method("thesis", initialise, _track_thesis, offline=False, refine_rest=False)
CAUSAL = Method("default online", init_from_selection, track_default, offline=False, refine_rest=True)
FRAGMENTS = Method("default offline", init_from_selection, _track_fragments, offline=True, refine_rest=True)


def method_for(res) -> Method:
    """The method for resolved parameters (params.Resolved: `method` and `online`)."""
    if res.method == "thesis":
        return THESIS
    return CAUSAL if res.online else FRAGMENTS
