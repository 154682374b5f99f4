"""Line a solved skeleton up with the capture it was solved from (no bpy).

A skeleton solver (Motive, Shogun, MotionBuilder...) gives back joint
rotations at its own frame rate, starting wherever its export started. To put
the skeleton back beside the rope we need, in the capture's frame grid:

* the frame rate ratio (:func:`resample_paths` puts joint paths on the
  capture's grid; the Blender layer scales the action's key times by the
  same ratio),
* the start-frame offset (:func:`find_offset`), in two stages: first the
  paths of the skeleton's end joints (wrists, hands, feet) are matched to
  the nearest character trajectories for every candidate offset at once
  (least mean squared distance, cross-correlation by FFT: O((F + S) log(F + S))
  per joint/marker pair, not O(F * S)); then, near that offset, the offset
  where each joint keeps the most constant distance to its marker wins (a
  skin marker is rigid on its bone, a few cm from the joint centre, which
  pulls the first stage off by a few frames in slow motion),
* the residual: the mean distance between each joint and its matched marker
  at the chosen offset (:func:`evaluate_offset`).

Arrays are time-first like ``Session.to_dense``: joints ``(S, J, 3)``,
markers ``(F, M, 3)`` with NaN where a trajectory has no sample. Both must be
in the same length unit and axes (the Blender layer passes Blender metres).
An offset ``d`` means skeleton frame ``s`` (0-based, on the capture's grid
after resampling) lies on capture frame index ``s + d``; ``d`` may be negative
when the skeleton starts before the capture.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

#: Words that name an end joint whose path is distinctive enough to time-align
#: on (case-insensitive substrings of joint names).
END_JOINT_WORDS = ("wrist", "hand", "foot", "ankle", "toe")
#: Words that name a hand joint (where a rope end can be attached).
HAND_WORDS = ("hand", "wrist")


def pick_joints(names, words=END_JOINT_WORDS) -> list[int]:
    """Indices of the joint names containing one of `words` (case-insensitive).

    "End Site"/"_end" leaves are skipped: a BVH leaf has no motion of its own.
    """
    picked = []
    for i, name in enumerate(names):
        low = str(name).lower()
        if low.endswith("_end") or low.endswith(".end") or "end site" in low:
            continue
        if any(w in low for w in words):
            picked.append(i)
    return picked


#: Length units a skeleton file may be written in, metres per unit. BVH states none: a solver
#: writes whatever it was set to (Motive and most BVH tools metres or centimetres, some
#: millimetres or inches), and it need not be the capture's unit.
SKELETON_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def body_size(points, max_frames: int = 60) -> float:
    """A time-independent size of a moving body: NaN when no frame has 3 points.

    points: (F, P, 3) positions (any one length unit), NaN where missing. For
    up to `max_frames` frames spread over the take, the median distance of
    the frame's points to their median point; the median of those. Skin
    markers and the joint centres under them give nearly the same value (a
    few cm apart on a body a metre across), and a stray point or a frame of
    a few hidden markers barely moves it.
    """
    points = np.asarray(points)  # the frames used are converted, not the whole take
    if points.ndim != 3 or points.shape[0] == 0:
        return float("nan")
    rows = np.unique(np.linspace(0, points.shape[0] - 1, min(max_frames, points.shape[0])).round().astype(int))
    sizes = []
    for frame in points[rows].astype(np.float64):
        frame = frame[np.all(np.isfinite(frame), axis=1)]
        if len(frame) >= 3:
            sizes.append(np.median(np.linalg.norm(frame - np.median(frame, axis=0), axis=1)))
    return float(np.median(sizes)) if sizes else float("nan")


def guess_unit_scale(joint_points, marker_points, units=None, end_paths=None,
                     max_ratio: float = 6.0) -> tuple[str, float, float]:
    """The skeleton file's length unit, from the body it describes and the markers it was solved from.

    joint_points: (S, J, 3) joint positions in the skeleton file's own unit
    (imported with scale 1); marker_points: (F, M, 3) the character markers
    in metres, NaN where missing. `units`: name -> metres per unit (default
    :data:`SKELETON_UNITS`). First the size test: the units that make the
    skeleton within `max_ratio` times the markers' size (:func:`body_size`;
    a time offset between the two does not matter) are plausible (all of
    them when none is). Then, when `end_paths` is given ((S', E, 3) end-joint
    paths in the file's unit on the capture's frame grid, as for
    :func:`find_offset`) and more than one unit is plausible, the unit whose
    best alignment leaves the smallest residual wins: only the right scale
    puts the joints a skin's depth from their markers (sizes alone confuse
    cm and inch when the marker set holds a few stray points). Otherwise the
    size ratio closest to 1 wins. (`max_ratio` is loose on purpose: a character set holding
    stray points looks bigger than the body; the units are 2.54 to 100 times apart.)
    Returns (unit name, metres per unit, size ratio skeleton / markers at that unit).
    Raises ValueError when either side has no frame with 3 points.
    """
    units = dict(SKELETON_UNITS if units is None else units)
    joint_size, marker_size = body_size(joint_points), body_size(marker_points)
    if not (np.isfinite(joint_size) and np.isfinite(marker_size) and joint_size > 0 and marker_size > 0):
        raise ValueError("cannot compare the skeleton's size with the markers': too few joints or markers")
    ratio = {u: joint_size * m / marker_size for u, m in units.items()}
    plausible = [u for u in units if 1.0 / max_ratio <= ratio[u] <= max_ratio] or list(units)
    plausible.sort(key=lambda u: abs(np.log(ratio[u])))
    name = plausible[0]
    if end_paths is not None and len(plausible) > 1:
        end_paths = np.asarray(end_paths, dtype=np.float64)
        residuals = {}
        for u in plausible:
            try:
                residuals[u] = find_offset(end_paths * units[u], marker_points, refine_window=0).residual
            except ValueError:
                continue
        finite = [u for u in residuals if np.isfinite(residuals[u])]
        if finite:
            name = min(finite, key=residuals.get)
    return name, float(units[name]), float(ratio[name])


def resample_paths(paths, src_fps: float, dst_fps: float) -> np.ndarray:
    """(S, J, 3) samples at `src_fps` -> (S', J, 3) at `dst_fps`, linear interpolation.

    Sample 0 stays at time 0; S' covers the same duration,
    ``S' = floor((S - 1) * dst_fps / src_fps) + 1``. Returns a float64 copy.
    """
    paths = np.asarray(paths, dtype=np.float64)
    if not (src_fps > 0 and dst_fps > 0):
        raise ValueError(f"frame rates must be positive, got {src_fps!r} and {dst_fps!r}")
    n = paths.shape[0]
    if n == 0 or src_fps == dst_fps:
        return paths.copy()
    # tiny epsilon: 59.94 -> 119.88 should land exactly on the last sample
    n_out = int(np.floor((n - 1) * dst_fps / src_fps + 1e-9)) + 1
    t = np.arange(n_out) * (src_fps / dst_fps)  # output times in source frames
    i0 = np.clip(np.floor(t).astype(np.int64), 0, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    frac = (t - i0).reshape((-1,) + (1,) * (paths.ndim - 1))
    return paths[i0] * (1.0 - frac) + paths[i1] * frac


def key_time_map(src_fps: float, dst_fps: float, first_frame: float, offset: float):
    """(scale, shift) so that a skeleton key at skeleton frame ``s`` (0-based)
    belongs at capture frame ``scale * s + shift``.

    `first_frame` is the scene frame of capture frame index 0, `offset` the
    offset found by :func:`find_offset` in capture frames.
    """
    return dst_fps / src_fps, float(first_frame) + float(offset)


@dataclass
class Alignment:
    """The result of aligning end-joint paths to marker trajectories."""

    #: capture frame index of skeleton frame 0 (on the capture's grid)
    offset: int
    #: mean distance (input length unit) between each joint and its matched
    #: marker, over the frames where both exist, averaged over joints
    residual: float
    #: (J,) int64: per joint, the index of its matched marker trajectory
    matches: np.ndarray
    #: (J,) float64: per joint, the mean distance to its matched marker
    joint_residuals: np.ndarray
    #: (J,) float64: per joint, the standard deviation of that distance over time
    #: (small when aligned even if a marker sits a few cm off the joint centre)
    joint_spread: np.ndarray
    #: number of frames skeleton and capture overlap at `offset`
    overlap: int
    #: (D,) int64 offsets tried, and (D,) float64 their RMS cost (inf where not allowed)
    offsets_tried: np.ndarray
    costs: np.ndarray

    #: how clearly the offset stands out: the best competing offset (more than 2 frames
    #: away) is this many times worse (> 1.5 is clear; near 1: ambiguous, e.g. the character
    #: stands still). Measured on the distance spread when refined, else on the cost.
    margin: float = float("inf")


def _margin(values, offsets, best: int, floor: float) -> float:
    values = np.asarray(values, dtype=np.float64)
    offsets = np.asarray(offsets)
    at = values[offsets == best]
    others = values[(np.abs(offsets - best) > 2) & np.isfinite(values)]
    if len(at) == 0 or len(others) == 0:
        return float("inf")
    return float(others.min() / max(float(at[0]), floor))


def _overlap(offsets, n_skel: int, n_capture: int) -> np.ndarray:
    """(D,) frames in common when skeleton frame s lies on capture frame s + d."""
    offsets = np.asarray(offsets, dtype=np.int64)
    return np.maximum(np.minimum(n_skel, n_capture - offsets) - np.maximum(0, -offsets), 0)


#: find_offset's spectra are computed for as many markers at once as keep one spectrum under this many
#: complex values (16 bytes each: 4 MB; a dozen such arrays are alive at once). Measured on a ten-minute
#: take's 278 markers: 1,000,000 peaks at 276 MB, this at 142, in the same time
MAX_SPECTRUM_VALUES = 250_000
#: frames at a time when find_offset sums over every marker sample (no float64 copy of them all)
STATS_BLOCK = 8192


def _present(markers) -> np.ndarray:
    """(F, M) bool: the marker samples with three finite coordinates, a block of frames at a time."""
    out = np.empty(markers.shape[:2], dtype=bool)
    for lo in range(0, markers.shape[0], STATS_BLOCK):
        out[lo:lo + STATS_BLOCK] = np.isfinite(markers[lo:lo + STATS_BLOCK]).all(axis=2)
    return out


def _present_stats(markers, present):
    """(3,) mean position and the standard deviation of every coordinate (all axes together) of the
    present marker samples, in float64, a block of frames at a time."""
    total, count = np.zeros(3), 0
    for lo in range(0, markers.shape[0], STATS_BLOCK):
        seen = markers[lo:lo + STATS_BLOCK][present[lo:lo + STATS_BLOCK]].astype(np.float64)
        total += seen.sum(axis=0)
        count += len(seen)
    if count == 0:
        return np.full(3, np.nan), float("nan")
    centre = total / count
    level, squares = centre.mean(), 0.0
    for lo in range(0, markers.shape[0], STATS_BLOCK):
        seen = markers[lo:lo + STATS_BLOCK][present[lo:lo + STATS_BLOCK]].astype(np.float64)
        squares += float(((seen - level) ** 2).sum())
    return centre, float(np.sqrt(squares / (3 * count)))


def find_offset(joints, markers, *, min_overlap: float = 0.5, coverage: float = 0.5,
                offsets=None, refine_window: int = 60) -> Alignment:
    """Find the start-frame offset that puts the joints on their nearest markers.

    joints: (S, J, 3) end-joint positions per skeleton frame (on the capture's
    frame grid; NaN allowed for a joint not evaluated at a frame is not
    supported: pass finite values). markers: (F, M, 3), NaN where missing.
    For every offset d with at least ``min_overlap * min(S, F)`` frames in
    common, each joint is matched to the marker with the least mean squared
    distance among markers present in at least ``coverage`` of the common
    frames; the offset's cost is the RMS of those per-joint means. The best
    offset minimises the cost; then, within +-`refine_window` frames of it, the
    offset where the joint-to-marker distances stay most constant wins
    (:func:`refine_offset`; 0 turns this off). Its residual is measured as a
    plain mean distance. `offsets` restricts the search (e.g. one value: a
    manual override).
    Raises ValueError when no offset has enough overlap and markers. Markers may be float32 (a long
    take's are hundreds of megabytes): only those that can match are converted.
    """
    joints = np.asarray(joints, dtype=np.float64)
    markers = np.asarray(markers)
    if not np.issubdtype(markers.dtype, np.floating):
        markers = markers.astype(np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or markers.ndim != 3 or markers.shape[2] != 3:
        raise ValueError("joints must be (S, J, 3) and markers (F, M, 3)")
    n_skel, n_joints = joints.shape[:2]
    n_cap, n_markers = markers.shape[:2]
    if n_skel == 0 or n_joints == 0 or n_cap == 0 or n_markers == 0:
        raise ValueError("nothing to align: no joints, markers or frames")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joint paths must be finite")

    present = _present(markers)  # (F, M)
    # centre on the markers' mean so the squared sums below stay small (precision)
    centre, marker_std = _present_stats(markers, present)

    if offsets is None:
        offsets = np.arange(-(n_skel - 1), n_cap, dtype=np.int64)
        need = max(1, int(np.ceil(min_overlap * min(n_skel, n_cap))))
        offsets = offsets[_overlap(offsets, n_skel, n_cap) >= need]
    else:
        offsets = np.atleast_1d(np.asarray(offsets, dtype=np.int64))
    overlap = _overlap(offsets, n_skel, n_cap)
    offsets = offsets[overlap > 0]
    overlap = overlap[overlap > 0]
    if len(offsets) == 0:
        raise ValueError("the skeleton and the capture do not overlap at any allowed offset")
    # a marker seen on fewer frames than `coverage` of the smallest overlap can match at no offset: leave
    # it out (a long take's character set is mostly short fragments; the result is the same)
    seen_enough = np.flatnonzero(present.sum(axis=0) >= coverage * overlap.min() - 0.5)
    if len(seen_enough) == 0:
        raise ValueError("no offset has a marker present in enough frames for every joint")
    a = joints - centre
    n_markers = len(seen_enough)

    n_fft = 1 << int(np.ceil(np.log2(n_skel + n_cap)))
    lag = offsets % n_fft
    ones = np.conj(np.fft.rfft(np.ones(n_skel), n=n_fft))[:, None]
    # the joint-side spectra, shared by every marker
    conj_a = [[np.conj(np.fft.rfft(a[:, j, k], n=n_fft))[:, None] for k in range(3)] for j in range(n_joints)]
    conj_a2 = [np.conj(np.fft.rfft((a[:, j] ** 2).sum(axis=1), n=n_fft))[:, None] for j in range(n_joints)]

    def at_lags(spec):  # inverse FFT, kept only at the offsets asked for: (D, chunk)
        return np.fft.irfft(spec, n=n_fft, axis=0)[lag]

    best_per_joint = np.full((len(offsets), n_joints), np.inf)
    best_marker = np.zeros((len(offsets), n_joints), dtype=np.int64)
    # markers a chunk at a time, centred and weighted a chunk at a time too: a spectrum is
    # (n_fft / 2, chunk) complex; all markers of a ten-minute take at once would be gigabytes
    chunk = max(1, int(MAX_SPECTRUM_VALUES // (n_fft // 2 + 1)))
    for lo in range(0, n_markers, chunk):
        cols = seen_enough[lo:lo + chunk]
        b = np.where(present[:, cols, None], markers[:, cols] - centre, 0.0)  # (F, chunk, 3), 0 where absent
        spec_w = np.fft.rfft(present[:, cols].astype(np.float64), n=n_fft, axis=0)  # (n_fft // 2 + 1, chunk)
        spec_b = [np.fft.rfft(b[:, :, k], n=n_fft, axis=0) for k in range(3)]
        count = at_lags(ones * spec_w)  # frames where marker m is present among the common frames
        b2 = at_lags(ones * np.fft.rfft((b ** 2).sum(axis=2), n=n_fft, axis=0))
        ok = count >= np.maximum(coverage * overlap[:, None], 1.0) - 0.5  # (D, chunk), counts are integers
        for j in range(n_joints):
            a2 = at_lags(conj_a2[j] * spec_w)
            ab = at_lags(sum(conj_a[j][k] * spec_b[k] for k in range(3)))
            ssd = a2 + b2 - 2.0 * ab  # sum over common frames of |joint - marker|^2, (D, chunk)
            msd = np.where(ok, np.maximum(ssd, 0.0) / np.maximum(count, 1.0), np.inf)
            here = np.argmin(msd, axis=1)
            value = msd[np.arange(len(offsets)), here]
            better = value < best_per_joint[:, j]  # the first marker wins a tie, as one argmin over all
            best_per_joint[better, j] = value[better]
            best_marker[better, j] = lo + here[better]
    del conj_a, conj_a2  # the joint spectra (a ten-minute take's are 50 MB) are done with
    costs = np.sqrt(best_per_joint.mean(axis=1))  # inf when any joint has no candidate
    if not np.any(np.isfinite(costs)):
        raise ValueError("no offset has a marker present in enough frames for every joint")
    i_best = int(np.argmin(costs))
    matches = seen_enough[best_marker[i_best]]
    best = int(offsets[i_best])
    # floor: a thousandth of the markers' spatial spread, so noise-free data does not divide by 0
    floor = 1e-3 * marker_std + 1e-12
    margin = _margin(costs, offsets, best, floor)
    if refine_window > 0 and len(offsets) > 1:
        best, candidates, spreads = refine_offset(joints, markers, best, matches, refine_window, offsets)
        margin = _margin(spreads, candidates, best, floor)
    result = evaluate_offset(joints, markers, best, matches)
    result.offsets_tried = offsets
    result.costs = costs
    result.margin = margin
    return result


def distance_spread(joints, markers, offset: int, matches) -> float:
    """Mean over joints of the standard deviation over time of the joint-to-matched-marker distance.

    A marker rigidly attached to the joint's bone (or its parent's) keeps a
    constant distance to the joint, however the bone turns: at the right
    offset this is only the capture noise. NaN when no frame has both.
    """
    return _spread(np.asarray(joints, dtype=np.float64),
                   np.asarray(markers)[:, np.asarray(matches, dtype=np.int64)].astype(np.float64), offset)


def _spread(joints, matched, offset: int) -> float:
    """distance_spread with the matched markers already picked: matched (F, J, 3)."""
    s0 = max(0, -offset)
    s1 = min(joints.shape[0], matched.shape[0] - offset)
    if s1 <= s0:
        return float("nan")
    diff = matched[s0 + offset:s1 + offset] - joints[s0:s1]
    dist = np.sqrt(np.einsum("tjk,tjk->tj", diff, diff))  # (T, J), NaN where the marker is missing
    known = np.isfinite(dist)
    n = known.sum(axis=0)
    d = np.where(known, dist, 0.0)
    mean = d.sum(axis=0) / np.maximum(n, 1)
    var = np.where(known, (dist - mean) ** 2, 0.0).sum(axis=0) / np.maximum(n, 1)
    std = np.sqrt(var)[n > 0]
    return float(std.mean()) if len(std) else float("nan")


def refine_offset(joints, markers, offset: int, matches, window: int, allowed):
    """The offset within +-`window` of `offset` (and among `allowed`) where the joint-to-marker
    distances vary least over time (:func:`distance_spread`).

    Returns (best offset, (K,) offsets tried, (K,) their spreads).

    Why a second stage: skin markers sit a few cm from the joint centres, and
    the least mean squared distance is then pulled off the true offset by the
    term 2 * offset_vector . velocity (by several frames in slow motion); the
    constancy of a rigid marker's distance has no such pull.
    """
    allowed = np.asarray(allowed)
    lo, hi = offset - window, offset + window
    candidates = allowed[(allowed >= lo) & (allowed <= hi)]
    matched = np.asarray(markers)[:, np.asarray(matches, dtype=np.int64)].astype(np.float64)  # (F, J, 3), once
    spreads = np.array([_spread(joints, matched, int(d)) for d in candidates])
    if not np.any(np.isfinite(spreads)):
        return offset, candidates, spreads
    return int(candidates[int(np.nanargmin(spreads))]), candidates, spreads


def evaluate_offset(joints, markers, offset: int, matches) -> Alignment:
    """Residual of given joint -> marker matches at a given offset (exact, no FFT).

    joints (S, J, 3), markers (F, M, 3) NaN-padded, matches (J,) marker indices.
    """
    joints = np.asarray(joints, dtype=np.float64)
    markers = np.asarray(markers)  # only the matched markers are converted
    matches = np.asarray(matches, dtype=np.int64)
    n_skel, n_cap = joints.shape[0], markers.shape[0]
    s0 = max(0, -offset)
    s1 = min(n_skel, n_cap - offset)
    if s1 <= s0:
        raise ValueError(f"offset {offset} leaves no frames in common")
    pairs = markers[s0 + offset:s1 + offset][:, matches, :].astype(np.float64) - joints[s0:s1]  # (T, J, 3)
    dist = np.linalg.norm(pairs, axis=2)  # (T, J), NaN where the marker is missing
    with warnings.catch_warnings():
        # a joint whose marker is missing in every common frame gets NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(dist, axis=0)
        spread = np.nanstd(dist, axis=0)
        residual = float(np.nanmean(mean))
    return Alignment(offset=int(offset), residual=residual, matches=matches,
                     joint_residuals=mean, joint_spread=spread, overlap=int(s1 - s0),
                     offsets_tried=np.array([offset], dtype=np.int64), costs=np.array([np.nan]))


#: How far beyond the hand joint (the wrist, where a BVH hand bone starts) a held rope can
#: begin: across the fist, or to the end of a short handle (metres).
HAND_REACH_M = 0.12


def hold_radius(end_paths, neighbour_paths, reach: float = HAND_REACH_M) -> np.ndarray:
    """(E,) per rope end, how far from a hand joint it can be while held, from the rope itself.

    end_paths, neighbour_paths: (F, E, 3) each rope end and the rope marker
    next to it, NaN where unknown. The end marker sits somewhere on the rope
    beyond the grip, by up to about one marker spacing (a rope is marked
    along its length, not at the very end, and the segment past the grip
    swings): the radius is `reach` plus the end segment's median length.
    A fixed few centimetres misses a rope held by a handle or marked 20 cm
    from its end (the sample jump rope's end is 5 to 25 cm from the wrist);
    a free end is a rope's length away most of the time, far outside this.
    NaN for an end whose segment length is never known.
    """
    seg = np.linalg.norm(np.asarray(end_paths, np.float64) - np.asarray(neighbour_paths, np.float64), axis=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column gives NaN, said above
        return reach + np.nanmedian(seg, axis=0)


@dataclass
class HandHold:
    """A rope end that stays near a hand joint for most of the take."""

    rope_end: int  #: index into the rope ends passed (0 = first trace, 1 = last)
    hand: int  #: index into the hands passed
    fraction: float  #: share of common frames within `radius`
    radius: float  #: the radius used for this end
    mean_distance: float  #: mean distance over the frames within `radius`
    #: (3,) mean offset rope end - hand over the frames within `radius`, in the
    #: world axes of the input (the constraint's rest offset is taken in bone space)
    mean_offset: np.ndarray
    #: (F,) bool: the frames where this end is within `radius` of this hand
    near: np.ndarray


def find_hand_holds(rope_ends, hands, radius, min_fraction: float = 0.6) -> list[HandHold]:
    """Which rope ends are held by which hands.

    rope_ends: (F, E, 3), hands: (F, H, 3), same frames, unit and axes; NaN
    where unknown. radius: one value, or (E,) one per end (:func:`hold_radius`).
    A rope end is held by the hand it stays within its radius of for at least
    `min_fraction` of the frames where both are known; each end gets at most
    one hand and each hand at most one end (the pairs held longest win).
    """
    rope_ends = np.asarray(rope_ends, dtype=np.float64)
    hands = np.asarray(hands, dtype=np.float64)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (rope_ends.shape[1],))
    diff = rope_ends[:, :, None, :] - hands[:, None, :, :]  # (F, E, H, 3)
    dist = np.linalg.norm(diff, axis=3)  # (F, E, H)
    known = np.isfinite(dist)
    near = known & (dist <= np.where(np.isfinite(radii), radii, -1.0)[None, :, None])
    n_known = known.sum(axis=0)
    fraction = np.where(n_known > 0, near.sum(axis=0) / np.maximum(n_known, 1), 0.0)  # (E, H)
    holds = []
    used_e, used_h = set(), set()
    for flat in np.argsort(-fraction, axis=None, kind="stable"):
        e, h = np.unravel_index(flat, fraction.shape)
        if fraction[e, h] < min_fraction or e in used_e or h in used_h:
            continue
        sel = near[:, e, h]
        holds.append(HandHold(rope_end=int(e), hand=int(h), fraction=float(fraction[e, h]), radius=float(radii[e]),
                              mean_distance=float(dist[sel, e, h].mean()),
                              mean_offset=diff[sel, e, h].mean(axis=0), near=sel.copy()))
        used_e.add(e)
        used_h.add(h)
    return sorted(holds, key=lambda hold: hold.rope_end)


def clean_runs(mask, min_run: int) -> np.ndarray:
    """(F,) bool with gaps shorter than `min_run` filled, then runs shorter than `min_run` dropped.

    For a hold: a rope end flickering across the radius for a few frames is
    still held, and a brush past the hand is not a hold.
    """
    mask = np.asarray(mask, dtype=bool).copy()
    if min_run <= 1 or len(mask) == 0:
        return mask
    for value in (False, True):  # first close short gaps (False runs), then drop short holds
        padded = np.r_[not value, mask, not value]
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        starts, stops = edges[0::2], edges[1::2]  # runs of `value`
        for a, b in zip(starts, stops, strict=True):
            inner = a > 0 and b < len(mask) if not value else True
            if b - a < min_run and inner:
                mask[a:b] = not value
    return mask
