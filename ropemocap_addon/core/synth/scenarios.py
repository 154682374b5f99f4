"""The procedural scenarios: a body plan, how the rope is held, and where it starts.

Each scenario function takes the frame times `t` (F,) seconds and a random
generator (small variations of tempo and size by seed) and returns a
:class:`Scene`. Metres, Y up, floor at y = 0, the character at the origin
facing +Z at the start. Every scenario opens with an idle stretch of
``IDLE_S`` seconds in which nothing moves and the rope lies or hangs clear of
the body; its middle frame is the init frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .motion import blend, body_to_world, hermite_keys, phase_from_rate, smoothstep
from .rope import RopeParams, settle_shape
from .skeleton import (
    ANKLE_HEIGHT_M,
    GRIP_OFFSETS,
    HIPS_HEIGHT_M,
    BodyPlan,
    SkeletonMotion,
    attach,
    build_motion,
    occluder_spheres,
    place_markers,
    solid_spheres,
)

#: idle stretch at the start of every scenario (s)
IDLE_S = 1.0


@dataclass
class Scene:
    """A scenario before the rope is simulated. F frames, metres, Y up."""

    rope: RopeParams
    #: rope end (0 or -1) -> (F, 3) path it is held at
    pins: dict
    #: (P, 3) starting shape for the settle phase
    initial: np.ndarray
    #: the character's skeleton motion (None for the hybrid: real markers only)
    skeleton: SkeletonMotion | None
    #: (F, K, 3) true body markers (NaN where a real marker is missing)
    character: np.ndarray
    character_names: list
    #: occluder spheres: centres (F, S, 3) and radii (S,)
    occluder_centres: np.ndarray
    occluder_radii: np.ndarray
    #: solid spheres the rope cannot pass through: centres (F, S', 3) and radii (S',), or None
    colliders: tuple | None
    #: last frame index of the idle stretch (inclusive)
    idle_end: int
    #: which body part holds each end, e.g. {"end0": "RightHand", "end1": "free"}
    holders: dict = field(default_factory=dict)
    notes: str = ""
    #: more facts for Truth.metadata (JSON-able), e.g. the hybrid's source file
    extra: dict = field(default_factory=dict)
    #: frame index of the init frame (every rope marker is written alone there); None: the middle of the
    #: idle stretch. The random takes put it elsewhere too, e.g. while the rope moves
    init_index: int | None = None
    #: (F, R) bool rope marker samples hidden on purpose (simulation's marker order), e.g. around the
    #: init frame; None: only the capture's own effects hide markers
    hidden_rope: np.ndarray | None = None


# --- the standing body ------------------------------------------------------------------------

def standing_targets(t):
    """Body-frame targets of a person standing still, arms hanging (F-shaped arrays)."""
    f = len(t)
    ones = np.ones(f)
    return {
        "root": np.stack([0 * ones, (HIPS_HEIGHT_M - 0.01) * ones, 0 * ones], 1),
        "wrist": {"Left": np.tile([0.20, 0.89, 0.04], (f, 1)), "Right": np.tile([-0.20, 0.89, 0.04], (f, 1))},
        "ankle": {"Left": np.tile([0.10, ANKLE_HEIGHT_M, 0.0], (f, 1)),
                  "Right": np.tile([-0.10, ANKLE_HEIGHT_M, 0.0], (f, 1))},
    }


def _elbow_poles(f, yaw):
    """Elbows point back, out and down (world directions)."""
    out = {}
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        local = np.tile([0.6 * sx, -0.3, -1.0], (f, 1))
        out[side] = body_to_world(local, np.zeros((f, 2)), yaw)
    return out


def body_plan(t, root_local, wrists, ankles, root_xz=None, yaw=None, lean=None, hand_flex=None) -> BodyPlan:
    """A BodyPlan from body-frame targets (F, 3) and the body's path on the floor (root_xz (F, 2), yaw (F,))."""
    f = len(t)
    root_xz = np.zeros((f, 2)) if root_xz is None else root_xz
    yaw = np.zeros(f) if yaw is None else yaw
    to_world = lambda p: body_to_world(p, root_xz, yaw)  # noqa: E731
    return BodyPlan(
        root_position=to_world(root_local),
        yaw=yaw,
        spine_flex=np.zeros(f) if lean is None else lean,
        wrist_targets={s: to_world(w) for s, w in wrists.items()},
        elbow_poles=_elbow_poles(f, yaw),
        ankle_targets={s: to_world(a) for s, a in ankles.items()},
        hand_flex=hand_flex or {},
    )


