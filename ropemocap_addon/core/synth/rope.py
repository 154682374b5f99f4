"""A rope as an inextensible particle chain, solved with small-step XPBD.

Coordinates are metres, right-handed, **Y up**, floor at ``y = 0`` (Motive's
axes, so the simulation needs no conversion before it becomes a session).

Why small steps: Macklin et al. 2019 ("Small Steps in Physics Simulation")
show that many substeps with a single constraint iteration each converge
better than few substeps with many iterations, and every substep here costs
only a few dozen numpy calls on arrays of ~60 particles, so the call overhead,
not the arithmetic, sets the price. The per-frame substep count adapts to how
fast the pinned ends move (a whip flick gets many, a rope lying still few).

Constraints, each solved as vectorised Gauss-Seidel batches:

- stretch: distance ``|x[i+1] - x[i]| = l0`` (hard), in two colours (even and
  odd segments never share a particle, so each colour is one numpy update);
- bending: distance ``|x[i+2] - x[i]| = 2 l0`` with XPBD compliance (soft),
  solved Jacobi-style with half corrections (a particle is in <= 2 of them);
- ground: ``y >= radius`` with Coulomb friction on the contact displacement;
- pins: an end particle with zero inverse mass follows a given path.

After the last substep of a frame, extra stretch passes run until every
segment is within ``stretch_tolerance`` of its rest length, so recorded frames
are inextensible to that tolerance even during a whip's crack.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_M_S2 = 9.81


@dataclass
class RopeParams:
    """Physical rope. Lengths in metres, times in seconds."""

    #: total length, end particle to end particle
    length_m: float = 2.8
    #: reflective-tape markers along the rope (marker j sits mid-way in its 1/R share unless marker_arcs_m)
    n_markers: int = 14
    #: particles per marker spacing (even, so markers fall on particles)
    particles_per_marker: int = 4
    #: particle radius used for ground contact (rope ~1 cm thick)
    radius_m: float = 0.005
    #: XPBD compliance (m/N) of the bending constraints |x[i+2] - x[i]| = 2 l0: how far a chord
    #: gives per newton. ~1 m/N is a soft cotton rope, ~0.1 a PVC jump rope; 0 a rigid rod
    bend_compliance: float = 1.0
    #: mass of the whole rope (kg); with compliance sets how stiff bending feels
    mass_kg: float = 0.25
    #: air drag: velocity decays as exp(-drag * t)
    drag_per_s: float = 0.15
    #: Coulomb friction coefficient against the floor
    friction: float = 0.6
    #: floor height (m)
    floor_y: float = 0.0
    #: substeps per frame: at least this many ...
    min_substeps: int = 6
    #: ... at most this many ...
    max_substeps: int = 40
    #: ... and enough that a pinned end moves at most this fraction of a segment per substep
    max_pin_step_fraction: float = 0.15
    #: recorded frames keep every segment within this relative error of its rest length
    stretch_tolerance: float = 0.004
    #: (R,) increasing arc lengths (m) of the markers from end 0, for a rope taped unevenly (a marker then
    #: sits between two particles, interpolated along their segment); None: evenly, on particles
    marker_arcs_m: tuple | None = None

    @property
    def n_particles(self) -> int:
        return self.n_markers * self.particles_per_marker + 1

    @property
    def segment_m(self) -> float:
        return self.length_m / (self.n_particles - 1)

    @property
    def marker_particles(self) -> np.ndarray:
        """(R,) int64: particle index of each marker (marker j at (j + 1/2) * L / R); evenly taped ropes only."""
        if self.marker_arcs_m is not None:
            raise ValueError("an unevenly taped rope has its markers between particles: use markers_of")
        k = self.particles_per_marker
        if k % 2:
            raise ValueError("particles_per_marker must be even so markers sit on particles")
        return k // 2 + k * np.arange(self.n_markers, dtype=np.int64)

    @property
    def marker_spacing_m(self) -> float:
        """Mean arc length between consecutive markers (m) (the spacing itself when evenly taped)."""
        return self.length_m / self.n_markers

    @property
    def marker_spacings_m(self) -> np.ndarray:
        """(R - 1,) float64 arc length between consecutive markers (m)."""
        if self.marker_arcs_m is None:
            return np.full(self.n_markers - 1, self.marker_spacing_m)
        return np.diff(np.asarray(self.marker_arcs_m, dtype=np.float64))

    def markers_of(self, particles: np.ndarray) -> np.ndarray:
        """(..., R, 3) marker positions from (..., P, 3) particle positions."""
        if self.marker_arcs_m is None:
            return particles[..., self.marker_particles, :]
        # segments are straight in the model, so a marker between two particles is on the line between them
        along = np.asarray(self.marker_arcs_m, dtype=np.float64) / self.segment_m
        i = np.clip(np.floor(along).astype(np.int64), 0, self.n_particles - 2)
        u = (along - i)[:, None]
        return particles[..., i, :] * (1.0 - u) + particles[..., i + 1, :] * u


@dataclass
class RopeRun:
    """What a simulation produced. F frames, P particles, R markers."""

    #: (F, P, 3) float64 particle positions at each frame, metres, Y up
    particles: np.ndarray
    #: (F,) int32 substeps used to reach each frame from the previous one
    substeps: np.ndarray
    params: RopeParams
    #: (F, P, 3) float64 particle velocities (m/s) the solver carried out of each frame: with the
    #: positions, the whole state the simulation continues from (bench/physics_ceiling.py uses it)
    velocities: np.ndarray | None = None

    @property
    def markers(self) -> np.ndarray:
        """(F, R, 3) float64 marker positions (metres)."""
        return self.params.markers_of(self.particles)


def catmull_rom(samples: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Positions on a Catmull-Rom spline through per-frame samples.

    `samples` (F, 3) at integer frames 0..F-1; `frame` (n,) fractional frame
    indices in [0, F-1]. Returns (n, 3). Ends are clamped (repeat first/last).
    """
    n_frames = len(samples)
    i = np.clip(np.floor(frame).astype(np.int64), 0, max(n_frames - 2, 0))
    u = (frame - i)[:, None]
    p0 = samples[np.clip(i - 1, 0, n_frames - 1)]
    p1 = samples[i]
    p2 = samples[np.clip(i + 1, 0, n_frames - 1)]
    p3 = samples[np.clip(i + 2, 0, n_frames - 1)]
    u2 = u * u
    u3 = u2 * u
    return 0.5 * ((2 * p1) + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u2 + (-p0 + 3 * p1 - 3 * p2 + p3) * u3)


