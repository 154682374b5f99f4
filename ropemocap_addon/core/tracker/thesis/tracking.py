"""Porter (2012) chapter 3, faithfully: online marker tracking from the init frame forward.

Every equation is a small function named after it. Per frame i and trace j:

* if the trace is not on temporary markers, predict V_j^i (eq. 3.1 with the
  last velocity of eq. 3.2) and take the closest provisional marker within γ;
* otherwise (not found, or already on temporary markers) predict Ṽ_j^i from the
  two nearest neighbours whose last velocity is not based on temporary markers
  (eq. 3.3, then eq. 3.1), and, once the consecutive temporary markers are over
  the threshold, N_j^i by mid-point displacement from three neighbours (eq.
  3.4-3.5), combined as F = αṼ + (1−α)N with α = 1/consecutive temporaries
  (eq. 3.6); take the closest provisional marker to F within γ, else a temporary
  marker at F.

Where the thesis is ambiguous, and what we chose:

1. Eq. 3.2 ``v = (m^{i-2} − m^{i-1}) / (t^{i-2} − t^{i-1})``: numerator and denominator
   are both negated, so it is the ordinary backward difference (per second); we
   keep it exactly as written. Δt in eq. 3.1 is t^i − t^{i-1} from the frame numbers.
2. When V is used: while the previous sample m^{i-1} is a real marker. After a
   gap ends, the first velocity uses the temporary m^{i-2} ("proceeds using the
   last known velocity"). With only one known sample (the first tracked frame
   after a one-frame init), v = 0.
3. Eq. 3.3 writes v_{j+n} and v_{j+m}; the text says v_{j−n} and v_{j+m}: we use
   the nearest trace below (j−n) and above (j+m) whose last two samples are real
   markers ("last known velocities not based on temporary marker locations").
4. β "based on the relative positions of the neighbouring markers": β =
   s(j, j+m) / (s(j−n, j) + s(j, j+m)) with s the rest-spacing arc length, so the
   nearer neighbour weighs more. At a rope end (one side only) β puts all weight on
   the one neighbour; with no such neighbour at all ṽ = 0 (the trace holds still).
5. Which neighbours are j1, j2, j3 in eq. 3.4-3.5: three consecutive traces on one
   side, j1 adjacent to j, so N extrapolates the chain j3 → j2 → j1 one rest
   spacing l_{j1} = l(j, j1) further. Side: the one with fewer temporary markers
   among its three (ties: towards trace 0). Near a rope end with only two traces
   on a side, d̂ = Norm[m_j1 − m_j2]; with fewer than two on both sides there is no
   N and F = Ṽ. m^i of a neighbour is its position at frame i if it has been
   decided this frame, else at frame i−1.
6. "If the number of consecutive temporary markers is over a threshold then N is
   calculated": threshold 1, so N enters from the second consecutive temporary
   marker, which is where α = 1/n first drops below 1 anyway (at n = 1, α = 1 and F = Ṽ).
7. Order of assignment: all traces with a real previous sample search around V
   first, jointly and one-to-one (greedy by distance; the thesis does not say
   whether two traces may take one point: we never allow it); then the remaining
   traces, from trace 0 up, search around F among the points still free.
8. The thesis's init phase runs before tracking: frames init..init+W−1 keep the
   init-phase labels (average position within γ), tracking starts at init+W.
   Frames before the init frame are not tracked (the method is online and forward
   only): they are invented at the first known position.
9. γ is one constant radius for V and F alike (the thesis gives no growth).
"""

from __future__ import annotations

import numpy as np

from ..api import OBSERVED
from ..assign import greedy_assign
from ..errors import Cancelled
from ..state import RopeArrays

#: choice 6: N is used when the consecutive temporary markers are over this
N_THRESHOLD = 1


def eq_3_2_velocity(m_prev2, m_prev1, t_prev2: float, t_prev1: float) -> np.ndarray:
    """Eq. 3.2: v_j^{i-1} = (m_j^{i-2} − m_j^{i-1}) / (t^{i-2} − t^{i-1}), units per second."""
    return (np.asarray(m_prev2, dtype=np.float64) - m_prev1) / (t_prev2 - t_prev1)


