"""The tracking methods as objects: what each does at init and while tracking, and which offline stages
follow it. The pipeline asks :func:`method_for` and never branches on a method's name.

* :data:`THESIS` -- Porter (2012) chapter 3 as written (:mod:`.thesis`): its own init (traces with too
  many temporary markers in the window are dropped), online, nothing offline.
* :data:`CAUSAL` -- the default online method (:mod:`.default`): every selected point kept, each frame
  decided from the past only (what a live preview needs).
* :data:`FRAGMENTS` -- the default offline method (:mod:`.fragment_labelling`): every selected point kept,
  whole fragments labelled the surest first, then the body markers the rope rode let go and the gaps
  repaired from both sides.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .default import track_default
from .fragment_labelling import label_fragments
from .init_phase import init_from_selection, initialise
from .thesis import track_thesis


@dataclass(frozen=True)
class Method:
    """One way of tracking. `initialise(session, points, k0, res, tracklets) -> InitResult`;
    `track(session, tracklets, init, res, arrays, k0, progress)` fills the RopeArrays."""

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
    label_fragments(session, tracklets, init.init_points, init.rest_spacing, res, arrays)


THESIS = Method("thesis", initialise, _track_thesis, offline=False, refine_rest=False)
CAUSAL = Method("default online", init_from_selection, track_default, offline=False, refine_rest=True)
FRAGMENTS = Method("default offline", init_from_selection, _track_fragments, offline=True, refine_rest=True)


def method_for(res) -> Method:
    """The method for resolved parameters (params.Resolved: `method` and `online`)."""
    if res.method == "thesis":
        return THESIS
    return CAUSAL if res.online else FRAGMENTS
