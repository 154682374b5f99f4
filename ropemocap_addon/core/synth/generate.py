"""`generate(scenario, ...)`: simulate, corrupt, and package a session with its truth."""

from __future__ import annotations

import zlib

import numpy as np

from .. import units as unit_conv
from ..errors import CommandError
from ..session import UNIT_TO_METRES, Session
from .corruption import ROPE, Corruption, corrupt
from .rope import simulate
from .scenarios import DEFAULT_SECONDS, SCENARIOS, Scene
from .truth import Truth

#: every scenario generate() knows, in the order the CLI lists them
SCENARIO_NAMES = list(SCENARIOS) + ["vicon_hybrid"]


def simulate_scene(scenario: str, seed: int = 0, fps: float = 120.0, seconds: float | None = None):
    """The uncorrupted take: (Scene, RopeRun), metres, Y up. Rope order as simulated."""
    if scenario == "vicon_hybrid":
        from .hybrid import vicon_hybrid_scene

        scene, fps = vicon_hybrid_scene(seconds=seconds)
    else:
        if scenario not in SCENARIOS:
            raise CommandError(f"unknown scenario {scenario!r}; choose one of: {', '.join(SCENARIO_NAMES)}")
        if not (fps > 0 and np.isfinite(fps)):
            raise CommandError(f"frame rate must be positive, got {fps!r}")
        seconds = DEFAULT_SECONDS[scenario] if seconds is None else float(seconds)
        if seconds < 1.5:
            raise CommandError(f"a take needs at least 1.5 s (1 s of it is the idle stretch), got {seconds} s")
        t = np.arange(int(round(seconds * fps))) / fps
        rng = np.random.default_rng([seed, 99])
        scene = SCENARIOS[scenario](t, fps, rng)
    run = simulate(scene.rope, fps, scene.pins, scene.initial, colliders=scene.colliders)
    return scene, run, fps


def generate(scenario: str, seed: int = 0, fps: float = 120.0, seconds: float | None = None, units: str = "mm",
             corruption: Corruption | dict | None = None):
    """Make a synthetic un-indexed capture and its ground truth.

    Returns (Session, Truth). The session is in Motive's axes (Y up, right-handed)
    and `units` ("m", "cm", "mm"); every point is an "Unlabeled NNNN" fragment.
    `corruption`: a Corruption, a dict of its fields, or None for the defaults
    (use ``Corruption.none()`` for a perfect capture). The hybrid scenario
    ("vicon_hybrid") runs at the file's 100 Hz whatever `fps` says.
    """
    if units not in UNIT_TO_METRES:
        raise CommandError(f"unknown units {units!r}; use one of {', '.join(UNIT_TO_METRES)}")
    if corruption is None:
        corruption = Corruption()
    elif isinstance(corruption, dict):
        corruption = Corruption(**corruption)
    scene, run, fps = simulate_scene(scenario, seed=seed, fps=fps, seconds=seconds)
    return package(scenario, scene, run, fps, seed, units, corruption)


def package(scenario: str, scene: Scene, run, fps: float, seed: int, units: str, corruption: Corruption):
    """Corrupt a simulated take and build its Session and Truth."""
    rope_true = run.markers
    idle_index = scene.idle_end // 2 if scene.init_index is None else int(scene.init_index)
    reversed_rope = bool(rope_true[idle_index, 0, 1] < rope_true[idle_index, -1, 1])
    if reversed_rope:  # rope order: index 0 is the end that is higher at the idle frame
        rope_true = rope_true[:, ::-1]
    n_rope = rope_true.shape[1]
    true_pos = np.concatenate([rope_true, scene.character], axis=1)
    hidden = None
    if scene.hidden_rope is not None:
        hidden = np.zeros(true_pos.shape[:2], dtype=bool)  # (F, M): rope markers first, in rope order
        hidden[:, :n_rope] = scene.hidden_rope[:, ::-1] if reversed_rope else scene.hidden_rope
    cap = corrupt(true_pos, n_rope, scene.occluder_centres, scene.occluder_radii, fps, corruption, seed,
                  protect_frames=[idle_index], salt=zlib.crc32(scenario.encode()), hidden=hidden)

    numbers = np.unique(cap.fragment_number)
    names = [f"Unlabeled {n}" for n in numbers.tolist()]
    frag_ids = np.searchsorted(numbers, cap.fragment_number).astype(np.int32)
    frame_numbers = np.arange(len(cap.offsets) - 1, dtype=np.int64)
    session = Session(points=unit_conv.from_metres(cap.points, units), offsets=cap.offsets,
                      frame_numbers=frame_numbers, fps=float(fps), units=units, up_axis="Y",
                      fragment_ids=frag_ids, fragment_names=names, source=f"synth:{scenario}",
                      format="synthetic", metadata={"take_name": f"synth_{scenario}_seed{seed}",
                                                    "generator": "ropemocap synth"})

    frag_kind = np.zeros(len(numbers), np.int8)
    frag_marker = np.zeros(len(numbers), np.int32)
    frag_kind[frag_ids] = cap.kind  # a fragment has one source; a merge run keeps its last marker
    frag_marker[frag_ids] = cap.marker

    a, b = session.offsets[idle_index], session.offsets[idle_index + 1]
    idle_kind, idle_marker, idle_ids = cap.kind[a:b], cap.marker[a:b], frag_ids[a:b]
    rope_at_idle = {int(m): names[i] for k, m, i in zip(idle_kind, idle_marker, idle_ids, strict=True) if k == ROPE}
    if sorted(rope_at_idle) != list(range(n_rope)):
        raise RuntimeError("internal error: the idle frame must show every rope marker once")

    spacing = scene.rope.marker_spacings_m
    if reversed_rope:
        spacing = spacing[::-1].copy()
    metadata = {"holders": scene.holders, "notes": scene.notes, "rope_reversed": reversed_rope,
                "rope_markers": n_rope, "rope_particles": scene.rope.n_particles,
                "idle_seconds": (scene.idle_end + 1) / fps, "axes": "Motive: right-handed, Y up, floor y = 0",
                "bvh_units": "m"}
    metadata.update(scene.extra)
    truth = Truth(
        scenario=scenario, seed=int(seed), fps=float(fps), units=units, up_axis="Y", frame_numbers=frame_numbers,
        rope=unit_conv.from_metres(rope_true, units), point_kind=cap.kind, point_marker=cap.marker,
        point_merged=cap.merged, character=unit_conv.from_metres(scene.character, units),
        character_names=list(scene.character_names), idle_frame=int(frame_numbers[idle_index]),
        rope_names_at_idle=[rope_at_idle[j] for j in range(n_rope)], rest_spacing_m=spacing,
        rope_length_m=float(scene.rope.length_m), fragment_names=names, fragment_kind=frag_kind,
        fragment_marker=frag_marker, idle_end_index=int(scene.idle_end), corruption=corruption.as_dict(),
        metadata=metadata, skeleton=scene.skeleton)
    return session, truth
