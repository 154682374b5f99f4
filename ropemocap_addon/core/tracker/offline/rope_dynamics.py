"""Gap fill by rope physics: the hidden stretch of rope simulated between the markers that are seen.

Kinematic fillers (spline, pattern fill) know nothing of what a rope is. Here the
rope between two observed markers (the gap's donors, see :func:`fillers.donors`)
is a chain of particles, SUB_PARTICLES per marker spacing, inextensible, under
gravity, never below the floor; its two end markers follow their measured
paths, and the hidden markers ride along as the physics takes them. A gap next
to a rope end has one pinned end and one free one (a whip's tip flies free as a
real one does).

Each gap is simulated twice: forward from its last observed frame a (the chain's
shape there a Catmull-Rom curve through the markers, its velocity the slope of
a parabola fitted to the shapes at a-3 .. a) and backward in time from b; the
two are blended linearly from a to b, so the estimate meets both real samples.
Running the time-reversed equations is sound for a rope: gravity and
inextensibility are time-symmetric, and the damping the solver adds is small.
Forward and backward runs, every gap of a batch of similar lengths and every
variant are one array of chains (padded to the longest), so the cost is in the
number of steps of the longest gap, not in the number of gaps.

The solver is position-based (as XPBD with zero compliance): per substep,
symplectic Euler under gravity, then red-black Gauss-Seidel projection of the
segment lengths and of the floor. Its stiffness is not a fact of the rope: a
softer solve damps the chain's own oscillations more (PBD's numerical damping),
which forgives an error in the initial velocity, a stiffer one passes tension
along as a taut rope does. Gap repair therefore runs the filler with two
relaxation factors of the projection and lets its self-validation choose.

Nothing here is read from how the sample sessions were made: the particle
count, solver and stiffness are this module's own, gravity comes from the
file's units and up axis, the floor from the lowest rope sample observed. It is,
though, the same kind of model as the sample sessions' simulated rope: on them it
may do better than on a real rope, which is one more reason it gets weight only
where a take's own observed samples vouch for it (gap_repair's self-validation).

Units are the file's; time is in frames (gravity in file units per frame²).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: particles per marker spacing of the simulated chain (the hidden shape between markers)
SUB_PARTICLES = 3
#: projection sweeps (red and black) per substep
ITERATIONS = 2
#: gaps longer than this (frames) are not simulated (NaN: the caller falls back)
MAX_FRAMES = 240
#: the solver's arithmetic: float32 halves the memory traffic of the many small array operations and
#: keeps 0.3 µm at 5 m in mm units, far below any capture's noise
SIM_DTYPE = np.float32
#: standard gravity, m/s²
G_M_S2 = 9.80665


@dataclass(frozen=True)
class RopeDynamics:
    """What the simulation needs to know of the capture.

    gravity: (3,) file units per frame² (pointing down the file's up axis).
    """

    gravity: np.ndarray
    fps: float
    up_index: int = 1
    #: height (file units, along the up axis) below which no particle goes: the floor the rope
    #: lies on, or None
    floor: float | None = None

    @classmethod
    def for_capture(cls, fps: float, metres_per_unit: float, up_index: int,
                    floor: float | None = None) -> RopeDynamics:
        g = np.zeros(3)
        g[up_index] = -G_M_S2 / metres_per_unit / (fps * fps)
        return cls(gravity=g, fps=float(fps), up_index=int(up_index), floor=floor)

    def substeps(self, rate_hz: float) -> int:
        """Substeps per frame for a solver running at rate_hz substeps per second."""
        return max(1, int(round(rate_hz / self.fps)))


def _catmull_rom(p0, p1, p2, p3, t):
    """(G, T, 3) uniform Catmull-Rom between p1 and p2 ((G, 3) each) at t (T,) in [0, 1)."""
    t = t[None, :, None]
    return 0.5 * (2 * p1[:, None] + (p2 - p0)[:, None] * t + (2 * p0 - 5 * p1 + 4 * p2 - p3)[:, None] * t * t
                  + (3 * p1 - p0 - 3 * p2 + p3)[:, None] * t * t * t)


def chain_shape(markers: np.ndarray) -> np.ndarray:
    """(G, n, 3) marker positions along the rope -> (G, (n-1)·SUB_PARTICLES + 1, 3) particles: a
    Catmull-Rom curve through them (the ends extrapolated straight)."""
    n = markers.shape[1]
    ext = np.concatenate((2 * markers[:, :1] - markers[:, 1:2], markers, 2 * markers[:, -1:] - markers[:, -2:-1]),
                         axis=1)
    t = np.arange(SUB_PARTICLES) / SUB_PARTICLES
    pieces = [_catmull_rom(ext[:, i], ext[:, i + 1], ext[:, i + 2], ext[:, i + 3], t) for i in range(n - 1)]
    pieces.append(markers[:, -1:])
    return np.concatenate(pieces, axis=1)


def simulate(x0, v0, pin_first, pin_last, first_mask, last_mask, factors, seg, gravity, substeps, record,
             floor=None, up_index=1):
    """Step chains through frames; returns (G, T+1, 3): the position of particle record (G,) int of
    each chain (the hidden marker) at frames 0..T.

    x0, v0: (G, P, 3) positions and velocities (per frame) at frame 0. pin_first / pin_last (G, T+1, 3):
    where the particles of first_mask / last_mask (G, P) bool are held at each frame (linear in
    between). factors: (ca, cb), each (G, P-1): the share of segment i's correction that particle i
    and i+1 take (inverse mass over the pair's sum; 0 for a pinned particle and for padding past a
    chain's end); seg (G, P-1) rest lengths. floor: no particle goes below this height along axis
    up_index (None: no floor).
    """
    g_count, n_p, _ = x0.shape
    n_frames = pin_first.shape[1] - 1
    h = 1.0 / substeps
    dt = SIM_DTYPE
    x, v = x0.astype(dt), v0.astype(dt)
    pin_first, pin_last = pin_first.astype(dt), pin_last.astype(dt)
    factors = tuple(f.astype(dt) for f in factors)
    seg = seg.astype(dt)
    gravity = np.asarray(gravity, dt)
    rows = np.arange(g_count)
    out = np.empty((g_count, n_frames + 1, 3))
    out[:, 0] = x[rows, record]
    fmask, lmask = first_mask[:, :, None], last_mask[:, :, None]
    ca, cb = factors
    # red-black sweeps as strided views: segments 0, 2, 4, ... then 1, 3, 5, ... are independent
    colours = []
    for first in (0, 1):
        m = len(range(first, n_p - 1, 2))
        if m:
            sl = slice(first, n_p - 1, 2)
            colours.append((slice(first, first + 2 * m - 1, 2), slice(first + 1, first + 2 * m, 2),
                            ca[:, sl][:, :, None], cb[:, sl][:, :, None], seg[:, sl]))
    step_g = gravity * h
    for f in range(n_frames):
        d_first = pin_first[:, f + 1] - pin_first[:, f]
        d_last = pin_last[:, f + 1] - pin_last[:, f]
        for s in range(substeps):
            u = (s + 1) * h
            v += step_g
            xp = x + v * h
            np.copyto(xp, (pin_first[:, f] + u * d_first)[:, None], where=fmask)
            np.copyto(xp, (pin_last[:, f] + u * d_last)[:, None], where=lmask)
            for _ in range(ITERATIONS):
                for sa, sb, fa, fb, rest in colours:
                    pa, pb = xp[:, sa], xp[:, sb]  # views
                    d = pb - pa
                    n = np.sqrt(np.einsum("gmi,gmi->gm", d, d))
                    corr = ((n - rest) / np.maximum(n, 1e-12))[:, :, None] * d
                    pa += fa * corr
                    pb -= fb * corr
                if floor is not None:
                    np.maximum(xp[:, :, up_index], floor, out=xp[:, :, up_index])
            v = (xp - x) * substeps
            x = xp
        out[:, f + 1] = x[rows, record]
    return out


def fill(pos, kk, jj, a, b, donor_l, donor_r, rest_spacing, dynamics: RopeDynamics, rate_hz: float,
         relaxations=(1.0,)) -> np.ndarray:
    """(V, M, 3) estimates of trace jj at frame kk for two-sided gap samples (a < kk < b, see
    fillers), one per relaxation factor (V,) of the length projection (1: plain Gauss-Seidel; above
    1, over-relaxed: a stiffer rope, as more substeps would give, at no extra steps).

    donor_l / donor_r (M,): the pinned chain ends (-1: none, the chain then runs free to the rope's
    end). pos (F, R, 3) finite everywhere (observed or earlier estimates). NaN rows for gaps longer
    than MAX_FRAMES or a rope of one marker."""
    r = pos.shape[1]
    relaxations = tuple(float(k) for k in relaxations)
    out = np.full((len(relaxations), len(kk), 3), np.nan)
    if r < 2 or len(kk) == 0:
        return out
    lo = np.where(donor_l >= 0, donor_l, 0)
    hi = np.where(donor_r >= 0, donor_r, r - 1)
    ok = (b - a <= MAX_FRAMES) & (hi > lo) & ((donor_l >= 0) | (donor_r >= 0))
    if not ok.any():
        return out
    # one simulation per gap (trace, a, b, chain): the samples of a gap share it
    sel = np.flatnonzero(ok)
    key = np.stack((jj, a, b, lo, hi, donor_l >= 0, donor_r >= 0), axis=1)[sel]
    gaps, sample_gap = np.unique(key, axis=0, return_inverse=True)
    sample_gap = sample_gap.ravel()
    substeps = dynamics.substeps(rate_hz)
    arc = np.concatenate(([0.0], np.cumsum(rest_spacing)))
    for batch in _batches(gaps[:, 2] - gaps[:, 1]):
        est = _simulate_gaps(pos, gaps[batch], arc, dynamics, substeps, relaxations)  # (V, G, n+1, 3)
        row = np.full(len(gaps), -1)
        row[batch] = np.arange(len(batch))
        mine = row[sample_gap] >= 0
        s = sel[mine]
        out[:, s] = est[:, row[sample_gap[mine]], kk[s] - a[s]]
    return out


#: gaps simulated together at most (arrays of BATCH_GAPS x 2 directions x particles)
BATCH_GAPS = 1024
#: a batch's longest gap is at most this many times its shortest (padding wastes little)
BATCH_LENGTH_RATIO = 1.25


def _batches(lengths: np.ndarray) -> list[np.ndarray]:
    """Gap indices grouped by similar length: the simulation steps every gap of a batch to the
    batch's longest, and its cost is in the number of steps, not the number of gaps."""
    order = np.argsort(lengths, kind="stable")
    out, first = [], 0
    for i in range(1, len(order) + 1):
        if (i == len(order) or i - first >= BATCH_GAPS
                or lengths[order[i]] > BATCH_LENGTH_RATIO * lengths[order[first]] + 2):
            out.append(order[first:i])
            first = i
    return out


def _simulate_gaps(pos, gaps, arc, dynamics, substeps, relaxations):
    """(V, G, n+1, 3) estimates at frames a + t (t = 0 .. the longest gap n) of gaps (G, 7) = (trace, a,
    b, lo, hi, lo pinned, hi pinned), one per relaxation factor (V,): forward from a and backward from
    b, every variant, in one simulation (2·V·G chains, each padded to the longest span), blended
    linearly from a to b."""
    j, a, b, lo, hi, pin_lo, pin_hi = gaps.T
    g = len(gaps)
    span = hi - lo
    n_p = int(span.max()) * SUB_PARTICLES + 1
    last = span * SUB_PARTICLES  # each chain's last real particle
    seg = np.zeros((g, n_p - 1))
    real_seg = np.arange(n_p - 1)[None] < last[:, None]
    seg[:] = ((arc[hi] - arc[lo]) / np.maximum(last, 1))[:, None]
    seg[~real_seg] = 0.0
    inv_mass = np.ones((g, n_p))
    inv_mass[pin_lo > 0, 0] = 0.0  # a donor; else the rope's free end
    inv_mass[np.arange(g)[pin_hi > 0], last[pin_hi > 0]] = 0.0
    inv_mass[np.arange(n_p)[None] > last[:, None]] = 0.0  # padding
    wsum = inv_mass[:, :-1] + inv_mass[:, 1:]
    safe = np.where(wsum > 0, wsum, 1.0)
    ca = np.where(real_seg, inv_mass[:, :-1] / safe, 0.0)
    cb = np.where(real_seg, inv_mass[:, 1:] / safe, 0.0)
    first_mask = np.zeros((g, n_p), bool)
    first_mask[:, 0] = pin_lo > 0
    last_mask = np.zeros((g, n_p), bool)
    last_mask[np.arange(g), last] = pin_hi > 0

    n_len = int((b - a).max())
    t = np.arange(n_len + 1)
    fwd_frames = np.minimum(a[:, None] + t[None], b[:, None])  # held at the far end past it
    bwd_frames = np.maximum(b[:, None] - t[None], a[:, None])
    frames = np.concatenate((fwd_frames, bwd_frames))
    start = np.concatenate((a, b))
    direction = np.concatenate((np.ones(g, np.int64), -np.ones(g, np.int64)))

    def twice(arr):  # the forward chains, then the backward ones
        return np.concatenate((arr, arr))

    x0, v0 = _initial_state(pos, twice(lo), twice(span), start, direction, (twice(ca), twice(cb)), twice(seg), n_p)
    n_var = len(relaxations)

    def every(arr):  # ... of every variant
        return np.concatenate([arr] * n_var)

    relax = np.repeat(np.asarray(relaxations), 2 * g)[:, None]
    track = simulate(every(x0), every(v0), every(pos[frames, twice(lo)[:, None]].astype(np.float64)),
                     every(pos[frames, twice(hi)[:, None]].astype(np.float64)), every(twice(first_mask)),
                     every(twice(last_mask)), (relax * every(twice(ca)), relax * every(twice(cb))),
                     every(twice(seg)), dynamics.gravity, substeps, every(twice((j - lo) * SUB_PARTICLES)),
                     dynamics.floor, dynamics.up_index)
    marker = track.reshape(n_var, 2, g, n_len + 1, 3)
    fwd, bwd = marker[:, 0], marker[:, 1]
    length = (b - a)[:, None]
    tt = np.minimum(t[None], length)
    back = bwd[:, np.arange(g)[:, None], length - tt]  # the backward run at frame a + t
    w = (tt / length)[None, :, :, None]
    return (1.0 - w) * fwd + w * back


#: the chain's velocity at a gap's end: slope at t = 0 of the least-squares parabola through the
#: shapes at t = 0, -1, ..., -(VELOCITY_SAMPLES - 1) frames (exact on a fall, and less noisy than
#: a three-point difference)
VELOCITY_SAMPLES = 4


def _slope_weights(n: int) -> np.ndarray:
    """(n,) w with sum w_i·y(-i) = y'(0) of the least-squares parabola through y(0), y(-1), ..."""
    t = -np.arange(n, dtype=np.float64)
    design = np.stack((np.ones(n), t, t * t), axis=1) if n >= 3 else np.stack((np.ones(n), t), axis=1)
    return np.linalg.pinv(design)[1]


def _initial_state(pos, lo, span, start, direction, factors, seg, n_p):
    """(x0, v0) (G, n_p, 3): each chain's shape at frame `start` (markers lo .. lo + span, padded to
    n_p particles by repeating its last) and its velocity (per frame, in the direction of the run)
    from the shapes at start, start - direction, ... (fewer near the take's edge; none: at rest).
    factors, seg: as for :func:`simulate`."""
    n_frames = pos.shape[0]

    def shape(frames):
        out = np.empty((len(lo), n_p, 3))
        for sp in np.unique(span):
            rows = np.flatnonzero(span == sp)
            markers = lo[rows, None] + np.arange(sp + 1)[None]
            chain = chain_shape(pos[frames[rows, None], markers].astype(np.float64))
            out[rows, :chain.shape[1]] = chain
            out[rows, chain.shape[1]:] = chain[:, -1:]
        return _project(out, factors, seg)

    x0 = shape(start)
    back = start[:, None] - direction[:, None] * np.arange(VELOCITY_SAMPLES)[None]  # (G, S)
    available = ((back >= 0) & (back < n_frames)).sum(axis=1)  # consecutive from start
    shapes = [x0] + [shape(np.clip(back[:, i], 0, n_frames - 1)) for i in range(1, VELOCITY_SAMPLES)]
    v0 = np.zeros_like(x0)
    for n in np.unique(available):
        if n < 2:
            continue
        w = _slope_weights(int(n))
        rows = available == n
        v0[rows] = sum(w[i] * shapes[i][rows] for i in range(int(n)))
    return x0, v0


def _project(x, factors, seg, passes: int = 4):
    """(G, P, 3) chain shapes moved onto their segment lengths seg (G, P-1): a few Gauss-Seidel
    passes with the correction shares `factors` of :func:`simulate` (0 on padding)."""
    x = x.copy()
    ca, cb = factors
    for _ in range(passes):
        for i in range(x.shape[1] - 1):
            d = x[:, i + 1] - x[:, i]
            n = np.sqrt((d * d).sum(axis=1))
            corr = ((n - seg[:, i]) / np.maximum(n, 1e-12))[:, None] * d
            x[:, i] += ca[:, i, None] * corr
            x[:, i + 1] -= cb[:, i, None] * corr
    return x