#: jump rope handles: the rope leaves a 12 cm handle at the thumb end of the fist (hand +Z);
#: without them the rope's first half metre sweeps through the forearms at every turn
HANDLE_OFFSETS = {"LeftHand": (-0.005, -0.09, 0.12), "RightHand": (0.005, -0.09, 0.12)}


def _grip(rot, pos, side: str, offsets=None) -> np.ndarray:
    """(F, 3) where `side`'s hand holds the rope, from the joints' world rotations and positions."""
    return attach(rot, pos, side + "Hand", (offsets or GRIP_OFFSETS)[side + "Hand"])


def finish_scene(t, plan, fps, rope, pins_by_side, initial_fn, idle_end, holders, notes="", fixed_pins=None,
                 grip_offsets=None):
    """Build the motion, the marker set, the occluders and the pins of a skeleton scenario."""
    motion = build_motion(plan, fps)
    rot, pos = motion.world()
    markers, names = place_markers(rot, pos)
    centres, radii = occluder_spheres(pos, rot)
    solid = solid_spheres()
    pins = {end: _grip(rot, pos, side, grip_offsets) for end, side in pins_by_side.items()}
    if fixed_pins:
        pins.update(fixed_pins(pins))
    return Scene(rope=rope, pins=pins, initial=initial_fn(pins), skeleton=motion, character=markers,
                 character_names=names, occluder_centres=centres, occluder_radii=radii,
                 colliders=(centres[:, solid], radii[solid]), idle_end=idle_end, holders=holders, notes=notes)


def _idle_end(t):
    return int(np.searchsorted(t, IDLE_S, side="right") - 1)


# --- scenarios ------------------------------------------------------------------------------------

def jump_rope(t, fps, rng):
    """Both hands turn a 2.8 m rope over the head and under the feet; the body hops each turn."""
    f = len(t)
    base = standing_targets(t)
    rate = JUMP_RATE_HZ * (1 + 0.04 * rng.uniform(-1, 1))  # turns per second
    start = IDLE_S + 0.3
    # hands start at the bottom of their circles (phase pi) and turn forward:
    # bottom -> back -> top -> front (the circle runs from +Y towards +Z, about +X)
    phase = np.pi + phase_from_rate(t, rate * smoothstep(t, IDLE_S, start))
    radius = 0.12 + 0.22 * (1 - smoothstep(t, start + 0.5, start + 2.5))  # a big first swing, then wrist circles
    wrists = {}
    # people are not symmetric: the right hand leads a little and turns a slightly wider circle
    # (a mirror-symmetric drive also folds the rope's middle onto itself at the top of each turn)
    for side, sx, lead, wider in (("Left", 1.0, 0.0, 1.0), ("Right", -1.0, 0.25, 1.15)):
        centre = np.tile([0.42 * sx, 1.00, 0.20], (f, 1))
        ph = phase + lead * smoothstep(t, IDLE_S, start)
        circle = centre + np.stack([0 * t, np.cos(ph), np.sin(ph)], 1) * (radius * wider)[:, None]
        # idle: hands low and a little behind the hips, the rope lying on the floor behind the heels
        idle = np.tile([0.40 * sx, 0.70, -0.08], (f, 1))
        wrists[side] = blend(idle, circle, smoothstep(t, IDLE_S, start))
    # hop while the rope passes under the feet
    hop_on = smoothstep(t, start + 1.0, start + 1.5)
    hop_phase = phase - JUMP_HOP_LAG_RAD
    hop = 0.07 * np.clip(np.cos(hop_phase), 0, None) ** 2 * hop_on
    root = base["root"].copy()
    root[:, 1] += hop - 0.025 * np.clip(-np.cos(hop_phase), 0, None) * hop_on
    ankles = {s: a + np.stack([0 * t, hop, 0 * t], 1) for s, a in base["ankle"].items()}
    plan = body_plan(t, root, wrists, ankles, lean=np.full(f, 0.05))
    rope = RopeParams(length_m=2.8, n_markers=14, bend_compliance=0.02, drag_per_s=0.12)

    def initial(pins):
        return settle_shape(rope, pins[0][0], [0, 0, -1], end=pins[-1][0])

    return finish_scene(t, plan, fps, rope, {0: "Left", -1: "Right"}, initial, _idle_end(t),
                        {"end0": "LeftHand handle", "end1": "RightHand handle"},
                        notes=f"jump rope with 12 cm handles, {rate:.2f} turns/s", grip_offsets=HANDLE_OFFSETS)


