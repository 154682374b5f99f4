"""`track()`: selection -> init phase -> rope method -> (offline) body markers the rope rode let go ->
character and noise -> (offline) gap repair."""

from __future__ import annotations

import time

import numpy as np

from .api import OBSERVED, RopeSelection, TrackParams, TrackResult
from .character import link_character, rope_claims_on_character
from .errors import Cancelled
from .init_phase import order_from_motion
from .methods import method_for
from .offline.gap_repair import repair_gaps
from .offline.hand_fill import HAND_REACH_M, CharacterPoints
from .offline.rope_dynamics import RopeDynamics
from .params import resolve
from .selection import init_frame_index, select_points
from .state import RopeArrays, refine_rest_spacing
from .tracklets import build as build_tracklets


def track(session, selection: RopeSelection, init_frame: int, params: TrackParams | None = None,
          progress=None, corrections=None) -> TrackResult:
    """Separate the rope from the character in `session`.

    session: a core Session (file units/axes). selection: how the rope is chosen
    at `init_frame` (a file frame number). progress(fraction in 0..1) -> bool is
    called now and then; returning False raises :class:`Cancelled`.
    corrections: the animator's fixes (core.corrections statements), applied to the result as constraints
    (:func:`..corrections.apply`: pinned samples forced, the gaps they open repaired).
    Raises :class:`TrackError` for a selection or init frame that cannot be used.
    """
    params = params or TrackParams()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def report(fraction):
        if progress is not None and progress(float(fraction)) is False:
            raise Cancelled()

    k0 = init_frame_index(session, init_frame)
    res = resolve(params, session.fps, session.metres_per_unit, session.n_frames - k0)
    sel, notes = select_points(session, selection, k0, res)
    report(0.0)
    t = time.perf_counter()
    tracklets = build_tracklets(session, res.units(res.jump_m))
    timings["tracklets"] = time.perf_counter() - t
    t = time.perf_counter()
    method = method_for(res)
    init = method.initialise(session, sel, k0, res, tracklets)
    arrays = RopeArrays(session.n_frames, len(init.init_points), session.n_points)
    timings["init"] = time.perf_counter() - t
    t = time.perf_counter()
    init = method.track(session, tracklets, init, res, arrays, k0, progress) or init
    notes += init.notes
    timings["rope"] = time.perf_counter() - t
    if method.offline:
        # offline, a claim's whole history is known: a body marker the rope rode through an occlusion
        t = time.perf_counter()
        on_character = rope_claims_on_character(session.points, session.offsets, tracklets, arrays.point_trace,
                                                arrays.status == OBSERVED, res, selected=init.init_points)
        released = np.flatnonzero(on_character)
        arrays.release_points(released, session.offsets)
        if len(released):
            notes.append(f"character: let go of {len(released)} sample(s) of body markers the rope had ridden while "
                         "its own marker was hidden (now character points; the rope there is gap-repaired)")
        timings["character_claims"] = time.perf_counter() - t
    report(0.7)
    rest = init.rest_spacing.astype(np.float64)
    if method.refine_rest:
        rest = refine_rest_spacing(arrays, rest)
    report(0.75)
    # the character before gap repair: a rope end's gaps are filled from the hand that holds it
    t = time.perf_counter()
    tracklets.point_tracklet = None  # not needed any more: free it before the character stage
    point_track = link_character(session.points, session.offsets, tracklets, arrays.point_trace, res)
    timings["character"] = time.perf_counter() - t
    del tracklets
    report(0.8)
    if method.offline:
        t = time.perf_counter()
        dynamics = RopeDynamics.for_capture(session.fps, session.metres_per_unit, session.up_index,
                                            lowest_rope_height(arrays, session.up_index))
        character = CharacterPoints(session.points, session.offsets, point_track, res.units(HAND_REACH_M))
        repair_gaps(arrays, rest, dynamics=dynamics, character=character)
        timings["gap_repair"] = time.perf_counter() - t
    report(1.0)
    timings["total"] = time.perf_counter() - t0
    used = res.as_dict()
    used["init_frame"] = int(init_frame)
    used["selected_markers"] = int(len(sel))
    used["traces"] = int(len(init.init_points))
    used["method_used"] = method.name
    result = TrackResult(
        frame_numbers=session.frame_numbers.copy(),
        rope=arrays.pos,
        rope_status=arrays.status,
        rope_point_index=arrays.pidx,
        point_trace=arrays.point_trace,
        point_track=point_track,
        rest_spacing=rest,
        init_frame=int(init_frame),
        params=used,
        timings=timings,
        notes=notes,
    )
    if corrections:
        from ..corrections import apply

        result = apply(session, result, corrections)
    return result


def lowest_rope_height(arrays: RopeArrays, up_index: int) -> float | None:
    """The lowest observed rope sample's height (file units): where the floor is, as far as the rope
    knows (a rope that never touches it only says the floor is no higher). None: nothing observed."""
    obs = arrays.status == OBSERVED
    if not obs.any():
        return None
    return float(np.where(obs, arrays.pos[:, :, up_index], np.inf).min())


def observed_fraction(result: TrackResult) -> float:
    """Share of (frame, trace) samples that are observed."""
    return float(np.mean(result.rope_status == OBSERVED)) if result.rope_status.size else 0.0


def selection_order(session, point_indices, k0: int, params: TrackParams | None = None) -> np.ndarray:
    """(R,) the order along the rope (trace 0 first) that the default methods give the points
    `point_indices` (R,) selected at frame index k0, read from their fragments' motion
    (init_phase.order_from_motion): what the Blender panel shows before tracking."""
    res = resolve(params or TrackParams(), session.fps, session.metres_per_unit, session.n_frames - k0)
    tracklets = build_tracklets(session, res.units(res.jump_m))
    return order_from_motion(session, tracklets, np.asarray(point_indices, dtype=np.int64), k0)[0]