def eq_3_1_predict(m_prev1, v, dt: float) -> np.ndarray:
    """Eq. 3.1: V_j^i = m_j^{i-1} + v_j^{i-1}·Δt."""
    return np.asarray(m_prev1, dtype=np.float64) + np.asarray(v, dtype=np.float64) * dt


def beta_from_arc(s_below: float, s_above: float) -> float:
    """Choice 4: β (weight of the neighbour below) = s_above / (s_below + s_above)."""
    return float(s_above / (s_below + s_above))


def eq_3_3_neighbour_velocity(v_below, v_above, beta: float) -> np.ndarray:
    """Eq. 3.3: ṽ_j^i = β·v_{j−n} + (1 − β)·v_{j+m}."""
    return beta * np.asarray(v_below, dtype=np.float64) + (1.0 - beta) * np.asarray(v_above, dtype=np.float64)


def eq_3_4_direction(m_j1, m_j2, m_j3=None) -> np.ndarray | None:
    """Eq. 3.4: d̂ = Norm[((m_j1 − m_j2) + (m_j2 − m_j3)) / 2]; with two neighbours only,
    Norm[m_j1 − m_j2] (choice 5). None when the direction is undefined (coincident points)."""
    m_j1 = np.asarray(m_j1, dtype=np.float64)
    m_j2 = np.asarray(m_j2, dtype=np.float64)
    d = (m_j1 - m_j2) if m_j3 is None else ((m_j1 - m_j2) + (m_j2 - np.asarray(m_j3, dtype=np.float64))) / 2.0
    n = float(np.sqrt(d @ d))
    if n == 0.0:
        return None
    return d / n


def eq_3_5_structure(m_j1, l_j1: float, d_hat) -> np.ndarray:
    """Eq. 3.5: N_j^i = m_j1^i + l_j1·d̂."""
    return np.asarray(m_j1, dtype=np.float64) + l_j1 * np.asarray(d_hat, dtype=np.float64)


def eq_3_6_blend(v_tilde, n_struct, consecutive_temporary: int) -> np.ndarray:
    """Eq. 3.6: F_j^i = α·Ṽ_j^i + (1 − α)·N_j^i, α = 1 / consecutive temporary markers."""
    alpha = 1.0 / max(1, consecutive_temporary)
    return alpha * np.asarray(v_tilde, dtype=np.float64) + (1.0 - alpha) * np.asarray(n_struct, dtype=np.float64)


def closest_within(pred, candidates: np.ndarray, gamma: float) -> int:
    """Index of the candidate closest to `pred` within γ, or -1 (the thesis's matching rule)."""
    if len(candidates) == 0:
        return -1
    d = np.sqrt(((candidates - pred) ** 2).sum(axis=1))
    c = int(np.argmin(d))
    return c if d[c] <= gamma else -1


