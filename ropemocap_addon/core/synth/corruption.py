"""What a passive optical system does to true marker paths.

Input: true positions of all M markers (rope first, then body) per frame, in
metres, Y up, NaN where a (real) marker is absent; body occluder spheres.
Output: the written points frame by frame, each with a fragment ID (Motive's
"Unlabeled NNNN": a fragment is one unbroken run of one physical source) and
its true identity.

Effects, each one parameter of :class:`Corruption`:

- jitter: white Gaussian noise per coordinate (`jitter_m`);
- random dropouts: short gaps, a Boolean model of intervals whose union
  covers `dropout_fraction` of each marker's frames on average;
- occlusion (rope markers only): hidden when inside or within `contact_m` of
  a body sphere (pressed against the body, inside a fist) or when fewer than
  `min_cameras` of ~8 virtual camera directions see it past the body spheres;
- ghosts: short-lived reflections a few cm off a body marker;
- merges: two markers closer than `merge_m` become one point at the midpoint;
- fragment breaks: a new ID after every gap, at every merge and un-merge, and
  when a rope marker comes within `approach_m` of another marker (the labeller
  loses confidence), numbered upwards from `first_id` in order of appearance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

ROPE, CHARACTER, GHOST = 0, 1, 2


@dataclass
class Corruption:
    """Capture corruption parameters (metres, frames, per second)."""

    jitter_m: float = 0.0005
    dropout_fraction: float = 0.002
    dropout_mean_frames: float = 8.0
    occlusion: bool = True
    contact_m: float = 0.0
    n_cameras: int = 8
    camera_elevation_deg: float = 35.0
    min_cameras: int = 2
    ghost_rate_per_s: float = 0.3
    ghost_max_frames: int = 6
    merge_m: float = 0.01
    approach_m: float = 0.015
    first_id: int = 1000

    @classmethod
    def none(cls) -> Corruption:
        """A perfect capture: no noise, no gaps, no ghosts, no merges (IDs still start at first_id)."""
        return cls(jitter_m=0.0, dropout_fraction=0.0, occlusion=False, ghost_rate_per_s=0.0, merge_m=0.0,
                   approach_m=0.0)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Capture:
    """Written points of a take. N points, F frames; metres, Y up."""

    #: (N, 3) float64 written positions, frame by frame, within a frame by fragment ID
    points: np.ndarray
    #: (F + 1,) int64 frame offsets into points
    offsets: np.ndarray
    #: (N,) int64 fragment number (the "NNNN" of "Unlabeled NNNN")
    fragment_number: np.ndarray
    #: (N,) int8 ROPE / CHARACTER / GHOST
    kind: np.ndarray
    #: (N,) int32 rope marker j (kind ROPE) or body marker k (kind CHARACTER), -1 for a ghost
    marker: np.ndarray
    #: (N,) bool, the point is the midpoint of two merged markers
    merged: np.ndarray
    #: (F, M) bool: marker m was seen (alone or merged) at frame f
    seen: np.ndarray


def corrupt(true_pos, n_rope: int, occ_centres, occ_radii, fps: float, params: Corruption, seed: int,
            protect_frames=(), salt: int = 0, hidden=None) -> Capture:
    """Corrupt true marker paths (F, M, 3) metres (rope markers are the first `n_rope`).

    `protect_frames`: frame indices where every marker stays visible and unmerged and no
    ghost appears (the init frame: an animator picks a clean frame to start on).
    `salt` (e.g. a hash of the scenario name) keeps equal seeds of different takes apart.
    `hidden`: optional (F, M) bool samples hidden on purpose, on top of the random effects
    (protect_frames still win), e.g. markers hidden just around the init frame.
    """
    true_pos = np.asarray(true_pos, dtype=np.float64)
    n_frames, n_markers = true_pos.shape[:2]
    # one stream per effect, so changing one parameter leaves the others' random draws alone
    rng = {name: np.random.default_rng([seed, salt, k])
           for k, name in enumerate(("jitter", "drop", "ghost", "order"))}
    exists = np.all(np.isfinite(true_pos), axis=2)
    visible = exists & ~_random_dropouts(rng["drop"], n_frames, n_markers, params)
    if params.occlusion and n_rope and occ_centres is not None and len(occ_radii):
        visible[:, :n_rope] &= ~_occluded(true_pos[:, :n_rope], occ_centres, occ_radii, params)
    if hidden is not None:
        visible &= ~np.asarray(hidden, dtype=bool)
    protect = np.zeros(n_frames, dtype=bool)
    protect[list(protect_frames)] = True
    visible[protect] = exists[protect]

    noisy = true_pos + rng["jitter"].normal(0.0, params.jitter_m, true_pos.shape) if params.jitter_m else true_pos

    candidates, near, within_twice = _proximity(true_pos, exists, visible, n_rope, params, protect)
    pairs = _merge_pairs(*candidates)
    # close approach onsets break a marker's fragment (rope markers and the markers they approach);
    # with hysteresis: an approach ends only beyond twice the distance, so a marker hovering at the
    # threshold is one approach, not one per frame
    approaching = _hysteresis(near, ~within_twice)
    onset = approaching & ~np.vstack([np.zeros((1, n_markers), bool), approaching[:-1]])

    merged_flag = np.zeros((n_frames, n_markers), dtype=bool)
    for f, a, b in pairs:
        merged_flag[f, a] = merged_flag[f, b] = True
    single = visible & ~merged_flag
    prev_single = np.vstack([np.zeros((1, n_markers), bool), single[:-1]])
    starts = single & (~prev_single | onset)

    rows = []  # (frame, sort key, source id per fragment, x, y, z, kind, marker, merged)
    # single markers: fragment = running count of starts along each marker's visible frames
    ff, mm = np.nonzero(single)
    start_flat = starts[ff, mm]
    order = np.lexsort((ff, mm))
    ff, mm, start_flat = ff[order], mm[order], start_flat[order]
    frag_local = np.cumsum(start_flat) - 1  # fragment index, unique over all markers
    single_pts = noisy[ff, mm]
    kinds = np.where(mm < n_rope, ROPE, CHARACTER).astype(np.int8)
    marks = np.where(mm < n_rope, mm, mm - n_rope).astype(np.int32)
    rows.append((ff, frag_local, single_pts, kinds, marks, np.zeros(len(ff), bool)))
    n_frag = int(frag_local.max()) + 1 if len(frag_local) else 0

    # merged pairs: one fragment per run of consecutive frames of the same pair
    if pairs:
        pf = np.array([p[0] for p in pairs])
        pa = np.array([p[1] for p in pairs])
        pb = np.array([p[2] for p in pairs])
        order = np.lexsort((pf, pb, pa))
        pf, pa, pb = pf[order], pa[order], pb[order]
        new_run = np.ones(len(pf), bool)
        new_run[1:] = (pa[1:] != pa[:-1]) | (pb[1:] != pb[:-1]) | (pf[1:] != pf[:-1] + 1)
        run_id = n_frag + np.cumsum(new_run) - 1
        n_frag = int(run_id.max()) + 1
        mid = 0.5 * (noisy[pf, pa] + noisy[pf, pb])
        # a merged point belongs to the rope marker nearer to it (a is always a rope marker)
        b_rope = pb < n_rope
        d_a = np.linalg.norm(mid - true_pos[pf, pa], axis=1)
        d_b = np.linalg.norm(mid - true_pos[pf, np.minimum(pb, n_markers - 1)], axis=1)
        use_b = b_rope & (d_b < d_a)
        marker = np.where(use_b, pb, pa).astype(np.int32)
        rows.append((pf, run_id, mid, np.full(len(pf), ROPE, np.int8), marker, np.ones(len(pf), bool)))

    # ghosts near body markers
    g = _ghosts(rng["ghost"], true_pos[:, n_rope:], exists[:, n_rope:], fps, params, protect)
    if g is not None:
        gf, gid, gpos = g
        gpos = gpos + (rng["jitter"].normal(0.0, params.jitter_m, gpos.shape) if params.jitter_m else 0.0)
        rows.append((gf, n_frag + gid, gpos, np.full(len(gf), GHOST, np.int8), np.full(len(gf), -1, np.int32),
                     np.zeros(len(gf), bool)))
        n_frag += int(gid.max()) + 1 if len(gid) else 0

    frames = np.concatenate([r[0] for r in rows]).astype(np.int64)
    frag = np.concatenate([r[1] for r in rows]).astype(np.int64)
    pts = np.concatenate([r[2] for r in rows])
    kind = np.concatenate([r[3] for r in rows])
    marker = np.concatenate([r[4] for r in rows])
    merged = np.concatenate([r[5] for r in rows])

    # number fragments in order of first appearance; ties within a frame in random order,
    # so IDs at the first frame say nothing about which marker is which
    first_frame = np.full(n_frag, np.iinfo(np.int64).max)
    np.minimum.at(first_frame, frag, frames)
    tie = rng["order"].permutation(n_frag)
    rank = np.empty(n_frag, np.int64)
    rank[np.lexsort((tie, first_frame))] = np.arange(n_frag)
    number = params.first_id + rank[frag]

    order = np.lexsort((number, frames))
    frames = frames[order]
    offsets = np.zeros(n_frames + 1, np.int64)
    np.cumsum(np.bincount(frames, minlength=n_frames), out=offsets[1:])
    seen = visible.copy()
    return Capture(points=pts[order], offsets=offsets, fragment_number=number[order], kind=kind[order],
                   marker=marker[order], merged=merged[order], seen=seen)


def _random_dropouts(rng, n_frames, n_markers, params):
    """(F, M) bool hidden: union of intervals, geometric lengths with the given mean.

    For a Boolean model with start rate p per frame and mean length L the covered
    fraction is 1 - exp(-p L), so p = -ln(1 - fraction) / L gives the fraction asked for.
    """
    hidden = np.zeros((n_frames, n_markers), dtype=bool)
    if params.dropout_fraction <= 0 or n_frames == 0:
        return hidden
    mean = max(params.dropout_mean_frames, 1.0)
    p = -np.log1p(-params.dropout_fraction) / mean
    starts = rng.random((n_frames, n_markers)) < p
    sf, sm = np.nonzero(starts)
    length = rng.geometric(1.0 / mean, size=len(sf))
    delta = np.zeros((n_frames + 1, n_markers), dtype=np.int64)
    np.add.at(delta, (sf, sm), 1)
    np.add.at(delta, (np.minimum(sf + length, n_frames), sm), -1)
    return np.cumsum(delta[:-1], axis=0) > 0


def camera_directions(n: int, elevation_deg: float) -> np.ndarray:
    """(n, 3) unit directions from the capture volume towards n cameras on a ring (Y up)."""
    az = 2 * np.pi * (np.arange(n) + 0.5) / n
    el = np.radians(elevation_deg)
    return np.stack([np.cos(el) * np.cos(az), np.full(n, np.sin(el)), np.cos(el) * np.sin(az)], axis=1)


def _occluded(rope_pos, centres, radii, params, chunk=2048):
    """(F, R) bool: a rope marker in contact with the body or seen by < min_cameras cameras.

    Cameras are far away (directions only); a camera's line of sight from marker m is
    blocked by sphere (c, r) when c lies ahead along the direction u and within r of the
    line: (c - m).u > 0 and |c - m|^2 - ((c - m).u)^2 < r^2.
    """
    u = camera_directions(params.n_cameras, params.camera_elevation_deg)  # (C, 3)
    n_frames = len(rope_pos)
    out = np.zeros(rope_pos.shape[:2], dtype=bool)
    r2 = radii**2
    for a in range(0, n_frames, chunk):
        m = rope_pos[a:a + chunk]                                # (f, R, 3)
        c = centres[a:a + chunk]                                 # (f, S, 3)
        rel = c[:, None, :, :] - m[:, :, None, :]                # (f, R, S, 3)
        d2 = np.einsum("frsk,frsk->frs", rel, rel)
        contact = (np.sqrt(d2) < radii + params.contact_m).any(axis=2)
        along = rel @ u.T                                        # (f, R, S, C)
        blocked = (along > 0) & (d2[..., None] - along**2 < r2[None, None, :, None])
        seen_by = (~blocked.any(axis=2)).sum(axis=2)             # (f, R)
        out[a:a + chunk] = contact | (seen_by < params.min_cameras)
    return out


def _proximity(true_pos, exists, visible, n_rope, params, protect, chunk=4096):
    """Rope markers close to other markers, from true positions, in chunks of frames.

    Returns ((f, a, b, d) arrays of merge candidates: rope marker a and marker b, both
    visible, closer than merge_m at frame f, b > a when b is a rope marker; d their
    distance), near (F, M) bool: the marker is within approach_m of another (one of
    them a rope marker), and within_twice (F, M): the same within 2 * approach_m.
    """
    n_frames, n_markers = exists.shape
    near = np.zeros((n_frames, n_markers), dtype=bool)
    within_twice = np.zeros((n_frames, n_markers), dtype=bool)
    found = [[], [], [], []]
    empty = tuple(np.zeros(0, dtype) for dtype in (np.int64, np.int64, np.int64, float))
    if n_rope == 0 or (params.merge_m <= 0 and params.approach_m <= 0):
        return empty, near, within_twice
    safe = np.where(exists[..., None], true_pos, 1e9)
    idx = np.arange(n_rope)
    for start in range(0, n_frames, chunk):
        sl = slice(start, start + chunk)
        dist = np.linalg.norm(safe[sl, :n_rope, None, :] - safe[sl, None, :, :], axis=3)  # (f, R, M)
        dist[:, idx, idx] = np.inf
        both_vis = visible[sl, :n_rope, None] & visible[sl, None, :]
        if params.approach_m > 0:
            for out, limit in ((near, params.approach_m), (within_twice, 2 * params.approach_m)):
                close = (dist < limit) & both_vis
                out[sl, :n_rope] |= close.any(axis=2)  # rope marker j near anything
                out[sl] |= close.any(axis=1)           # any marker near some rope marker
        if params.merge_m > 0:
            merge = (dist < params.merge_m) & both_vis & ~protect[sl, None, None]
            f, a, b = np.nonzero(merge)
            keep = (b >= n_rope) | (b > a)  # each rope-rope pair once
            f, a, b = f[keep], a[keep], b[keep]
            for out, v in zip(found, (f + start, a, b, dist[f, a, b]), strict=True):
                out.append(v)
    if not found[0]:
        return empty, near, within_twice
    return tuple(np.concatenate(v) for v in found), near, within_twice


def _hysteresis(enter, leave) -> np.ndarray:
    """(F, M) bool state per column: switches on at `enter`, off at `leave`, else holds (starts off)."""
    n_frames = len(enter)
    frames = np.arange(n_frames)[:, None]
    last_event = np.maximum.accumulate(np.where(enter | leave, frames, -1), axis=0)
    cols = np.arange(enter.shape[1])[None, :]
    return (last_event >= 0) & enter[np.maximum(last_event, 0), cols]


def _merge_pairs(f, a, b, d):
    """[(frame, a, b)]: each marker merges at most once per frame, closest pairs first."""
    if len(f) == 0:
        return []
    order = np.lexsort((d, f))
    used = set()
    pairs = []
    for i in order:
        key_a, key_b = (f[i], a[i]), (f[i], b[i])
        if key_a in used or key_b in used:
            continue
        used.add(key_a)
        used.add(key_b)
        pairs.append((int(f[i]), int(a[i]), int(b[i])))
    return pairs


def _ghosts(rng, body_pos, body_exists, fps, params, protect):
    """Ghost reflections: (frames (n,), ghost index (n,), positions (n, 3)) or None."""
    n_frames, n_body = body_exists.shape
    if params.ghost_rate_per_s <= 0 or n_body == 0 or n_frames == 0:
        return None
    n = rng.poisson(params.ghost_rate_per_s * n_frames / fps)
    if n == 0:
        return None
    start = rng.integers(0, n_frames, n)
    length = rng.integers(1, params.ghost_max_frames + 1, n)
    anchor = rng.integers(0, n_body, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    offset = direction * rng.uniform(0.02, 0.08, n)[:, None]
    gi = np.repeat(np.arange(n), length)
    gf = start[gi] + (np.arange(len(gi)) - np.repeat(np.cumsum(length) - length, length))
    ok = gf < n_frames
    gi, gf = gi[ok], gf[ok]
    ok = body_exists[gf, anchor[gi]] & ~protect[gf]
    gi, gf = gi[ok], gf[ok]
    if len(gi) == 0:
        return None
    pos = body_pos[gf, anchor[gi]] + offset[gi]
    # one fragment per unbroken run (a ghost whose anchor goes missing mid-way splits in two)
    new_run = np.ones(len(gi), bool)
    new_run[1:] = (gi[1:] != gi[:-1]) | (gf[1:] != gf[:-1] + 1)
    return gf, np.cumsum(new_run) - 1, pos