#: jump rope tempo (turns per second) and how far (radians of hand phase) the hop trails the hands' top
JUMP_RATE_HZ = 1.6
JUMP_HOP_LAG_RAD = np.radians(195.0)  # measured: the rope passes under the feet at hand phase ~195 deg


def ribbon_swing(t, fps, rng):
    """One hand swings a 2.5 m rope (other end free): side circles, figure eights, overhead lasso."""
    f = len(t)
    base = standing_targets(t)
    k = 1 + 0.05 * rng.uniform(-1, 1)
    idle = np.tile([-0.55, 1.30, 0.28], (f, 1))
    tt = t - (IDLE_S + 0.8)
    period = 12.0 * k
    u = np.mod(np.maximum(tt, 0), period)
    circle_ph = 2 * np.pi * 1.1 / k * tt
    side_circle = np.stack([np.full(f, -0.50), 1.45 + 0.33 * np.cos(circle_ph), 0.20 + 0.33 * np.sin(circle_ph)], 1)
    fig_ph = 2 * np.pi * 0.8 / k * tt
    figure8 = np.stack([-0.12 + 0.45 * np.sin(fig_ph), 1.40 + 0.18 * np.sin(2 * fig_ph), np.full(f, 0.42)], 1)
    lasso_ph = 2 * np.pi * 1.3 / k * tt
    lasso = np.stack([-0.20 + 0.20 * np.cos(lasso_ph), np.full(f, 1.82), 0.10 + 0.20 * np.sin(lasso_ph)], 1)
    w1 = smoothstep(u, 3.6, 4.4) * (1 - smoothstep(u, 7.6, 8.4))   # figure eight
    w2 = smoothstep(u, 7.6, 8.4) * (1 - smoothstep(u, 11.2, 11.9))  # lasso
    w0 = 1 - w1 - w2
    active = w0[:, None] * side_circle + w1[:, None] * figure8 + w2[:, None] * lasso
    right = blend(idle, active, smoothstep(t, IDLE_S, IDLE_S + 0.8))
    wrists = {"Left": base["wrist"]["Left"], "Right": right}
    plan = body_plan(t, base["root"], wrists, base["ankle"])
    rope = RopeParams(length_m=2.5, n_markers=14, bend_compliance=1.5, drag_per_s=0.25)

    def initial(pins):
        return settle_shape(rope, pins[0][0], [-1, 0, 0.3])

    return finish_scene(t, plan, fps, rope, {0: "Right"}, initial, _idle_end(t),
                        {"end0": "RightHand", "end1": "free"}, notes="ribbon swing")


