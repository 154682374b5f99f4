"""Offline gap repair: once both ends of a gap are known, re-estimate every invented sample.

Called by the default offline pipeline after every trace is labelled. Trace j
is missing at frame k (status INVENTED); a = the last observed frame of j before
k, b = the first one after.

1. *Neighbours' motion carried into the gap, both ends pinned* (first pass, every
   invented sample): from each end, j's known position moved by the displacement
   its nearest observed neighbours (one on each side along the rope, weighted by
   arc length) made between that end and k; the two blended linearly in time so
   the estimate meets both real samples. A gap open at the take's start or end
   uses its one side only; a sample seen from one side of the rope only (a rope
   end) is carried in the local frame of its three nearest observed markers.
   Repeated twice because a neighbour's position at a or b may be invented.
   A rope end's gap of HAND_MIN_MISSING frames or more is then carried with the
   hand that holds it, where one is found (:mod:`.hand_fill`): the other
   markers of a hidden end block lean on this estimate.
2. *Candidates* (every sample of a gap with both ends observed), see
   :mod:`.fillers`: linear; cubic Hermite from the end velocities; cubic spline
   through four samples on each side; pattern fill from the nearest fully seen
   neighbour on the left, on the right, and both blended by arc length; the same
   in the donors' moving frame (rotation included); the blended pattern fill with
   a cubic-spline offset instead of a linear one; the first-pass estimate;
   structural versions of the spline, the first pass and the blended pattern
   fill (moved onto the balls of rest-spacing radius around the rope neighbours);
   and, on gaps of DYNAMICS_MIN_MISSING frames or more, the rope itself simulated
   through the gap between its observed neighbours (:mod:`.rope_dynamics`:
   inextensible, under gravity, above the floor); on a rope end's gaps of
   HAND_MIN_MISSING frames or more, the rigid fill from the character's markers
   that move with it (the hand, :mod:`.hand_fill`).
3. *Self-validation*: which candidate is best depends on the motion (a slow
   swing suits the cubic, a rope dragged rigidly suits pattern fill, a skipping
   rope suits the moving frame). The take itself says which, using only the
   input capture, never any ground truth. Gaps are grouped by trace and length
   bucket (BUCKET_EDGES). For each group, up to VALIDATION_GAPS artificial gaps of
   the bucket's median length are cut into the trace's observed stretches
   (VALIDATION_CONTEXT observed frames each side), chosen so that the trace's
   speed at their ends matches the real gaps' speed distribution (gaps happen
   at particular moments, e.g. a fast swing past the body). The rope neighbours
   that are missing with the real gaps (the block's median extent) are hidden
   too and get first-pass estimates, as real missing neighbours have. Every
   candidate fills the artificial gaps at VALIDATION_SAMPLES frames spread over
   each; its mean squared error against the hidden observed samples is its
   score. A group's score is shrunk towards its bucket's score pooled over all
   traces (POOL_WEIGHT gaps' worth: few gaps are noisy); the candidates are then
   blended with weights ∝ score ** -BLEND_POWER, so a clearly better filler
   takes nearly all the weight and near-ties are averaged. Each real gap is
   scored on its own: the validation gaps (the group's and the pooled ones)
   count by how near their end speed is to the gap's (SPEED_KERNEL), so a gap
   where the rope rests is not judged by the fast swings of the same trace.
   A group with no room for an artificial gap uses the bucket's pooled
   weights, else the first pass.
   All traces of a bucket share one grid of artificial-gap frames (one round
   per bucket), so hidden blocks coincide and every artificial gap's ends and
   context stay really observed.
4. *Rest spacing*: a few projection passes shorten every segment touching an
   invented sample to at most its rest length (observed samples never move).

Gaps open at the take's start or end and samples with no two-sided gap keep the
first-pass estimate (then step 4). Everything is vectorised over samples; the
validation work is bounded by VALIDATION_GAPS × VALIDATION_SAMPLES per (trace,
bucket) plus a few O(frames × traces) passes per bucket, whatever the take's length.
"""

from __future__ import annotations

import numpy as np

from ..api import OBSERVED
from ..state import RopeArrays
from . import fillers, hand_fill, rope_dynamics
from .hand_fill import CharacterPoints
from .rope_dynamics import RopeDynamics

#: candidate fillers, in the order of :func:`candidates`' first axis
CANDIDATES = ("linear", "hermite", "pattern_left", "pattern_right", "pattern_both", "neighbours", "spline",
              "local_frame", "pattern_spline", "structural_spline", "structural_neighbours", "structural_pattern",
              "dynamics", "dynamics_stiff", "hand")
