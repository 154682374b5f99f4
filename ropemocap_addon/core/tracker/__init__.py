"""The rope tracker (thesis chapter 3 and our default method).

``track(session, selection, init_frame, params=TrackParams(), progress=None) -> TrackResult``;
see :mod:`.pipeline` for the stages, :mod:`.thesis` for the thesis method and its
ambiguities, :mod:`.default` for the default method, :mod:`.params` for the defaults.
"""

from .api import INVENTED, OBSERVED, RopeSelection, TrackParams, TrackResult
from .errors import Cancelled, TrackError
from .pipeline import track

__all__ = ["INVENTED", "OBSERVED", "Cancelled", "RopeSelection", "TrackError", "TrackParams", "TrackResult", "track"]
