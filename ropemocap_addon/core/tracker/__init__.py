"""The rope tracker (thesis chapter 3 and our default method).

``track(session, selection, init_frame, params=TrackParams(), progress=None) -> TrackResult``;
see :mod:`.pipeline` for the stages, :mod:`.methods` for the methods as objects, :mod:`.params` for the
defaults. What every method shares is here at the top (api, params, errors, state, tracklets, selection and
autodetect, init_phase, chain, assign, geometry, character); one subpackage per method:
:mod:`.thesis` (chapter 3 as written, and its ambiguities), :mod:`.online` (the default online method),
:mod:`.offline` (the default offline method: fragment labelling and gap repair).
"""

from .api import INVENTED, OBSERVED, RopeSelection, TrackParams, TrackResult
from .errors import Cancelled, TrackError
from .pipeline import track

__all__ = ["INVENTED", "OBSERVED", "Cancelled", "RopeSelection", "TrackError", "TrackParams", "TrackResult", "track"]