#: the rope-physics candidates (rope_dynamics.fill, one per relaxation factor)
PHYSICS = np.array([CANDIDATES.index("dynamics"), CANDIDATES.index("dynamics_stiff")])
#: substeps per second of the rope-physics candidates (see rope_dynamics)
DYNAMICS_RATE_HZ = 480.0
#: their relaxation factors (a plain and a stiffer rope: more substeps would do the latter, at twice the
#: cost; which suits a take is for its self-validation to say)
DYNAMICS_RELAXATIONS = (1.0, 1.5)
#: ... which run on gaps of this many missing frames or more (bucket 24-47 up): over a shorter gap
#: the cubic and pattern fills are nearly as good (bench accuracy at 20 frames: 14.3 mm pooled with
#: physics from 6 frames, 16.5 without), and simulating the thousand-odd short gaps of a 10-minute
#: take costs about 1 s, a third of the whole tracker
DYNAMICS_MIN_MISSING = 24
#: the rigid fill of a rope end from the hand holding it (hand_fill)
HAND = CANDIDATES.index("hand")
#: ... which runs on rope-end gaps of this many missing frames or more (bucket 12-23 up): over
#: shorter ones the cubic spline is as good, and every gap costs a search for its hand
HAND_MIN_MISSING = 12  # a bucket edge
#: a group's dear candidates (physics, hand) run on its real gaps only if their blend weight exceeds this
DEAR_MIN_WEIGHT = 1e-3
FALLBACK = CANDIDATES.index("neighbours")
#: gap length buckets (missing frames): 1-2, 3-5, 6-11, 12-23, 24-47, 48-95, 96-191, 192+
BUCKET_EDGES = np.array([3, 6, 12, 24, 48, 96, 192])
#: artificial gaps per (trace, bucket) for self-validation
VALIDATION_GAPS = 8
#: frames scored per artificial gap (spread over it)
VALIDATION_SAMPLES = 6
#: observed samples needed on each side of an artificial gap (the spline uses four)
VALIDATION_CONTEXT = 4
#: weight (in validation gaps) of the bucket's pooled score in a trace's score
POOL_WEIGHT = 6.0
#: blend weights ∝ score ** -BLEND_POWER
BLEND_POWER = 4.0
#: width (natural log of a speed ratio) of the end-speed kernel: a real gap's candidates are scored on its
#: group's validation gaps (and the bucket's pooled ones) weighed by exp(-½ (ln(v_gap / v_val) / SPEED_KERNEL)²),
#: v the trace's end speed (:func:`end_speed`). A gap at a still moment is then judged by the still
#: validation gaps, one in a fast swing by the fast ones: on a resting rope the cubic spline turns
#: the jitter of its end samples into a bulge of centimetres, where a straight line is exact. ln 2: a factor
#: of two in speed is one width
SPEED_KERNEL = float(np.log(2.0))
#: invented samples are repaired this many (frame, trace) entries at a time
REPAIR_CHUNK = 1 << 18


def _nearest_observed_along_rope(obs: np.ndarray):
    """(F, R) bool -> (left, right) (F, R) int32: the nearest observed trace below / above j at each frame."""
    f, r = obs.shape
    ar = np.arange(r, dtype=np.int32)
    left = np.maximum.accumulate(np.where(obs, ar, -1).astype(np.int32), axis=1)
    left = np.concatenate((np.full((f, 1), -1, np.int32), left[:, :-1]), axis=1)
    right = np.minimum.accumulate(np.where(obs, ar, r).astype(np.int32)[:, ::-1], axis=1)[:, ::-1]
    right = np.concatenate((right[:, 1:], np.full((f, 1), r, np.int32)), axis=1)
    return left, right


def _prev_next_observed(obs: np.ndarray):
    """(F, R) bool -> (prev, next) (F, R) int32: last observed frame at or before k (-1 none), first at
    or after k (F none)."""
    n_frames = obs.shape[0]
    fr = np.arange(n_frames, dtype=np.int32)[:, None]
    prev = np.maximum.accumulate(np.where(obs, fr, -1).astype(np.int32), axis=0)
    nxt = np.minimum.accumulate(np.where(obs, fr, n_frames).astype(np.int32)[::-1], axis=0)[::-1]
    return prev, nxt


