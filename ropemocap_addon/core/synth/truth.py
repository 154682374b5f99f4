"""Ground truth of a synthetic session, saved beside it as ``.truth.npz``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .skeleton import SkeletonMotion

KIND_NAMES = {0: "rope", 1: "character", 2: "ghost"}


@dataclass
class Truth:
    """Everything a benchmark needs to score a tracker on a synthetic session.

    F frames, R rope markers, K body markers, N written points, M fragments.
    Positions are in the session's units and axes (Motive: Y up).
    Per-point arrays follow the Session's point order (frame by frame; within a
    frame by fragment number, which is also the wide CSV's column order). To
    match points of a session read back from a file, use (frame, fragment name):
    a fragment is one unbroken run of one source, so `fragment_kind` /
    `fragment_marker` identify it.
    """

    scenario: str
    seed: int
    fps: float
    units: str
    up_axis: str
    #: (F,) int64 file frame numbers
    frame_numbers: np.ndarray
    #: (F, R, 3) float64 true rope marker positions, also when hidden, rope order
    #: (index 0 = the end that is higher at the idle frame)
    rope: np.ndarray
    #: (N,) int8 per written point: 0 rope, 1 character, 2 ghost (a merge with a rope marker is rope)
    point_kind: np.ndarray
    #: (N,) int32 rope marker j or body marker k; -1 for a ghost
    point_marker: np.ndarray
    #: (N,) bool: the point is the midpoint of two merged markers
    point_merged: np.ndarray
    #: (F, K, 3) float64 true body markers (NaN where a real marker is missing)
    character: np.ndarray
    character_names: list
    #: the init frame: a file frame number where every rope marker is written alone; inside the idle
    #: stretch for the scenarios (a random take may put it where the rope already moves)
    idle_frame: int
    #: fragment names of the rope points at the idle frame, in rope order
    rope_names_at_idle: list
    #: (R - 1,) float64 arc length between consecutive rope markers (m)
    rest_spacing_m: np.ndarray
    rope_length_m: float
    #: fragment names ("Unlabeled 1000", ...) and per fragment its kind and marker (as per point)
    fragment_names: list = field(default_factory=list)
    fragment_kind: np.ndarray | None = None
    fragment_marker: np.ndarray | None = None
    #: last frame index (0-based) of the idle stretch
    idle_end_index: int = 0
    #: the corruption parameters used
    corruption: dict = field(default_factory=dict)
    #: scenario facts: holders of the rope ends, notes, source file of the hybrid
    metadata: dict = field(default_factory=dict)
    #: the character's skeleton (metres, Y up) for a BVH; None for the hybrid
    skeleton: SkeletonMotion | None = None
    #: (F, R) bool: a written point is rope marker j at frame f (alone, or the merge point given to it);
    #: the random takes record it, None elsewhere (derive it from the points with `rope_seen_table`)
    rope_seen: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.frame_numbers)

    @property
    def idle_index(self) -> int:
        return int(np.searchsorted(self.frame_numbers, self.idle_frame))

    def save(self, path) -> None:
        """Write a compressed .npz (arrays as arrays, the rest as one JSON string)."""
        facts = {
            "scenario": self.scenario, "seed": int(self.seed), "fps": float(self.fps), "units": self.units,
            "up_axis": self.up_axis, "character_names": list(self.character_names),
            "idle_frame": int(self.idle_frame), "rope_names_at_idle": list(self.rope_names_at_idle),
            "rope_length_m": float(self.rope_length_m), "fragment_names": list(self.fragment_names),
            "idle_end_index": int(self.idle_end_index), "corruption": self.corruption, "metadata": self.metadata,
        }
        arrays = {
            "frame_numbers": self.frame_numbers, "rope": self.rope, "point_kind": self.point_kind,
            "point_marker": self.point_marker, "point_merged": self.point_merged, "character": self.character,
            "rest_spacing_m": self.rest_spacing_m,
            "fragment_kind": np.asarray(self.fragment_kind if self.fragment_kind is not None else [], np.int8),
            "fragment_marker": np.asarray(self.fragment_marker if self.fragment_marker is not None else [],
                                          np.int32),
        }
        if self.rope_seen is not None:
            arrays["rope_seen"] = self.rope_seen
        if self.skeleton is not None:
            sk = self.skeleton
            facts["skeleton"] = {"joint_names": list(sk.joint_names), "fps": float(sk.fps),
                                 "end_sites": {k: np.asarray(v).tolist() for k, v in sk.end_sites.items()}}
            arrays.update(skeleton_parents=sk.parents, skeleton_offsets=sk.offsets,
                          skeleton_root_position=sk.root_position,
                          skeleton_local_rotations=sk.local_rotations.astype(np.float32))
        np.savez_compressed(path, facts=np.array(json.dumps(facts)), **arrays)

    @classmethod
    def load(cls, path) -> Truth:
        with np.load(path, allow_pickle=False) as z:
            facts = json.loads(str(z["facts"]))
            skeleton = None
            if "skeleton" in facts:
                sk = facts.pop("skeleton")
                skeleton = SkeletonMotion(
                    joint_names=sk["joint_names"], parents=z["skeleton_parents"], offsets=z["skeleton_offsets"],
                    root_position=z["skeleton_root_position"],
                    local_rotations=z["skeleton_local_rotations"].astype(np.float64), fps=sk["fps"],
                    end_sites={k: np.array(v) for k, v in sk["end_sites"].items()})
            return cls(
                frame_numbers=z["frame_numbers"], rope=z["rope"], point_kind=z["point_kind"],
                point_marker=z["point_marker"], point_merged=z["point_merged"], character=z["character"],
                rest_spacing_m=z["rest_spacing_m"], fragment_kind=z["fragment_kind"],
                fragment_marker=z["fragment_marker"], skeleton=skeleton,
                rope_seen=z["rope_seen"] if "rope_seen" in z.files else None, **facts)


def rope_seen_table(point_frame: np.ndarray, point_kind: np.ndarray, point_marker: np.ndarray, n_frames: int,
                    n_rope: int) -> np.ndarray:
    """(F, R) bool: some written point is rope marker j at frame f.

    point_frame: (N,) frame index of each written point; point_kind, point_marker: (N,) as in Truth.
    """
    seen = np.zeros((n_frames, n_rope), dtype=bool)
    rope = (point_kind == 0) & (point_marker >= 0)
    seen[point_frame[rope], point_marker[rope]] = True
    return seen