def hook_pickup(t, fps, rng):
    """The rope hangs from a hook at rest; the right hand takes it off the hook and swings it."""
    f = len(t)
    base = standing_targets(t)
    t_reach0, t_reach1, t_grab = IDLE_S + 0.5, IDLE_S + 1.5, IDLE_S + 1.8
    reach = np.tile([-0.22, 1.72, 0.42], (f, 1))
    tt = t - (t_grab + 0.6)
    ph = 2 * np.pi * 1.0 * (1 + 0.04 * rng.uniform(-1, 1)) * np.maximum(tt, 0)
    swing = np.stack([np.full(f, -0.50), 1.45 + 0.32 * np.cos(ph), 0.22 + 0.32 * np.sin(ph)], 1)
    # after lifting the rope off the hook, bring the hand down to the swing circle
    lift = reach + np.array([0.0, 0.08, 0.0])
    right = blend(base["wrist"]["Right"], reach, smoothstep(t, t_reach0, t_reach1))
    right = blend(right, lift, smoothstep(t, t_grab, t_grab + 0.3))
    right = blend(right, swing, smoothstep(t, t_grab + 0.3, t_grab + 1.2))
    wrists = {"Left": base["wrist"]["Left"], "Right": right}
    plan = body_plan(t, base["root"], wrists, base["ankle"])
    rope = RopeParams(length_m=2.5, n_markers=14, bend_compliance=1.5, drag_per_s=0.25)
    grab_frame = int(np.searchsorted(t, t_grab))

    def hook_then_hand(pins):
        hand = pins[0]
        hook = hand[min(grab_frame, len(hand) - 1)].copy()  # the hook is where the hand grabs
        path = hand.copy()
        path[:grab_frame] = hook
        return {0: path}

    def initial(pins):
        return settle_shape(rope, pins[0][0], [0.2, 0, 1])

    scene = finish_scene(t, plan, fps, rope, {0: "Right"}, initial, _idle_end(t),
                         {"end0": "hook, then RightHand", "end1": "free"},
                         notes=f"hook pickup, grabbed at {t_grab:.1f} s", fixed_pins=hook_then_hand)
    return scene


def whip(t, fps, rng):
    """Overhead whip cracks: wind up over the shoulder, snap forward and down, every ~1.7 s."""
    base = standing_targets(t)
    period = 1.7 * (1 + 0.04 * rng.uniform(-1, 1))
    idle = np.array([-0.22, 0.95, 0.35])
    # one crack: (time within the cycle, body-frame wrist position)
    keys_t = np.array([0.0, 0.55, 0.80, 0.92, 1.02, 1.30, period])
    keys_p = np.array([idle, [-0.30, 1.55, 0.05], [-0.28, 1.80, -0.15], [-0.26, 1.62, 0.30],
                       [-0.22, 1.05, 0.55], [-0.22, 0.95, 0.40], idle])
    tt = t - (IDLE_S + 0.3)
    u = np.mod(np.maximum(tt, 0), period)
    cycle = hermite_keys(u, keys_t, keys_p)
    right = np.where((tt > 0)[:, None], cycle, idle)
    wrists = {"Left": base["wrist"]["Left"], "Right": right}
    lean = 0.15 * np.exp(-(((u - 1.0) / 0.25) ** 2)) * (tt > 0)
    plan = body_plan(t, base["root"], wrists, base["ankle"], lean=lean)
    rope = RopeParams(length_m=2.5, n_markers=14, bend_compliance=0.15, drag_per_s=0.3, max_substeps=48)

    def initial(pins):
        return settle_shape(rope, pins[0][0], [-0.1, 0, 1])

    return finish_scene(t, plan, fps, rope, {0: "Right"}, initial, _idle_end(t),
                        {"end0": "RightHand", "end1": "free"}, notes=f"whip, a crack every {period:.2f} s")


