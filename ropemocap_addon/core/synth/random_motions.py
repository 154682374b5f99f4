"""The motion kinds of the random takes: what the body does and how it holds the rope.

Each kind has a `draw` (its own parameters from a random generator, cheap: no
simulation) and a `build` (a :class:`~.scenarios.Scene` from the frame times and
a drawn :class:`~.random_take.TakePlan`), made of the scenarios' building blocks
(`standing_targets`, `body_plan`, `finish_scene`, `walk_feet`). Body-frame
coordinates as in :mod:`.motion`: x left, y up, z forward, origin on the floor
under the Hips; the plan's placement then puts the body anywhere in the room,
facing any way. Nothing moves before `plan.idle_s` (the idle stretch); the
motion blends in over `RAMP_S`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .motion import blend, body_to_world, hermite_keys, phase_from_rate, smoothstep
from .rope import settle_shape
from .scenarios import (
    HANDLE_OFFSETS,
    JUMP_HOP_LAG_RAD,
    body_plan,
    finish_scene,
    standing_targets,
    walk_feet,
)
from .skeleton import HIPS_HEIGHT_M

#: seconds over which the motion blends in after the idle stretch
RAMP_S = 0.5
#: a jump rope must pass over the head and under the feet: shorter ropes are turned in front instead
JUMP_MIN_LENGTH_M = 2.4
#: the rates (Hz) a drawn speed may ask of each kind: what a person does with a rope
SWING_RATE_HZ = (0.3, 2.2)
JUMP_RATE_HZ = (0.8, 2.6)
TURN_RATE_HZ = (0.4, 2.5)
WAVE_RATE_HZ = (0.7, 3.5)
#: x sign of each side in the body frame (x points left)
SIDE_X = {"Left": 1.0, "Right": -1.0}


@dataclass(frozen=True)
class Motion:
    """A motion kind: how many hands hold the rope, the shortest rope it suits, its draw and build."""

    hand_counts: tuple
    min_length_m: float
    draw: object
    build: object


# --- helpers ------------------------------------------------------------------------------------

def _placement(t, plan):
    """(root_xz (F, 2), yaw (F,)) of a body standing where the plan put it."""
    x, z, yaw = plan.placement
    f = len(t)
    return np.tile([x, z], (f, 1)), np.full(f, yaw)


def _turned(direction, yaw) -> np.ndarray:
    """A body-frame direction (3,) as a world direction, for a body turned by `yaw`."""
    return body_to_world(np.asarray([direction], dtype=np.float64), np.zeros((1, 2)), np.array([yaw]))[0]


def _ends_by_side(hands) -> dict:
    """Pinned rope ends: the first hand holds end 0, a second hand end -1."""
    return {0: hands[0]} if len(hands) == 1 else {0: hands[0], -1: hands[1]}


def _holders(hands, what="Hand") -> dict:
    if len(hands) == 1:
        return {"end0": hands[0] + what, "end1": "free"}
    return {"end0": hands[0] + what, "end1": hands[1] + what}


def _go(t, plan):
    """(F,) 0 in the idle stretch, then blending to 1 over RAMP_S."""
    return smoothstep(t, plan.idle_s, plan.idle_s + RAMP_S)


def _rope_initial(plan, direction):
    """initial(pins) for finish_scene: the rope from its held end(s) to the floor, lying along a body-frame
    direction (a U between two hands)."""
    world = _turned(direction, plan.placement[2])

    def initial(pins):
        end = pins[-1][0] if -1 in pins else None
        return settle_shape(plan.rope, pins[0][0], world, end=end)

    return initial


def _finish(t, fps, plan, wrists, root=None, ankles=None, ankles_world=None, lean=None, root_xz=None, yaw=None,
            direction=(0, 0, 1), notes="", grip_offsets=None, holder_suffix="Hand"):
    """finish_scene for a body standing at the plan's placement (or walking on `root_xz`, `yaw`).

    wrists, root, ankles: body-frame targets (F, 3) (standing defaults); ankles_world: world ankle targets
    (F, 3) per side instead (a walk's planted feet).
    """
    base = standing_targets(t)
    place_xz, place_yaw = _placement(t, plan)
    body = body_plan(t, base["root"] if root is None else root, wrists, base["ankle"] if ankles is None else ankles,
                     root_xz=place_xz if root_xz is None else root_xz, yaw=place_yaw if yaw is None else yaw,
                     lean=lean)
    if ankles_world is not None:
        body.ankle_targets = ankles_world
    idle_end = int(np.searchsorted(t, plan.idle_s, side="right") - 1)
    return finish_scene(t, body, fps, plan.rope, _ends_by_side(plan.hands), _rope_initial(plan, direction),
                        idle_end, _holders(plan.hands, holder_suffix), notes=notes, grip_offsets=grip_offsets)


def _other_hand_hanging(t, hands) -> dict:
    """The standing pose's wrist of every hand not holding the rope."""
    base = standing_targets(t)
    return {s: base["wrist"][s] for s in ("Left", "Right") if s not in hands}


# --- one hand swings, the other end free ------------------------------------------------------------

def _rate_for_speed(speed_m_s, radius_m, lo_hz, hi_hz) -> float:
    """Turns per second that move a point `radius_m` from the axis at `speed_m_s`, within [lo_hz, hi_hz]."""
    return float(np.clip(speed_m_s / (2 * np.pi * radius_m), lo_hz, hi_hz))


def draw_swing(rng, length_m):
    radius = float(rng.uniform(0.15, 0.4))
    # the tempo follows a drawn typical marker speed: the rope swings out to about a third of its length
    speed = float(rng.uniform(0.5, 6.0))
    return {"pattern": str(rng.choice(["side", "front", "figure8", "lasso"])), "speed_m_s": speed,
            "rate_hz": _rate_for_speed(speed, radius + 0.35 * min(length_m, 2.5), *SWING_RATE_HZ),
            "radius_m": radius, "height_m": float(rng.uniform(1.25, 1.6)),
            "idle_height_m": float(rng.uniform(0.9, 1.4)), "drift": float(rng.uniform(0.0, 0.25))}


def build_swing(t, fps, plan):
    m, side = plan.motion, plan.hands[0]
    sx, f = SIDE_X[side], len(t)
    tt = np.maximum(t - plan.idle_s, 0)
    # the tempo drifts a little (a person is no metronome)
    ph = phase_from_rate(t, m["rate_hz"] * (1 + m["drift"] * np.sin(2 * np.pi * tt / 3.0)) * _go(t, plan))
    r, h = m["radius_m"], m["height_m"]
    c, s, ones = np.cos(ph), np.sin(ph), np.ones(f)
    active = {
        "side": np.stack([0.5 * sx * ones, h + r * c, 0.2 + r * s], 1),
        "front": np.stack([0.25 * sx + r * s * sx, h + r * c, 0.45 * ones], 1),
        "figure8": np.stack([0.12 * sx + 1.4 * r * s, h + 0.55 * r * np.sin(2 * ph), 0.42 * ones], 1),
        "lasso": np.stack([0.2 * sx + r * c, (h + 0.3) * ones, 0.1 + r * s], 1),
    }[m["pattern"]]
    idle = np.tile([0.5 * sx, m["idle_height_m"], 0.28], (f, 1))
    wrists = {side: blend(idle, active, _go(t, plan)), **_other_hand_hanging(t, plan.hands)}
    return _finish(t, fps, plan, wrists, direction=(sx, 0, 0.3),
                   notes=f"{side.lower()} hand swings, {m['pattern']} at {m['rate_hz']:.2f} Hz")


# --- whip cracks --------------------------------------------------------------------------------------

#: one crack of scenarios.whip (right hand): key times within a cycle (s) and body-frame wrist positions
WHIP_KEY_TIMES = np.array([0.0, 0.55, 0.80, 0.92, 1.02, 1.30])
WHIP_KEYS = np.array([[-0.22, 0.95, 0.35], [-0.30, 1.55, 0.05], [-0.28, 1.80, -0.15], [-0.26, 1.62, 0.30],
                      [-0.22, 1.05, 0.55], [-0.22, 0.95, 0.40]])


def draw_whip(rng, length_m):
    snap = float(rng.uniform(0.7, 1.3))  # the crack's duration, relative to scenarios.whip's
    return {"snap": snap, "period_s": float(WHIP_KEY_TIMES[-1] * snap + rng.uniform(0.2, 1.0)),
            "amplitude": float(rng.uniform(0.7, 1.15))}


def build_whip(t, fps, plan):
    m, side = plan.motion, plan.hands[0]
    sx = SIDE_X[side]
    keys = WHIP_KEYS * np.array([-sx, 1.0, 1.0])  # mirrored for the left hand
    idle = keys[0]
    keys = idle + m["amplitude"] * (keys - idle)
    key_t = np.append(WHIP_KEY_TIMES * m["snap"], m["period_s"])
    keys = np.vstack([keys, idle])
    tt = t - (plan.idle_s + 0.1)
    u = np.mod(np.maximum(tt, 0), m["period_s"])
    hand = np.where((tt > 0)[:, None], hermite_keys(u, key_t, keys), idle)
    crack_t = key_t[4]  # the hand lowest and furthest forward: the body leans into it
    lean = 0.15 * np.exp(-(((u - crack_t) / 0.25) ** 2)) * (tt > 0)
    wrists = {side: hand, **_other_hand_hanging(t, plan.hands)}
    return _finish(t, fps, plan, wrists, lean=lean, direction=(-0.1 * sx, 0, 1),
                   notes=f"{side.lower()} hand whips, a crack every {m['period_s']:.2f} s")


# --- walking, dragging the rope -----------------------------------------------------------------------

def draw_drag(rng, length_m):
    return {"speed_m_s": float(rng.uniform(0.4, 1.4)), "straight_m": float(rng.uniform(0.0, 1.5)),
            "turn_radius_m": float(rng.uniform(1.5, 4.0) * rng.choice([-1.0, 1.0]))}


def build_drag(t, fps, plan):
    m, side = plan.motion, plan.hands[0]
    sx, f = SIDE_X[side], len(t)
    speed = m["speed_m_s"] * smoothstep(t, plan.idle_s, plan.idle_s + 1.0)
    dt = np.diff(t, prepend=t[:1])
    walked = np.cumsum(speed * dt)
    curvature = smoothstep(walked, m["straight_m"], m["straight_m"] + 1.0) / m["turn_radius_m"]
    x0, z0, yaw0 = plan.placement
    yaw = yaw0 + np.cumsum(curvature * speed * dt)
    # heading yaw: forward is (sin yaw, cos yaw) in (x, z)
    root_xz = np.stack([x0 + np.cumsum(np.sin(yaw) * speed * dt), z0 + np.cumsum(np.cos(yaw) * speed * dt)], 1)
    cycles_per_m = 1.0 / 0.8  # one gait cycle (two steps) per 0.8 m, as scenarios.floor_drag
    walk_ph = phase_from_rate(t, speed * cycles_per_m)
    pace = speed / 0.8
    root = np.stack([0 * t, HIPS_HEIGHT_M - 0.06 + 0.012 * np.cos(2 * walk_ph) * pace, 0 * t], 1)
    other = "Left" if side == "Right" else "Right"
    swing = np.sin(walk_ph) * pace
    wrists = {side: np.tile([0.30 * sx, 0.80, -0.08], (f, 1)),
              other: np.stack([np.full(f, -0.21 * sx), np.full(f, 0.86), 0.04 - 0.15 * swing], 1)}
    return _finish(t, fps, plan, wrists, root=root, ankles_world=walk_feet(t, root_xz, yaw, walk_ph),
                   lean=np.full(f, 0.06), root_xz=root_xz, yaw=yaw, direction=(0.2 * sx, 0, -1),
                   notes=f"walks at {m['speed_m_s']:.2f} m/s dragging the rope in the {side.lower()} hand")


# --- lifted from the floor ------------------------------------------------------------------------------

def draw_lift(rng, length_m):
    return {"low_m": float(rng.uniform(0.45, 0.7)), "high_m": float(rng.uniform(1.4, 1.95)),
            # hands never farther apart than the rope reaches (as draw_still); clamped, not redrawn, so
            # the draw consumes the same numbers and the other takes stay as they were
            "lift_s": float(rng.uniform(0.6, 1.5)), "apart_m": float(min(rng.uniform(0.25, 0.7), 0.8 * length_m)),
            "shake_m": float(rng.uniform(0.0, 0.08)), "shake_hz": float(rng.uniform(1.0, 3.0))}


def build_lift(t, fps, plan):
    m, f = plan.motion, len(t)
    up = smoothstep(t, plan.idle_s, plan.idle_s + m["lift_s"])
    tt = np.maximum(t - plan.idle_s - m["lift_s"], 0)
    shake = m["shake_m"] * np.sin(2 * np.pi * m["shake_hz"] * tt) * smoothstep(tt, 0.0, 0.3)
    height = m["low_m"] + (m["high_m"] - m["low_m"]) * up + shake
    # stooped to hold the rope low, upright once it is up
    lean = 0.35 * (1 - up)
    root = np.stack([0 * t, HIPS_HEIGHT_M - 0.01 - 0.08 * (1 - up), 0 * t], 1)
    if len(plan.hands) == 1:
        side = plan.hands[0]
        wrists = {side: np.stack([np.full(f, 0.3 * SIDE_X[side]), height, np.full(f, 0.35)], 1),
                  **_other_hand_hanging(t, plan.hands)}
    else:
        wrists = {s: np.stack([np.full(f, 0.5 * m["apart_m"] * SIDE_X[s]), height, np.full(f, 0.35)], 1)
                  for s in plan.hands}
    return _finish(t, fps, plan, wrists, root=root, lean=lean, direction=(0, 0, 1),
                   notes=f"lifts the rope off the floor with {len(plan.hands)} hand(s) to {m['high_m']:.2f} m")


# --- held still ---------------------------------------------------------------------------------------------

def draw_still(rng, length_m):
    return {"height_m": float(rng.uniform(0.9, 1.5)), "apart_m": float(rng.uniform(0.2, min(0.9, 0.8 * length_m))),
            "sway_m": float(rng.uniform(0.0, 0.03)), "sway_hz": float(rng.uniform(0.1, 0.5))}


def build_still(t, fps, plan):
    m, f = plan.motion, len(t)
    sway = m["sway_m"] * np.sin(2 * np.pi * m["sway_hz"] * np.maximum(t - plan.idle_s, 0))
    if len(plan.hands) == 1:
        side = plan.hands[0]
        hand = np.stack([np.full(f, 0.35 * SIDE_X[side]), np.full(f, m["height_m"]), 0.3 + sway], 1)
        wrists = {side: hand, **_other_hand_hanging(t, plan.hands)}
        direction = (SIDE_X[side], 0, 0.5)
    else:
        wrists = {s: np.stack([np.full(f, 0.5 * m["apart_m"] * SIDE_X[s]), m["height_m"] + sway, np.full(f, 0.3)], 1)
                  for s in plan.hands}
        direction = (0, 0, 1)
    return _finish(t, fps, plan, wrists, direction=direction,
                   notes=f"holds the rope still in {len(plan.hands)} hand(s), sways {100 * m['sway_m']:.1f} cm")


# --- jump rope (two hands, around the body) ---------------------------------------------------------------

def draw_jump(rng, length_m):
    speed = float(rng.uniform(2.0, 6.5))
    loop_radius = max(0.3, (length_m - 0.84) / np.pi)  # the rope's loop around the body, hands 0.84 m apart
    return {"speed_m_s": speed, "rate_hz": _rate_for_speed(speed, loop_radius, *JUMP_RATE_HZ),
            "radius_m": float(rng.uniform(0.10, 0.2)), "first_radius_m": float(rng.uniform(0.15, 0.35))}


def build_jump(t, fps, plan):
    """scenarios.jump_rope with drawn tempo, circle sizes and rope: a big first swing, then wrist circles."""
    m, f = plan.motion, len(t)
    start = plan.idle_s + 0.3
    on = smoothstep(t, plan.idle_s, start)
    phase = np.pi + phase_from_rate(t, m["rate_hz"] * on)
    radius = m["radius_m"] + m["first_radius_m"] * (1 - smoothstep(t, start + 0.5, start + 2.0))
    wrists = {}
    for side, lead, wider in (("Left", 0.0, 1.0), ("Right", 0.25, 1.15)):  # asymmetric, as scenarios.jump_rope
        sx = SIDE_X[side]
        centre = np.tile([0.42 * sx, 1.00, 0.20], (f, 1))
        ph = phase + lead * on
        circle = centre + np.stack([0 * t, np.cos(ph), np.sin(ph)], 1) * (radius * wider)[:, None]
        wrists[side] = blend(np.tile([0.40 * sx, 0.70, -0.08], (f, 1)), circle, on)
    hop_on = smoothstep(t, start + 1.0, start + 1.5)
    hop_phase = phase - JUMP_HOP_LAG_RAD
    hop = 0.07 * np.clip(np.cos(hop_phase), 0, None) ** 2 * hop_on
    root = standing_targets(t)["root"].copy()
    root[:, 1] += hop - 0.025 * np.clip(-np.cos(hop_phase), 0, None) * hop_on
    ankles = {s: a + np.stack([0 * t, hop, 0 * t], 1) for s, a in standing_targets(t)["ankle"].items()}
    return _finish(t, fps, plan, wrists, root=root, ankles=ankles, lean=np.full(f, 0.05), direction=(0, 0, -1),
                   notes=f"jump rope with handles, {m['rate_hz']:.2f} turns/s", grip_offsets=HANDLE_OFFSETS,
                   holder_suffix="Hand handle")


# --- turned in front with two hands ------------------------------------------------------------------------

def draw_turn(rng, length_m):
    radius, apart = float(rng.uniform(0.08, 0.25)), float(rng.uniform(0.2, min(0.8, 0.7 * length_m)))
    speed = float(rng.uniform(0.5, 6.0))
    loop_radius = radius + max(0.05, (min(length_m, 2.5) - apart) / (2 * np.pi))
    return {"speed_m_s": speed, "rate_hz": _rate_for_speed(speed, loop_radius, *TURN_RATE_HZ), "radius_m": radius,
            "height_m": float(rng.uniform(1.0, 1.4)), "apart_m": apart}


def build_turn(t, fps, plan):
    m, f = plan.motion, len(t)
    ph = phase_from_rate(t, m["rate_hz"] * _go(t, plan))
    wrists = {}
    for side in plan.hands:
        centre = np.tile([0.5 * m["apart_m"] * SIDE_X[side], m["height_m"], 0.4], (f, 1))
        circle = centre + m["radius_m"] * np.stack([0 * t, np.cos(ph) - 1, np.sin(ph)], 1)
        wrists[side] = blend(centre, circle, _go(t, plan))
    return _finish(t, fps, plan, wrists, direction=(0, 0, 1),
                   notes=f"turns the rope in front with both hands, {m['rate_hz']:.2f} turns/s")


# --- waves along a rope held in two hands ---------------------------------------------------------------------

def draw_wave(rng, length_m):
    amplitude, speed = float(rng.uniform(0.08, 0.3)), float(rng.uniform(0.5, 5.0))
    return {"speed_m_s": speed, "rate_hz": _rate_for_speed(speed, amplitude, *WAVE_RATE_HZ),
            "amplitude_m": amplitude, "height_m": float(rng.uniform(0.7, 1.0)),
            "apart_m": float(rng.uniform(0.15, min(0.5, 0.6 * length_m))), "alternate": bool(rng.random() < 0.5)}


def build_wave(t, fps, plan):
    m, f = plan.motion, len(t)
    ph = phase_from_rate(t, m["rate_hz"] * _go(t, plan))
    wrists = {}
    for k, side in enumerate(plan.hands):
        lag = np.pi * k if m["alternate"] else 0.0
        y = m["height_m"] + m["amplitude_m"] * np.sin(ph + lag) * _go(t, plan)
        wrists[side] = np.stack([np.full(f, 0.5 * m["apart_m"] * SIDE_X[side]), y, np.full(f, 0.35)], 1)
    return _finish(t, fps, plan, wrists, lean=np.full(f, 0.1), direction=(0, 0, 1),
                   notes=f"shakes waves into the rope, {m['rate_hz']:.2f} Hz, "
                         f"{'alternating' if m['alternate'] else 'both'} hands")


#: every motion kind of the random takes
MOTIONS = {
    "swing": Motion(hand_counts=(1,), min_length_m=0.0, draw=draw_swing, build=build_swing),
    "whip": Motion(hand_counts=(1,), min_length_m=0.0, draw=draw_whip, build=build_whip),
    "drag": Motion(hand_counts=(1,), min_length_m=0.0, draw=draw_drag, build=build_drag),
    "lift": Motion(hand_counts=(1, 2), min_length_m=0.0, draw=draw_lift, build=build_lift),
    "still": Motion(hand_counts=(1, 2), min_length_m=0.0, draw=draw_still, build=build_still),
    "jump": Motion(hand_counts=(2,), min_length_m=JUMP_MIN_LENGTH_M, draw=draw_jump, build=build_jump),
    "turn": Motion(hand_counts=(2,), min_length_m=0.0, draw=draw_turn, build=build_turn),
    "wave": Motion(hand_counts=(2,), min_length_m=0.0, draw=draw_wave, build=build_wave),
}