def polyline_shape(params: RopeParams, corners) -> np.ndarray:
    """(P, 3) particles spaced one segment apart (in arc length) along a polyline.

    `corners` (n, 3) metres; particle 0 at the first corner. A polyline shorter
    than the rope is extended along its last leg. Only a starting guess for the
    settle phase, which finds the real rest shape.
    """
    c = np.asarray(corners, dtype=np.float64)
    legs = np.diff(c, axis=0)
    leg_len = np.linalg.norm(legs, axis=1)
    keep = leg_len > 1e-9
    c = np.concatenate([c[:1], c[1:][keep]])
    legs, leg_len = legs[keep], leg_len[keep]
    s = np.arange(params.n_particles) * params.segment_m
    cum = np.concatenate([[0.0], np.cumsum(leg_len)])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(legs) - 1)
    u = (s - cum[i]) / leg_len[i]
    return c[i] + legs[i] * u[:, None]


def settle_shape(params: RopeParams, start, direction, end=None) -> np.ndarray:
    """(P, 3) a plausible resting guess: from the held end(s) straight down to the floor,
    then lying along the horizontal `direction`.

    With one end held at `start`, the rest of the rope lies along `direction`. With
    both ends held (`end` given), the rope drops from each hand, and the slack lies on
    the floor as a U that reaches out along `direction` from below the two hands.
    """
    floor = params.floor_y + params.radius_m
    d = np.asarray(direction, dtype=np.float64).copy()
    d[1] = 0.0
    d /= np.linalg.norm(d)
    a = np.asarray(start, dtype=np.float64)
    a_floor = np.array([a[0], floor, a[2]])
    if end is None:
        return polyline_shape(params, [a, a_floor, a_floor + d * params.length_m])
    b = np.asarray(end, dtype=np.float64)
    b_floor = np.array([b[0], floor, b[2]])
    across = np.linalg.norm(b_floor - a_floor)
    slack = params.length_m - (a[1] - floor) - (b[1] - floor) - across
    if slack < 0:  # too short to reach the floor: hang as a V below the midpoint of the hands
        half = params.length_m / 2
        gap = np.linalg.norm(b - a) / 2
        if half <= gap:
            raise ValueError("the rope is shorter than the distance between the hands holding it")
        bottom = (a + b) / 2 - np.array([0.0, np.sqrt(half**2 - gap**2), 0.0])
        return polyline_shape(params, [a, bottom, b])
    reach = d * (slack / 2)
    return polyline_shape(params, [a, a_floor, a_floor + reach, b_floor + reach, b_floor, b])