def repair_gaps(arrays: RopeArrays, rest_spacing: np.ndarray, sweeps: int = 2, projection_passes: int = 4,
                validate: bool = True, seed: int = 0, dynamics: RopeDynamics | None = None,
                character: CharacterPoints | None = None):
    """Replace every invented position of `arrays` (in place); observed samples never change.

    rest_spacing (R-1,) in file units. validate=False keeps the first-pass estimate (steps 1 and 4).
    seed: the validation gaps' placement (the result is deterministic for a given seed).
    dynamics: gravity, frame rate and floor for the rope-physics candidates (None: those candidates
    are not run and give the first pass's estimate).
    character: the capture's character points, for the rigid fill of the rope ends from the hand
    holding them (None: that candidate is not run).
    Returns the blend weights of :func:`refine_by_validation` (None without validation), for tests.
    """
    pos, status = arrays.pos, arrays.status
    n_frames, r = status.shape
    obs = status == OBSERVED
    if obs.all() or not obs.any():
        return
    prev, nxt = _prev_next_observed(obs)
    left, right = _nearest_observed_along_rope(obs)
    rows = max(1, REPAIR_CHUNK // max(1, r))
    for f0 in range(0, n_frames, rows):  # in chunks of frames: bounded memory when much is invented
        _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, min(n_frames, f0 + rows),
                     character)
    weights = (refine_by_validation(pos, obs, prev, nxt, left, right, rest_spacing, seed, dynamics, character)
               if validate else None)
    del prev, nxt, left, right
    project_rest_spacing(arrays, rest_spacing, projection_passes)
    return weights


def _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, f1, character=None):
    """Step 1 for the invented samples of frames f0..f1-1 (in place)."""
    n_frames = obs.shape[0]
    kk, jj = np.nonzero(~obs[f0:f1])
    kk = kk + f0
    a, b = prev[kk, jj].astype(np.int64), nxt[kk, jj].astype(np.int64)
    seen = (a >= 0) | (b < n_frames)
    kk, jj, a, b = kk[seen], jj[seen], a[seen], b[seen]
    for _ in range(sweeps):
        est = fillers.neighbours_motion(pos, obs, left, right, rest_spacing, kk, jj, a, b)
        pos[kk, jj] = est.astype(np.float32)
    held_end_first_pass(pos, kk, jj, a, b, character)


def held_end_first_pass(pos, kk, jj, a, b, character):
    """Step 1 at the rope ends, where a hand holds them: samples of two-sided rope-end gaps of
    HAND_MIN_MISSING frames or more re-estimated from the hand (in place, where one is found). Seen
    from one side of the rope only, the neighbours' motion carries a hidden end badly (on the sample
    sessions' end blocks 110-230 mm off at 30 frames, the hand 20-55 mm), and the first pass is what
    the fillers of the block's other markers lean on."""
    use = hand_samples(jj, b - a - 1, pos.shape[1], character) & (a >= 0) & (b < pos.shape[0])
    if not use.any():
        return
    idx = np.flatnonzero(use)
    est = hand_fill.fill(pos, kk[idx], jj[idx], a[idx], b[idx], character)
    found = np.isfinite(est[:, 0])
    pos[kk[idx[found]], jj[idx[found]]] = est[found].astype(np.float32)


