"""`synth random`: a take drawn at random from a seed, to catch a tracker tuned on a few scenarios.

Every seed draws (see docs/accuracy/generalise.md for the distributions):
the rope (length, marker count, uneven taping, stiffness, drag, friction, mass),
the frame rate, the file's units, the motion kind and its parameters (which
hand(s) hold it, tempo, size), where the body stands and faces, the idle
stretch, the init frame (usually in the idle stretch; sometimes while the rope
already moves; sometimes with markers hidden in the frames around it, never at
it) and the capture's corruption (each :class:`Corruption` field over a range
that reaches past the defaults). `draw_plan(seed)` only draws (cheap, no
simulation); `generate_random(seed)` simulates and corrupts the take.

Seeds 0-199 are the tuning split, 10000-10099 the held-out set of
`bench generalise`; nothing here treats any seed differently.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import CommandError
from .corruption import Corruption
from .generate import package
from .random_motions import MOTIONS
from .rope import RopeParams, simulate
from .truth import rope_seen_table

SCENARIO = "random"

# --- the distributions (documented in docs/accuracy/generalise.md) ---------------------------------------
ROPE_LENGTH_M = (0.5, 5.0)
MARKERS = (6, 24)
#: markers are at least this far apart on average (tape on a real rope; also caps a short rope's count)
MIN_MEAN_SPACING_M = 0.05
#: each marker sits up to this fraction of the mean spacing off its even position
TAPING_IRREGULARITY = 0.2
#: no tape this close to a held end (m): a marker there would sit inside the fist (the hand's occluder
#: sphere is 5 cm, the grip 2 cm off its centre) and be seen at the init frame only
HELD_END_CLEAR_M = 0.1
#: particles of the simulated rope per marker spacing: even, so that a segment is about this long (m)
SEGMENT_TARGET_M = 0.06
FRAME_RATES_HZ = (60.0, 90.0, 100.0, 120.0, 144.0, 150.0, 180.0, 200.0, 240.0, 250.0, 300.0, 360.0)
UNITS = ("m", "cm", "mm")
SECONDS = (4.0, 8.0)
IDLE_S = (0.5, 1.2)
#: share of takes whose init frame is while the rope moves, and of takes with markers hidden around it
P_MOVING_INIT = 0.2
P_HIDDEN_NEAR_INIT = 0.25
#: markers hidden near the init frame stay hidden up to this long on each side of it (s)
HIDDEN_NEAR_INIT_S = 0.15
#: the body stands anywhere within this of the origin (m), facing any way
PLACEMENT_M = 1.5


@dataclass
class TakePlan:
    """Everything a seed draws for one take (metres, seconds, Hz)."""

    seed: int
    #: motion kind, a key of random_motions.MOTIONS
    kind: str
    #: the hand(s) holding the rope: ("Right",), ("Left",) or ("Left", "Right"); the first holds end 0
    hands: tuple
    fps: float
    seconds: float
    units: str
    rope: RopeParams
    #: the motion kind's own parameters (random_motions.draw_<kind>)
    motion: dict
    #: (x, z, yaw): where the body stands (m) and which way it faces (radians, 0 faces +Z)
    placement: tuple
    #: the motion starts here; before it nothing moves (s)
    idle_s: float
    #: time of the init frame (s)
    init_s: float
    #: the init frame is in the motion, not the idle stretch
    init_moving: bool
    #: markers hidden around the init frame: (simulation marker index, frames hidden before, frames after)
    hidden_near_init: list = field(default_factory=list)
    corruption: Corruption = field(default_factory=Corruption)

    @property
    def n_frames(self) -> int:
        return int(round(self.seconds * self.fps))

    @property
    def init_index(self) -> int:
        return min(int(round(self.init_s * self.fps)), self.n_frames - 1)

    def facts(self) -> dict:
        """What the seed drew, JSON-able (Truth.metadata["random_take"])."""
        rope = self.rope
        return {"kind": self.kind, "hands": list(self.hands), "fps": self.fps, "seconds": self.seconds,
                "units": self.units, "rope_length_m": rope.length_m, "rope_markers": rope.n_markers,
                "marker_arcs_m": list(rope.marker_arcs_m), "bend_compliance": rope.bend_compliance,
                "drag_per_s": rope.drag_per_s, "friction": rope.friction, "mass_kg": rope.mass_kg,
                "particles_per_marker": rope.particles_per_marker, "motion": dict(self.motion),
                "placement": list(self.placement), "idle_s": self.idle_s, "init_s": self.init_s,
                "init_moving": self.init_moving, "hidden_near_init": [list(h) for h in self.hidden_near_init],
                "corruption": asdict(self.corruption)}


def _log_uniform(rng, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_rope(rng, held_ends: int, kind_min_length_m: float = 0.0) -> RopeParams:
    """A rope: length, markers (evenly spaced on average, each taped up to ±20 % of the spacing off), physics.

    `held_ends` (1: end 0, 2: both) are kept clear of tape for HELD_END_CLEAR_M.
    """
    length = float(rng.uniform(max(ROPE_LENGTH_M[0], kind_min_length_m), ROPE_LENGTH_M[1]))
    taped = length - held_ends * HELD_END_CLEAR_M  # the stretch the markers are spread over
    most = min(MARKERS[1], int(taped / MIN_MEAN_SPACING_M + 1e-9))
    n = int(rng.integers(MARKERS[0], most + 1))
    spacing = taped / n
    arcs = HELD_END_CLEAR_M + (np.arange(n) + 0.5) * spacing
    arcs += rng.uniform(-TAPING_IRREGULARITY, TAPING_IRREGULARITY, n) * spacing
    per_marker = int(np.clip(2 * round(length / n / SEGMENT_TARGET_M / 2), 2, 8))
    return RopeParams(length_m=length, n_markers=n, particles_per_marker=per_marker,
                      bend_compliance=_log_uniform(rng, 0.02, 2.0), mass_kg=length * float(rng.uniform(0.05, 0.2)),
                      drag_per_s=float(rng.uniform(0.1, 0.4)), friction=float(rng.uniform(0.3, 0.8)),
                      marker_arcs_m=tuple(float(a) for a in arcs))


def draw_corruption(rng, fps: float) -> Corruption:
    """Every effect over a plausible range, most reaching past the defaults (Corruption())."""
    return Corruption(
        jitter_m=float(rng.uniform(0.0002, 0.0015)),
        dropout_fraction=_log_uniform(rng, 0.0005, 0.02),
        dropout_mean_frames=max(1.0, float(rng.uniform(0.02, 0.15)) * fps),
        occlusion=True,
        contact_m=float(rng.uniform(0.0, 0.02)),
        n_cameras=int(rng.integers(6, 13)),
        camera_elevation_deg=float(rng.uniform(20.0, 55.0)),
        min_cameras=int(rng.integers(2, 4)),
        ghost_rate_per_s=_log_uniform(rng, 0.05, 3.0),
        ghost_max_frames=int(rng.integers(2, 13)),
        merge_m=float(rng.uniform(0.005, 0.02)),
        approach_m=float(rng.uniform(0.01, 0.03)),
        first_id=int(rng.integers(1, 5001)),
    )


def _draw_hidden_near_init(rng, n_markers: int, fps: float) -> list:
    """[(marker, frames before, frames after)]: 1-3 markers hidden just around the init frame."""
    most = max(1, round(HIDDEN_NEAR_INIT_S * fps))
    out = []
    for j in sorted(rng.choice(n_markers, size=int(rng.integers(1, min(3, n_markers // 3) + 1)), replace=False)):
        before, after = int(rng.integers(0, most + 1)), int(rng.integers(0, most + 1))
        out.append((int(j), before, max(after, 1 if before == 0 else 0)))
    return out


def draw_plan(seed: int) -> TakePlan:
    """Draw one take's parameters from `seed` (deterministic; no simulation)."""
    rng = np.random.default_rng([int(seed), 0x52414E44])  # "RAND": apart from the scenarios' streams
    kind = str(rng.choice(sorted(MOTIONS)))
    motion = MOTIONS[kind]
    n_hands = int(rng.choice(motion.hand_counts))
    rope = draw_rope(rng, n_hands, motion.min_length_m)
    hands = ("Left", "Right") if n_hands == 2 else (str(rng.choice(["Left", "Right"])),)
    if n_hands == 2 and rng.random() < 0.5:
        hands = hands[::-1]  # which hand holds end 0
    fps = float(rng.choice(FRAME_RATES_HZ))
    seconds = float(rng.uniform(*SECONDS))
    idle_s = float(rng.uniform(*IDLE_S))
    init_moving = bool(rng.random() < P_MOVING_INIT)
    init_s = float(rng.uniform(idle_s + 0.4, seconds - 1.5) if init_moving else rng.uniform(0.15, idle_s - 0.1))
    hidden = _draw_hidden_near_init(rng, rope.n_markers, fps) if rng.random() < P_HIDDEN_NEAR_INIT else []
    return TakePlan(seed=int(seed), kind=kind, hands=hands, fps=fps, seconds=seconds, units=str(rng.choice(UNITS)),
                    rope=rope, motion=motion.draw(rng, rope.length_m),
                    placement=(float(rng.uniform(-PLACEMENT_M, PLACEMENT_M)),
                               float(rng.uniform(-PLACEMENT_M, PLACEMENT_M)), float(rng.uniform(-np.pi, np.pi))),
                    idle_s=idle_s, init_s=init_s, init_moving=init_moving, hidden_near_init=hidden,
                    corruption=draw_corruption(rng, fps))