def simulate(params: RopeParams, fps: float, pins: dict, initial: np.ndarray, settle_s: float = 6.0,
             settle_drag_per_s: float = 4.0, colliders=None) -> RopeRun:
    """Simulate the rope over F frames.

    `pins` maps a particle (0 = first, -1 = last; 1 or -2 as well to clamp the
    rope's direction where it leaves a fist) to an (F, 3) path in metres: where
    it is held at each frame (Catmull-Rom between frames). `initial` (P, 3) is
    the starting shape; the rope first settles for `settle_s` seconds with the
    pins at their frame-0 positions and extra drag, then for another half
    second with normal drag, so frame 0 starts at rest.
    `colliders`: optional (centres (F, S, 3), radii (S,)) solid spheres the rope
    cannot enter (the torso and head: a rope slides over a body, not through it);
    centres move linearly between frames.
    """
    n_frames = len(next(iter(pins.values()))) if pins else 0
    if n_frames == 0:
        raise ValueError("simulate needs at least one pinned end with a path of one or more frames")
    # a key k >= 0 is particle k, a negative key counts from the far end (-1 the last particle)
    paths = {(k if k >= 0 else params.n_particles + k): np.asarray(path, np.float64) for k, path in pins.items()}
    solver = _Solver(params, initial, paths)
    if colliders is not None:
        solver.set_colliders(*colliders)
    dt_frame = 1.0 / fps

    # settle: ends held at their frame-0 positions
    still = {i: p[:1] for i, p in paths.items()}
    n_settle = int(round(settle_s * fps))
    for drag, frames in ((settle_drag_per_s, n_settle), (params.drag_per_s, int(round(0.5 * fps)))):
        solver.drag = drag
        held = {i: np.repeat(p, params.min_substeps, axis=0) for i, p in still.items()}
        for _ in range(frames):
            solver.step_frame(held, 0, dt_frame, params.min_substeps, moving=False)

    out = np.empty((n_frames, params.n_particles, 3))
    out_v = np.empty_like(out)
    used = np.zeros(n_frames, dtype=np.int32)
    out[0] = solver.x
    out_v[0] = solver.v
    solver.drag = params.drag_per_s
    substeps = _substeps_per_frame(params, paths, n_frames)
    substeps[0] = 0
    # every substep's pin target at once: substep s of frame f sits at fractional frame f - 1 + s / S_f
    first = np.concatenate([[0], np.cumsum(substeps)])
    frame_of = np.repeat(np.arange(n_frames), substeps)
    u = frame_of - 1 + (np.arange(first[-1]) - first[frame_of] + 1) / substeps[frame_of]
    targets = {i: catmull_rom(path, u) for i, path in paths.items()}
    for f in range(1, n_frames):
        a, b = first[f], first[f + 1]
        solver.step_frame({i: t[a:b] for i, t in targets.items()}, f - 1, dt_frame, int(substeps[f]))
        out[f] = solver.x
        out_v[f] = solver.v
        used[f] = substeps[f]
    return RopeRun(particles=out, substeps=used, params=params, velocities=out_v)


def resume(params: RopeParams, fps: float, held: dict, x0: np.ndarray, v0: np.ndarray, substeps,
           colliders=None, reverse: bool = False, final_velocity: bool = False):
    """Run the solver on from a given state, some particles held on given paths.

    `held` maps a particle index (>= 0) to its (T, 3) path over the T frames to run
    (Catmull-Rom between frames, as in `simulate`); `x0`, `v0` (P, 3) the positions
    (m) and velocities (m/s) at the first of them; `substeps` (T,) the substeps to
    reach each frame (entry 0 unused); `colliders` as in `simulate`, its centres
    (T, S, 3) over the same frames. With `reverse` the frames run backwards in
    time (the paths and colliders given in that order, `v0` the time-reversed
    velocity): gravity and the stretch constraints are time-symmetric, and drag
    turns into its opposite. Returns (T, P, 3) positions, frame 0 = `x0`; with
    `final_velocity` also the (P, 3) velocity (m/s, in the run's direction of time) at the last frame.
    """
    if not held:
        raise ValueError("resume needs at least one held particle with a path over the frames to run")
    paths = {int(i): np.asarray(p, np.float64) for i, p in held.items()}
    n_frames = len(next(iter(paths.values())))
    solver = _Solver(params, x0, paths)
    if colliders is not None:
        solver.set_colliders(*colliders)
    solver.v[...] = v0
    solver.drag = -params.drag_per_s if reverse else params.drag_per_s
    out = np.empty((n_frames, params.n_particles, 3))
    out[0] = solver.x
    for f in range(1, n_frames):
        n_sub = max(int(substeps[f]), params.min_substeps)
        u = (f - 1) + np.arange(1, n_sub + 1) / n_sub
        solver.step_frame({i: catmull_rom(p, u) for i, p in paths.items()}, f - 1, 1.0 / fps, n_sub)
        out[f] = solver.x
    return (out, solver.v.copy()) if final_velocity else out