def candidates(pos, obs, left, right, rest_spacing, kk, jj, a, b, seen=None, dynamics=None,
               physics_wanted=None, character=None, hand_wanted=None) -> np.ndarray:
    """(C, M, 3) float64: every filler of CANDIDATES for the two-sided gap samples (kk, jj, a, b);
    a filler that cannot run on a sample (no donor on that side) gives the first-pass estimate there.
    seen: optional (M, R) count of observed frames in a..b per trace (see fillers.donors).
    dynamics: see repair_gaps (None: the physics candidates are the first-pass estimate).
    physics_wanted: optional (M,) bool, the samples whose physics estimate will be used (elsewhere those
    candidates are the first-pass estimate: a simulation is the dearest filler by far).
    character, hand_wanted: the same for the hand candidate (see repair_gaps)."""
    arc = np.concatenate(([0.0], np.cumsum(rest_spacing)))
    out = np.empty((len(CANDIDATES), len(kk), 3))
    out[0] = fillers.linear(pos, kk, jj, a, b)
    out[1] = fillers.hermite(pos, obs, kk, jj, a, b)
    dl, dr = fillers.donors(obs, jj, a, b, seen)
    out[2] = fillers.pattern(pos, kk, jj, a, b, dl)
    out[3] = fillers.pattern(pos, kk, jj, a, b, dr)
    w_right = fillers.arc_weights(arc, jj, dl, dr)
    out[4] = fillers.blend_two(out[2], out[3], w_right)
    out[5] = fillers.neighbours_motion(pos, obs, left, right, rest_spacing, kk, jj, a, b)
    out[6] = fillers.spline(pos, obs, kk, jj, a, b)
    no_spline = ~np.isfinite(out[6, :, 0])
    out[6, no_spline] = out[1, no_spline]  # too few samples around the gap: the Hermite cubic instead
    out[7] = fillers.local_frame(pos, obs, kk, jj, a, b, dl, dr)
    out[8] = fillers.spline(pos, obs, kk, jj, a, b, donor_l=dl, donor_r=dr, w_right=w_right)
    no_spline = ~np.isfinite(out[8, :, 0])
    out[8, no_spline] = out[4, no_spline]  # too few samples: the plain blended pattern fill
    long_gap = (b - a - 1 >= DYNAMICS_MIN_MISSING) if dynamics is not None else np.zeros(len(kk), bool)
    if physics_wanted is not None:
        long_gap &= physics_wanted
    out[PHYSICS] = np.nan
    if long_gap.any():
        out[PHYSICS[:, None], long_gap] = rope_dynamics.fill(pos, kk[long_gap], jj[long_gap], a[long_gap], b[long_gap],
                                                  dl[long_gap], dr[long_gap], rest_spacing, dynamics,
                                                  DYNAMICS_RATE_HZ, DYNAMICS_RELAXATIONS)
    held = hand_samples(jj, b - a - 1, obs.shape[1], character)
    if hand_wanted is not None:
        held &= hand_wanted
    out[HAND] = np.nan
    if held.any():
        out[HAND, held] = hand_fill.fill(pos, kk[held], jj[held], a[held], b[held], character)
    bad = ~np.isfinite(out).all(axis=2)
    bad[9:12] = False  # the structural ones are made next, from repaired candidates
    out = np.where(bad[:, :, None], out[FALLBACK][None], out)
    out[9] = fillers.structural(out[6], pos, kk, jj, rest_spacing)
    out[10] = fillers.structural(out[5], pos, kk, jj, rest_spacing)
    out[11] = fillers.structural(out[4], pos, kk, jj, rest_spacing)
    # (the physics candidates are not moved onto the neighbours' balls: inside a block the neighbours
    # are first-pass estimates, and pulling the simulated rope towards them made it worse)
    return out


def hand_samples(jj, n_missing, r, character) -> np.ndarray:
    """(M,) bool: the gap samples the hand candidate runs on (rope-end traces of r, gaps of
    HAND_MIN_MISSING frames or more, when the character's points are known)."""
    if character is None:
        return np.zeros(len(jj), bool)
    return ((jj == 0) | (jj == r - 1)) & (n_missing >= HAND_MIN_MISSING)


def active_candidates(dynamics, character=None, r: int = 1) -> np.ndarray:
    """(C, r·B) bool: the candidates that really run on each (trace, gap length bucket) group
    (trace·B + bucket): the physics ones need `dynamics` and gaps of DYNAMICS_MIN_MISSING frames or
    more, the hand one `character`, a rope end and HAND_MIN_MISSING frames. The others' rows hold
    copies of the fallback, which must not count twice."""
    n_buckets = len(BUCKET_EDGES) + 1
    bucket = np.tile(np.arange(n_buckets), r)
    trace = np.repeat(np.arange(r), n_buckets)
    active = np.ones((len(CANDIDATES), r * n_buckets), bool)
    if dynamics is None:
        active[PHYSICS] = False
    else:
        active[np.ix_(PHYSICS, bucket < bucket_of(np.array([DYNAMICS_MIN_MISSING]))[0])] = False
    shortest = np.concatenate(([1], BUCKET_EDGES))[bucket]  # HAND_MIN_MISSING is a bucket edge
    active[HAND] = hand_samples(trace, shortest, r, character)
    return active


def observed_counts(obs: np.ndarray) -> np.ndarray:
    """(F+1, R) int32: per trace, how many frames before each frame are observed (a prefix sum)."""
    cum = np.zeros((obs.shape[0] + 1, obs.shape[1]), np.int32)
    np.cumsum(obs, axis=0, dtype=np.int32, out=cum[1:])
    return cum


def bucket_of(n_missing: np.ndarray) -> np.ndarray:
    """(M,) int gap length bucket of a gap with n_missing frames (see BUCKET_EDGES)."""
    return np.searchsorted(BUCKET_EDGES, n_missing, side="right")