class ThesisTracker:
    """The per-frame loop of thesis 3.5 over one take (forward from the init frame, online)."""

    def __init__(self, session, init, res, arrays: RopeArrays):
        self.s = session
        self.res = res
        self.a = arrays
        self.gamma = res.units(res.gamma_m)
        self.rest = init.rest_spacing.astype(np.float64)
        self.arc = np.concatenate(([0.0], np.cumsum(self.rest)))
        self.r = len(init.init_points)
        self.times = session.times

    def velocity(self, j: int, i: int):
        """Last velocity v_j^{i-1} from frames i-2, i-1 (eq. 3.2); zero with one sample only."""
        if i - 2 < 0 or np.isnan(self.a.pos[i - 2, j, 0]):
            return np.zeros(3)
        return eq_3_2_velocity(self.a.pos[i - 2, j], self.a.pos[i - 1, j], self.times[i - 2], self.times[i - 1])

    def real_velocity(self, j: int, i: int) -> bool:
        """Is trace j's last velocity (frames i-2, i-1) based on real markers only? (choice 3)"""
        st = self.a.status
        return i - 2 >= 0 and st[i - 1, j] == OBSERVED and st[i - 2, j] == OBSERVED

    def v_tilde(self, j: int, i: int, dt: float):
        """Ṽ_j^i: eq. 3.3 over the nearest real-velocity neighbours, then eq. 3.1."""
        below = next((n for n in range(j - 1, -1, -1) if self.real_velocity(n, i)), None)
        above = next((n for n in range(j + 1, self.r) if self.real_velocity(n, i)), None)
        if below is None and above is None:
            v = np.zeros(3)
        elif above is None:
            v = self.velocity(below, i)
        elif below is None:
            v = self.velocity(above, i)
        else:
            beta = beta_from_arc(self.arc[j] - self.arc[below], self.arc[above] - self.arc[j])
            v = eq_3_3_neighbour_velocity(self.velocity(below, i), self.velocity(above, i), beta)
        return eq_3_1_predict(self.a.pos[i - 1, j], v, dt)

    def n_structure(self, j: int, i: int, decided: np.ndarray, temp_run: np.ndarray):
        """N_j^i by eq. 3.4-3.5 from three neighbours on one side (choice 5), or None."""
        sides = []
        for sgn in (-1, +1):
            nb = [j + sgn * q for q in (1, 2, 3) if 0 <= j + sgn * q < self.r]
            if len(nb) >= 2:
                sides.append((int(sum(temp_run[n] > 0 for n in nb)), 0 if sgn < 0 else 1, nb))
        if not sides:
            return None
        _, _, nb = min(sides)

        def m(n):
            return self.a.pos[i if decided[n] else i - 1, n]

        d_hat = eq_3_4_direction(*[m(n) for n in nb])
        if d_hat is None:
            return None
        l_j1 = self.rest[min(j, nb[0])]
        return eq_3_5_structure(m(nb[0]), l_j1, d_hat)

    def step(self, i: int, temp_run: np.ndarray):
        a = self.a
        dt = float(self.times[i] - self.times[i - 1])
        o0 = int(self.s.offsets[i])
        pts = self.s.frame_points(i).astype(np.float64)
        taken = np.zeros(len(pts), dtype=bool)
        decided = np.zeros(self.r, dtype=bool)
        # pass 1: V for traces whose previous sample is real (choice 2, 7)
        on_real = np.flatnonzero(temp_run == 0)
        if len(on_real) and len(pts):
            preds = np.array([eq_3_1_predict(a.pos[i - 1, j], self.velocity(j, i), dt) for j in on_real])
            d = np.sqrt(((preds[:, None, :] - pts[None]) ** 2).sum(axis=2))
            got = greedy_assign(np.where(d <= self.gamma, d, np.inf))
            hit = got >= 0
            if hit.any():
                js, cs = on_real[hit], got[hit]
                a.observe(i, js, o0 + cs, pts[cs])
                taken[cs] = True
                decided[js] = True
                temp_run[js] = 0
        # pass 2: F = αṼ + (1−α)N for the rest, trace 0 up
        for j in np.flatnonzero(~decided).tolist():
            c = int(temp_run[j]) + 1  # consecutive temporaries if nothing is found now
            f = self.v_tilde(j, i, dt)
            if c > N_THRESHOLD:
                n_s = self.n_structure(j, i, decided, temp_run)
                if n_s is not None:
                    f = eq_3_6_blend(f, n_s, c)
            free = np.flatnonzero(~taken)
            hit = closest_within(f, pts[free], self.gamma)
            if hit >= 0:
                cidx = int(free[hit])
                a.observe(i, np.array([j]), np.array([o0 + cidx]), pts[cidx][None])
                taken[cidx] = True
                temp_run[j] = 0
            else:
                a.invent(i, np.array([j]), f[None])
                temp_run[j] = c
            decided[j] = True

    def run(self, k0: int, init, progress=None):
        a = self.a
        w = len(init.window_points)
        for q in range(w):
            k = k0 + q
            idx = init.window_points[q]
            ok = idx >= 0
            a.invent(k, np.arange(self.r), init.window_positions[q])
            if ok.any():
                a.observe(k, np.flatnonzero(ok), idx[ok], self.s.points[idx[ok]])
        # consecutive temporary markers at the end of the init window
        missing = init.window_points[::-1] < 0
        temp_run = np.where(missing.all(axis=0), w, np.argmin(missing, axis=0)).astype(np.int64)
        n = self.s.n_frames
        for i in range(k0 + w, n):
            if progress is not None and (i - k0) % 4096 == 0 and progress(0.7 * (i - k0) / max(1, n - k0)) is False:
                raise Cancelled()
            self.step(i, temp_run)
        a.hold_outside(k0, n - 1)


def track_thesis(session, init, res, arrays: RopeArrays, k0: int, progress=None):
    ThesisTracker(session, init, res, arrays).run(k0, init, progress)