def build_scene(plan: TakePlan):
    """The plan's Scene (metres, Y up), with its init frame and the markers hidden around it."""
    t = np.arange(plan.n_frames) / plan.fps
    scene = MOTIONS[plan.kind].build(t, plan.fps, plan)
    scene.init_index = plan.init_index
    if plan.hidden_near_init:
        hidden = np.zeros((plan.n_frames, plan.rope.n_markers), dtype=bool)  # (F, R) simulation marker order
        k = plan.init_index
        for j, before, after in plan.hidden_near_init:
            hidden[max(k - before, 0):k, j] = True
            hidden[k + 1:k + 1 + after, j] = True
        scene.hidden_rope = hidden
    scene.extra = {"random_take": plan.facts()}
    return scene


def generate_random(seed: int, corruption: Corruption | None = None):
    """(Session, Truth) of the take `seed` draws; `corruption` replaces the drawn one (e.g. Corruption.none())."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise CommandError(f"a random take's seed is a whole number 0 or more, got {seed!r}")
    plan = draw_plan(int(seed))
    scene = build_scene(plan)
    run = simulate(scene.rope, plan.fps, scene.pins, scene.initial, colliders=scene.colliders)
    session, truth = package(SCENARIO, scene, run, plan.fps, plan.seed, plan.units,
                             plan.corruption if corruption is None else corruption)
    truth.rope_seen = rope_seen_table(session.point_frame_index, truth.point_kind, truth.point_marker,
                                      session.n_frames, truth.rope.shape[1])
    moving = run.markers[max(scene.idle_end, 0):]
    speed = np.linalg.norm(np.diff(moving, axis=0), axis=2) * plan.fps  # (F', R) m/s after the idle stretch
    truth.metadata["rope_speed_m_s"] = {"p50": float(np.median(speed)), "p99": float(np.percentile(speed, 99)),
                                        "max": float(speed.max())}
    return session, truth