def floor_drag(t, fps, rng):
    """The character walks a wide circle dragging the rope behind along the floor."""
    f = len(t)
    speed = 0.8 * (1 + 0.05 * rng.uniform(-1, 1)) * smoothstep(t, IDLE_S, IDLE_S + 1.0)
    dt = np.diff(t, prepend=t[:1])
    s = np.cumsum(speed * dt)                         # distance walked (m)
    turn_radius = 2.0
    curvature = smoothstep(s, 1.0, 2.0) / turn_radius  # straight for 1 m, then a wide left circle
    yaw = np.cumsum(curvature * speed * dt)
    # heading yaw: forward is (sin yaw, cos yaw) in (x, z)
    root_xz = np.stack([np.cumsum(np.sin(yaw) * speed * dt), np.cumsum(np.cos(yaw) * speed * dt)], 1)
    step_period = 1.0
    walk_ph = phase_from_rate(t, np.where(speed > 1e-3, 1.0 / step_period, 0.0))
    root = np.stack([0 * t, HIPS_HEIGHT_M - 0.06 + 0.012 * np.cos(2 * walk_ph) * (speed / 0.8), 0 * t], 1)
    ankles = walk_feet(t, root_xz, yaw, walk_ph)
    f_swing = np.sin(walk_ph) * (speed / 0.8)
    wrists = {"Left": np.stack([np.full(f, 0.21), np.full(f, 0.86), 0.04 - 0.15 * f_swing], 1),
              "Right": np.tile([-0.30, 0.80, -0.08], (f, 1))}
    plan = body_plan(t, root, wrists, ankles, root_xz=root_xz, yaw=yaw, lean=np.full(f, 0.06))
    plan.ankle_targets = ankles  # already world
    rope = RopeParams(length_m=2.8, n_markers=14, bend_compliance=1.5, drag_per_s=0.3, friction=0.5)

    def initial(pins):
        return settle_shape(rope, pins[0][0], [-0.2, 0, -1])

    return finish_scene(t, plan, fps, rope, {0: "Right"}, initial, _idle_end(t),
                        {"end0": "RightHand", "end1": "free"}, notes="walks a 2 m radius circle dragging the rope")


def walk_feet(t, root_xz, yaw, walk_ph):
    """World ankle targets (F, 3) per side: planted during stance, a lifted arc in between.

    One gait cycle per 2 pi of `walk_ph`; the left foot is planted around phase 0, the
    right around pi; stance lasts 60% of the cycle. A foot lands under its hip at the
    middle of stance, so its steps follow the body's (possibly curved) path.
    """
    out = {}
    cycles = walk_ph / (2 * np.pi)
    for side, sx, offset in (("Left", 1.0, 0.0), ("Right", -1.0, 0.5)):
        c = cycles - offset + 0.5          # cycle number; stance centred on integers
        k = np.floor(c)
        frac = c - k                        # 0..1, stance when |frac - 0.5| < 0.3
        here, nxt, prev = (_planted(n, offset, sx, cycles, t, root_xz, yaw) for n in (k, k + 1, k - 1))
        swing_out = frac > 0.8             # leaving this stance towards the next
        swing_in = frac < 0.2              # arriving from the previous stance
        w = np.zeros(len(t))
        w[swing_out] = (frac[swing_out] - 0.8) / 0.4
        w[swing_in] = (frac[swing_in] + 0.2) / 0.4
        a = np.where(swing_in[:, None], prev, here)
        b = np.where(swing_in[:, None], here, nxt)
        ws = w * w * (3 - 2 * w)
        pos = a + (b - a) * ws[:, None]
        moving = (swing_out | swing_in) & (np.linalg.norm(b - a, axis=1) > 0.02)
        pos[:, 1] += 0.08 * np.sin(np.pi * w) * moving
        out[side] = pos
    return out


def _planted(n, offset, sx, cycles, t, root_xz, yaw):
    """(F, 3) where a foot is planted for the stance centred on gait cycle n (F,): under its hip then."""
    when = np.interp(n + offset - 0.5, cycles, t)
    i = np.clip(np.searchsorted(t, when), 0, len(t) - 1)
    local = np.stack([np.full(len(i), 0.10 * sx), np.full(len(i), ANKLE_HEIGHT_M), np.zeros(len(i))], 1)
    return body_to_world(local, root_xz[i], yaw[i])


SCENARIOS = {
    "jump_rope": jump_rope,
    "ribbon_swing": ribbon_swing,
    "hook_pickup": hook_pickup,
    "whip": whip,
    "floor_drag": floor_drag,
}

#: default take lengths (s) per scenario
DEFAULT_SECONDS = {"jump_rope": 12.0, "ribbon_swing": 14.0, "hook_pickup": 14.0, "whip": 12.0,
                   "floor_drag": 14.0}