def _substeps_per_frame(params, paths, n_frames):
    """(F,) substeps to reach frame f: enough for the fastest pin to move <= a fraction of a segment."""
    step = np.zeros(n_frames)
    for path in paths.values():
        if len(path) > 1:
            step[1:] = np.maximum(step[1:], np.linalg.norm(np.diff(path, axis=0), axis=1))
    need = np.ceil(step / (params.max_pin_step_fraction * params.segment_m))
    # look one frame ahead and behind: the rope keeps moving fast after the hand stops
    need = np.maximum(need, np.maximum(np.roll(need, 1), np.roll(need, -1)))
    return np.clip(need, params.min_substeps, params.max_substeps).astype(np.int64)


class _Solver:
    """The particle state and one lean substep loop."""

    def __init__(self, params: RopeParams, initial, paths):
        p = params.n_particles
        self.params = params
        self.x = np.array(initial, dtype=np.float64).reshape(p, 3)
        self.v = np.zeros_like(self.x)
        self.x_prev = self.x.copy()
        self.pinned = sorted(paths)
        w = np.ones(p)
        w[self.pinned] = 0.0
        self.w = w
        self.drag = params.drag_per_s
        self.l0 = params.segment_m
        # diagonal of J W J^T for the stretch constraints, plus a tiny compliance so a
        # rope pulled exactly straight between two held ends stays solvable
        self.diag = (w[:-1] + w[1:] + 1e-6).tolist()
        particle_mass = params.mass_kg / p
        # inverse masses are normalised to 1 per particle, so compliance scales by the particle mass
        self.bend_alpha = params.bend_compliance * particle_mass
        self.floor = params.floor_y + params.radius_m
        self.col_centres = None

    def set_colliders(self, centres, radii):
        self.col_centres = np.asarray(centres, dtype=np.float64)
        self.col_radii = np.asarray(radii, dtype=np.float64) + self.params.radius_m
        self.free = self.w > 0

    def step_frame(self, targets, frame_from, dt_frame, substeps, moving=True):
        """Advance one frame: `targets` maps a held particle to its (substeps, 3) positions."""
        h = dt_frame / substeps
        spheres = None
        if self.col_centres is not None:
            k = int(frame_from)
            c0 = self.col_centres[k]
            c1 = self.col_centres[min(k + 1, len(self.col_centres) - 1)] if moving else c0
            # skip the frame's collision tests when no particle can reach a sphere within it
            d = self.x[:, None, :] - c0[None]
            gap = (np.sqrt(np.einsum("psk,psk->ps", d, d)) - self.col_radii).min()
            travel = (np.sqrt(np.einsum("pk,pk->p", self.v, self.v)).max() * dt_frame * 2
                      + np.abs(c1 - c0).max() * 2 + 0.02)
            if gap < travel:
                spheres = (c0, c1 - c0)
        for s in range(substeps):
            self._substep(h, {i: t[s] for i, t in targets.items()})
            if spheres is not None:
                self._collide(spheres[0] + spheres[1] * ((s + 1) / substeps))
        self._enforce_lengths()

    def _collide(self, centres):
        """Push free particles out of the solid spheres (along the sphere's normal)."""
        x = self.x
        d = x[:, None, :] - centres[None]
        dist = np.sqrt(np.einsum("psk,psk->ps", d, d))
        inside = (dist < self.col_radii) & self.free[:, None]
        if not inside.any():
            return
        p, s = np.nonzero(inside)
        push = d[p, s] * ((self.col_radii[s] - dist[p, s]) / np.maximum(dist[p, s], 1e-9))[:, None]
        np.add.at(x, p, push)

    def _substep(self, h, pin_now):
        x, v, xp = self.x, self.v, self.x_prev
        v[:, 1] -= GRAVITY_M_S2 * h
        v *= np.exp(-self.drag * h)
        xp[...] = x
        x += v * h
        for i, pos in pin_now.items():
            x[i] = pos
        self._bend_pass(h)
        self._stretch_projection()
        self._ground(h)
        np.subtract(x, xp, out=v)
        v /= h

    def _stretch_projection(self):
        """One Newton step on all stretch constraints at once (Goldenthal et al. 2007, "fast projection").

        C_i = |x_{i+1} - x_i| - l0 for the P - 1 segments. With W the inverse masses and
        J = dC/dx, the step solves (J W J^T) lambda = -C and moves x by W J^T lambda. On a
        chain J W J^T is tridiagonal: diagonal w_i + w_{i+1}, off-diagonal
        -w_{i+1} n_i . n_{i+1} (n_i the unit segment directions). Solving it directly
        removes a stretch spread along the whole rope (a whip's or a jump rope's
        centrifugal pull) in one go, where Gauss-Seidel sweeps need ~P^2 passes.
        """
        x, w = self.x, self.w
        d = x[1:] - x[:-1]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        n = d / np.maximum(length, 1e-12)[:, None]
        off = -w[1:-1] * np.einsum("ij,ij->i", n[:-1], n[1:])
        lam = np.asarray(_solve_tridiagonal(self.diag, off.tolist(), (self.l0 - length).tolist()))
        # dx_j = w_j (lambda_{j-1} n_{j-1} - lambda_j n_j)
        g = lam[:, None] * n
        x[1:] += w[1:, None] * g
        x[:-1] -= w[:-1, None] * g

    def _bend_pass(self, h):
        """Soft bending: |x[i+2] - x[i]| -> 2 l0 with XPBD compliance, Jacobi with half steps."""
        x, w = self.x, self.w
        wa, wb = w[:-2], w[2:]
        d = x[2:] - x[:-2]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        # XPBD: dlambda = -C / (wa + wb + alpha / h^2), one iteration per substep (lambda starts at 0)
        scale = 0.5 * (length - 2 * self.l0) / (np.maximum(length, 1e-12) * (wa + wb + self.bend_alpha / (h * h)))
        d *= scale[:, None]
        x[:-2] += wa[:, None] * d
        x[2:] -= wb[:, None] * d

    def _ground(self, h):
        x, xp = self.x, self.x_prev
        below = x[:, 1] < self.floor
        if not below.any():
            return
        x[below, 1] = self.floor
        # Coulomb friction: the tangential displacement this substep loses mu * g * h^2 (normal force ~ weight)
        tang = x[below][:, [0, 2]] - xp[below][:, [0, 2]]
        dist = np.sqrt(np.einsum("ij,ij->i", tang, tang))
        keep = np.clip(1.0 - self.params.friction * GRAVITY_M_S2 * h * h / np.maximum(dist, 1e-15), 0.0, 1.0)
        x[below, 0] = xp[below, 0] + tang[:, 0] * keep
        x[below, 2] = xp[below, 2] + tang[:, 1] * keep

    def _enforce_lengths(self, max_passes=30):
        """Extra Newton steps (positions only) until every segment is within tolerance."""
        tol = self.params.stretch_tolerance * self.l0
        x = self.x
        for _ in range(max_passes):
            d = np.diff(x, axis=0)
            err = np.abs(np.sqrt(np.einsum("ij,ij->i", d, d)) - self.l0).max()
            if err <= tol:
                return
            self._stretch_projection()
            np.maximum(x[:, 1], self.floor, out=x[:, 1])


def _solve_tridiagonal(diag, off, rhs):
    """Solve a symmetric tridiagonal system (Thomas algorithm) on Python floats.

    `diag` (n,) and `rhs` (n,) lists, `off` (n-1,) list of the off-diagonal.
    A scalar loop: for n ~ 60 it takes ~15 us, where np.linalg.solve pays
    ~20 us single-threaded and ~300 us once BLAS threads wake up.
    """
    n = len(diag)
    cs = [0.0] * n
    ds = [0.0] * n
    c = 0.0
    dv = 0.0
    o_prev = 0.0
    for i in range(n):
        o = off[i] if i < n - 1 else 0.0
        beta = diag[i] - o_prev * c
        c = o / beta
        dv = (rhs[i] - o_prev * dv) / beta
        cs[i] = c
        ds[i] = dv
        o_prev = o
    out = [0.0] * n
    xn = 0.0
    for i in range(n - 1, -1, -1):
        xn = ds[i] - cs[i] * xn
        out[i] = xn
    return out