def refine_by_validation(pos, obs, prev, nxt, left, right, rest_spacing, seed: int = 0, dynamics=None,
                         character=None):
    """Steps 2-3 for every two-sided gap sample of pos (in place, invented samples only).

    Returns the (R·B, C) blend weights of group trace·B + bucket (B = len(BUCKET_EDGES) + 1; rows of
    groups without gaps are the fallback's), or None when there is no two-sided gap. (The repair itself
    uses each gap's speed-matched weights, see :func:`validation_weights`.)"""
    n_frames, r = obs.shape
    kk, jj = np.nonzero(~obs)
    if len(kk) == 0:
        return None
    a, b = prev[kk, jj].astype(np.int64), nxt[kk, jj].astype(np.int64)
    two = (a >= 0) & (b < n_frames)
    kk, jj, a, b = kk[two], jj[two], a[two], b[two]
    if len(kk) == 0:
        return None
    n_missing = b - a - 1
    bucket = bucket_of(n_missing)
    n_buckets = len(BUCKET_EDGES) + 1
    group = jj * n_buckets + bucket
    below = jj - left[kk, jj].astype(np.int64) - 1  # missing neighbours at k: the block j is part of
    above = right[kk, jj].astype(np.int64) - jj - 1
    cum_obs = observed_counts(obs)
    weights, gap_weights, sample_gap = validation_weights(pos, obs, (prev, nxt, left, right, cum_obs), rest_spacing,
                                                          group, a, n_missing, below, above, n_buckets, seed,
                                                          dynamics, character)
    # the dear candidates run only where the validation gave them a say
    physics_wanted = (gap_weights[:, PHYSICS].max(axis=1) > DEAR_MIN_WEIGHT)[sample_gap]
    hand_wanted = (gap_weights[:, HAND] > DEAR_MIN_WEIGHT)[sample_gap]
    step = max(1, REPAIR_CHUNK // max(1, r))
    for c0 in range(0, len(kk), step):  # chunks of samples: bounded memory on long takes
        c = slice(c0, c0 + step)
        cand = candidates(pos, obs, left, right, rest_spacing, kk[c], jj[c], a[c], b[c],
                          cum_obs[b[c] + 1] - cum_obs[a[c]], dynamics, physics_wanted[c], character, hand_wanted[c])
        pos[kk[c], jj[c]] = np.einsum("mc,cmx->mx", gap_weights[sample_gap[c]], cand).astype(np.float32)
    return weights


def _start_grid(n_frames: int, length: int, rng) -> np.ndarray:
    """Candidate first frames s of artificial gaps s..s+length-1, spaced so that their windows (with
    VALIDATION_CONTEXT samples each side) never overlap; a random phase."""
    c = VALIDATION_CONTEXT
    span = length + 2 * c
    last = n_frames - length - c
    if last < c:
        return np.zeros(0, np.int64)
    s = np.arange(c + int(rng.integers(0, span)), last + 1, span)
    return s if len(s) else np.arange(c, last + 1, span)


def frame_speeds(track: np.ndarray) -> np.ndarray:
    """(F, 3) one trace's positions -> (F,) float32 |p(k) - p(k-1)| (file units per frame), 0 at frame 0."""
    d = np.diff(track, axis=0)
    return np.concatenate(([0.0], np.sqrt((d * d).sum(axis=1)))).astype(np.float32)


def end_speed(speeds: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) a trace's mean speed over the frame just before a and just after b (speeds (F,) from
    :func:`frame_speeds`): how fast the rope moves around a gap a..b, known for a real gap as for an
    artificial one."""
    return 0.5 * (speeds[a] + speeds[np.minimum(b + 1, len(speeds) - 1)])


def _valid_starts(cum: np.ndarray, grid: np.ndarray, length: int, count: int, speed_grid: np.ndarray,
                  speed_real: np.ndarray) -> np.ndarray:
    """Up to `count` of `grid` where trace j is observed over the gap and VALIDATION_CONTEXT frames on
    each side (cum (F+1,): j's count of observed frames before each frame), chosen so that their end
    speeds match the real gaps' (one per quantile of speed_real): gaps tend to happen at particular
    moments (a fast swing behind the body), and the filler that suits a slow moment need not suit those."""
    c = VALIDATION_CONTEXT
    ok = (cum[grid + length + c] - cum[grid - c]) == length + 2 * c
    grid, speed = grid[ok], speed_grid[ok]
    if len(grid) <= count:
        return grid
    order = np.argsort(speed, kind="stable")
    grid, speed = grid[order], speed[order]
    wanted = np.quantile(speed_real, (np.arange(count) + 0.5) / count)
    chosen = np.zeros(len(grid), bool)
    for v in wanted:  # nearest not yet chosen candidate in speed (count is small)
        i = int(np.searchsorted(speed, v))
        lo, hi = i - 1, i
        while lo >= 0 and chosen[lo]:
            lo -= 1
        while hi < len(grid) and chosen[hi]:
            hi += 1
        pick = lo if hi >= len(grid) or (lo >= 0 and v - speed[lo] <= speed[hi] - v) else hi
        chosen[pick] = True
    return np.sort(grid[chosen])


def validation_weights(pos, obs, arrays_real, rest_spacing, group, a, n_missing, below, above, n_buckets,
                       seed: int = 0, dynamics=None, character=None) -> np.ndarray:
    """Blend weights from artificial gaps (step 3): (R·n_buckets, C) per (trace, bucket) group, and the
    ones the repair uses, per real gap: (Q, C) float32 and the gap of each sample (M,) int (see
    :func:`_speed_matched_weights`).

    arrays_real = (prev, nxt, left, right, cum_obs) of the real observations (see repair_gaps and
    observed_counts). Per two-sided gap sample (M,): group = trace·n_buckets + bucket, a its gap's last observed frame,
    n_missing its gap's length, below/above how many rope neighbours are missing with it at that frame.
    An artificial gap hides the same block of neighbours as the real ones (median extent), filled by
    the first pass as the real ones are, so a filler that leans on neighbours is judged fairly.
    """
    n_frames, r = obs.shape
    n_cand = len(CANDIDATES)
    rng = np.random.default_rng(seed)
    n_groups = r * n_buckets
    weights = np.zeros((n_groups, n_cand))
    weights[:, FALLBACK] = 1.0
    sums = np.zeros((n_cand, n_groups))
    counts = np.zeros(n_groups)
    length_of = np.zeros(n_groups)
    bucket = group % n_buckets
    cum_obs = arrays_real[4]
    speeds = {}  # per trace, when first needed: (F,) frame-to-frame speeds
    per_val = []
    sample_speed = np.zeros(len(group))
    # one round per bucket: all its traces share the artificial gaps' frames (one length), so the
    # hidden blocks of neighbouring traces coincide and every gap's ends stay really observed
    for bk in np.unique(bucket):
        in_b = bucket == bk
        length = max(1, int(np.median(n_missing[in_b])))
        grid = _start_grid(n_frames, length, rng)
        # scored at a few frames spread over each artificial gap: the cost stays bounded for long gaps
        offsets = np.unique(np.round(np.linspace(0, length - 1, min(length, VALIDATION_SAMPLES))).astype(np.int64))
        vk, vj, vg, va, hk, hj, fk, fj, hs, vs = [], [], [], [], [], [], [], [], [], []
        for g in np.unique(group[in_b]):
            sel = group == g
            j = int(g // n_buckets)
            if j not in speeds:
                speeds[j] = frame_speeds(pos[:, j])
            speed_real = end_speed(speeds[j], a[sel], a[sel] + n_missing[sel] + 1)  # per sample: long gaps weigh more
            sample_speed[sel] = speed_real
            speed_grid = end_speed(speeds[j], np.maximum(grid - 1, 0), np.minimum(grid + length, n_frames - 1))
            starts = _valid_starts(cum_obs[:, j], grid, length, VALIDATION_GAPS, speed_grid, speed_real)
            if len(starts) == 0:
                continue
            k = (starts[:, None] + offsets[None, :]).ravel()
            k_full = (starts[:, None] + np.arange(length)[None, :]).ravel()
            vk.append(k)
            vj.append(np.full(len(k), j, np.int64))
            va.append(np.repeat(starts - 1, len(offsets)))
            vg.append(np.full(len(k), g, np.int64))
            vs.append(np.repeat(end_speed(speeds[j], starts - 1, starts + length), len(offsets)))
            lo, hi = max(0, j - int(np.median(below[sel]))), min(r - 1, j + int(np.median(above[sel])))
            for q in range(lo, hi + 1):
                # first-pass estimates at the scored frames only. Known optimism: where a donor is
                # itself hidden here (an end block, no fully seen trace on that side), the rope
                # physics reads it at the other frames as observed. Estimating every frame was
                # tried: the blend then gave the physics less weight, and real gaps got worse
                # (whip, 1 marker x 30 frames: 16.4 -> 25.5 mm)
                hk.append(k)
                hj.append(np.full(len(k), q, np.int64))
                hs.append(np.repeat(starts, len(offsets)))
                fk.append(k_full)
                fj.append(np.full(len(k_full), q, np.int64))
        if not vk:
            continue
        vk, vj, va, vg, hk, hj, fk, fj, hs, vs = (np.concatenate(x) for x in (vk, vj, va, vg, hk, hj, fk, fj, hs, vs))
        err = _validation_errors(pos, obs, arrays_real, rest_spacing, length, (vk, vj, va), (hk, hj, hs), (fk, fj),
                                 dynamics, character)
        for c in range(n_cand):
            sums[c] += np.bincount(vg, weights=err[c], minlength=n_groups)
        per_val.append((vg, vs, err))
        counts += np.bincount(vg, minlength=n_groups)
        length_of[np.unique(vg)] = len(offsets)
    if not counts.any():
        gap_group, sample_gap = _gaps_of(group, a, n_frames)
        return weights, weights[gap_group].astype(np.float32), sample_gap
    # pooled per bucket over the traces where a candidate runs (the hand one only on the rope ends)
    active = active_candidates(dynamics, character, r)  # (C, G)
    bsum = (sums * active).reshape(n_cand, r, n_buckets).sum(axis=1)  # (C, B)
    bcnt = counts.reshape(r, n_buckets).sum(axis=0)  # (B,)
    bcnt_active = (counts[None] * active).reshape(n_cand, r, n_buckets).sum(axis=1)  # (C, B)
    pooled = bsum / np.maximum(bcnt_active, 1)
    gb = np.arange(n_groups) % n_buckets
    # shrink a trace's MSE towards the pooled one; weights in scored samples (POOL_WEIGHT gaps' worth)
    prior = POOL_WEIGHT * np.maximum(length_of, 1.0)
    have_pool = bcnt[gb] > 0
    score = (sums + prior[None] * pooled[:, gb]) / np.maximum(counts + prior, 1e-12)[None]
    usable = have_pool & (counts + prior > 0)
    # a group without its own validation gaps but with a pooled score uses the pooled one
    score = np.where((counts > 0)[None], score, pooled[:, gb])
    score = np.maximum(score, 1e-12)
    inv = score ** -BLEND_POWER
    inv[~active] = 0.0  # not run: their rows are copies of the fallback
    w = (inv / inv.sum(axis=0, keepdims=True)).T  # (G, C)
    weights[usable] = w[usable]
    gap_weights, sample_gap = _speed_matched_weights(weights, usable, group, a, sample_speed, per_val, active,
                                                     prior, pooled, n_buckets, n_frames)
    return weights, gap_weights, sample_gap


def _gaps_of(group, a, n_frames):
    """The real gaps of the two-sided gap samples (group, a (M,) each: a gap is one trace's frames between
    two observed ones): (Q,) the group of each gap, in increasing order, and (M,) the gap of each sample."""
    key, sample_gap = np.unique(group * np.int64(n_frames) + a, return_inverse=True)
    return key // n_frames, sample_gap.ravel()


def _speed_matched_weights(weights, usable, group, a, sample_speed, per_val, active, prior, pooled, n_buckets,
                           n_frames):
    """(Q, C) float32 blend weights per real gap, (M,) int the gap of each sample: the group's score with
    every validation gap (its own and the bucket's pooled ones) weighed by how near its end speed is to
    the real gap's (see SPEED_KERNEL). per_val: per bucket round (vg, vs, err) of the scored validation
    samples: group, end speed (M_v,) and squared error (C, M_v). The other arguments as computed in
    :func:`validation_weights`."""
    gap_group, sample_gap = _gaps_of(group, a, n_frames)
    gap_speed = np.zeros(len(gap_group))
    gap_speed[sample_gap] = sample_speed
    gap_weights = weights[gap_group].astype(np.float32)
    if not per_val:
        return gap_weights, sample_gap
    val_group = np.concatenate([x[0] for x in per_val])
    val_log_speed = np.log(np.maximum(np.concatenate([x[1] for x in per_val]), 1e-12))
    val_err = np.concatenate([x[2] for x in per_val], axis=1)  # (C, M_v)
    val_bucket = val_group % n_buckets
    gap_log_speed = np.log(np.maximum(gap_speed, 1e-12))

    def kernel(gaps, vals):  # (len(gaps), len(vals))
        d = (gap_log_speed[gaps, None] - val_log_speed[None, vals]) / SPEED_KERNEL
        return np.exp(-0.5 * d * d)

    bounds = np.searchsorted(gap_group, np.arange(len(weights) + 1))  # the gaps are sorted by group
    for g in np.flatnonzero(usable & (bounds[1:] > bounds[:-1])):
        gaps = np.arange(bounds[g], bounds[g + 1])
        own = np.flatnonzero(val_group == g)
        pool = np.flatnonzero(val_bucket == g % n_buckets)
        k_own, k_pool = kernel(gaps, own), kernel(gaps, pool)
        runs = active[:, val_group[pool]].astype(np.float64)  # (C, P): the pooled scores count where a candidate runs
        num, den = k_pool @ (val_err[:, pool] * runs).T, k_pool @ runs.T  # (Q_g, C)
        # no validation gap of the bucket near this speed: the bucket's plain pooled score
        pooled_near = np.where(den > 1e-6, num / np.maximum(den, 1e-12), pooled[:, g % n_buckets][None])
        score = (k_own @ val_err[:, own].T + prior[g] * pooled_near) / (k_own.sum(axis=1) + prior[g])[:, None]
        inv = np.maximum(score, 1e-12) ** -BLEND_POWER
        inv[:, ~active[:, g]] = 0.0
        gap_weights[gaps] = inv / inv.sum(axis=1, keepdims=True)
    return gap_weights, sample_gap


def _validation_errors(pos, obs, arrays_real, rest_spacing, length, targets, hidden, hidden_all, dynamics=None,
                       character=None):
    """(C, Mv) squared error of every candidate on artificial gaps of `length` frames.

    targets = (vk, vj, va): the scored samples, their trace and the frame before their gap;
    hidden = (hk, hj, hs): the hidden samples at the scored frames (targets and hidden neighbours, the
    only ones the fillers read) and the first frame of their gap; hidden_all = (fk, fj): every hidden
    sample. arrays_real = (prev, nxt, left, right, cum_obs) of the real observations: the artificial
    versions are derived from them row by row, not recomputed over the whole take.
    """
    vk, vj, va = targets
    hk, hj, hs = hidden
    prev, nxt, left, right, cum_obs = arrays_real
    vb = va + length + 1
    obs_v = obs.copy()
    obs_v[hidden_all] = False
    rows = np.unique(hk)
    truth = pos[vk, vj].astype(np.float64)
    # pos, left and right are changed in place at the hidden samples / rows and restored after:
    # copies of whole-take arrays would cost memory on long takes
    saved_pos, saved_l, saved_r = pos[hk, hj].copy(), left[rows].copy(), right[rows].copy()
    try:
        left[rows], right[rows] = _nearest_observed_along_rope(obs_v[rows])
        # a hidden sample's gap ends: the real ones seen from just outside its artificial gap
        ha, hb = prev[hs - 1, hj].astype(np.int64), nxt[hs + length, hj].astype(np.int64)
        for _ in range(2):  # hidden samples get the first pass's estimates, as real missing ones have
            pos[hk, hj] = fillers.neighbours_motion(pos, obs_v, left, right, rest_spacing, hk, hj, ha, hb)
        held_end_first_pass(pos, hk, hj, ha, hb, character)
        # observed frames in va..vb per trace: the real count less the artificial gap where a trace is hidden
        windows = np.unique(hs)
        hid = np.zeros((len(windows), obs.shape[1]), bool)
        hid[np.searchsorted(windows, hs), hj] = True
        seen = cum_obs[vb + 1] - cum_obs[va] - length * hid[np.searchsorted(windows, va + 1)]
        cand = candidates(pos, obs_v, left, right, rest_spacing, vk, vj, va, vb, seen, dynamics,
                          character=character)
    finally:
        pos[hk, hj] = saved_pos
        left[rows], right[rows] = saved_l, saved_r
    return ((cand - truth[None]) ** 2).sum(axis=2)


def project_rest_spacing(arrays: RopeArrays, rest_spacing: np.ndarray, passes: int = 4):
    """Shorten every over-long segment touching an invented sample to its rest length; observed
    samples have infinite mass (never move). Vectorised over frames, one loop over segments."""
    pos, status = arrays.pos, arrays.status
    inv = status != OBSERVED
    all_rows = np.flatnonzero(inv.any(axis=1))
    step = max(1, REPAIR_CHUNK // max(1, status.shape[1]))
    for c0 in range(0, len(all_rows), step):  # frames are independent here: chunks bound the memory
        rows = all_rows[c0:c0 + step]
        p = pos[rows].astype(np.float64)  # (M, R, 3)
        m = inv[rows].astype(np.float64)  # inverse mass: 1 invented, 0 observed
        # Per segment, only the frames where it touches an invented sample can change: most
        # frames have one or two invented traces, so this skips most of the work.
        touching = [np.flatnonzero(m[:, j] + m[:, j + 1] > 0) for j in range(len(rest_spacing))]
        for _ in range(passes):
            for j, tr in enumerate(touching):
                if len(tr) == 0:
                    continue
                wa, wb = m[tr, j], m[tr, j + 1]
                wsum = wa + wb
                d = p[tr, j + 1] - p[tr, j]
                n = np.sqrt((d * d).sum(axis=1))
                over = n > rest_spacing[j]
                if not over.any():
                    continue
                safe_n = np.where(n > 0, n, 1.0)
                corr = np.where(over, (n - rest_spacing[j]) / safe_n / wsum, 0.0)
                p[tr, j] += (wa * corr)[:, None] * d
                p[tr, j + 1] -= (wb * corr)[:, None] * d
        pos[rows] = np.where(inv[rows][:, :, None], p, pos[rows]).astype(np.float32)
