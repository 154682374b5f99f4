"""Bring a solved skeleton back beside the rope and the character markers.

Import goes through Blender's own importers (``bpy.ops.import_anim.bvh``,
``bpy.ops.import_scene.fbx``), never a parser of ours. Alignment then puts
the skeleton on the capture's clock and in its space:

* Frame rate: the scene keeps the **capture's** rate (the markers and the
  rope are keyed one key per capture frame); the skeleton's action is
  **resampled in time**: every key time (and Bezier handle) is scaled by
  capture fps / skeleton fps. A 60 fps BVH in a 120 fps capture gets a key
  every 2 frames; nothing is re-interpolated, so no motion is lost.
  (The BVH importer is called with ``use_fps_scale=False``; the FBX importer
  sets the scene rate to the file's, which we read and then put back.)
* Start-frame offset: found automatically by matching the paths of the
  skeleton's wrist/hand/foot joints to the nearest character trajectories
  over the whole take (:func:`ropemocap_addon.core.align.find_offset`), or
  given by hand.
* Axes and unit scale: the importers' own axis options (BVH/FBX are Y up by
  convention) and ``global_scale``. A BVH states no unit, and a solver's
  export unit need not be the capture's (the sample sessions: mm capture,
  BVH in metres), so by default it is imported once at scale 1 and its
  unit (m, cm, mm or inch) is the one that makes the skeleton the same size
  as the character markers (:func:`ropemocap_addon.core.align.guess_unit_scale`);
  then it is imported again at that scale (Blender's importer drops bones
  shorter than a millimetre, so scaling the object afterwards is not the
  same). An FBX is in the unit it states.
* Residual: the mean distance between each end joint and its matched marker
  (a skin marker sits a few cm from the joint centre, so this is a few cm
  even when aligned) and how much that distance varies over the take (near 0
  when aligned), stored on the armature (``ropemocap_residual_m``,
  ``ropemocap_spread_m``) for the panel.
* Rope ends: an end that stays within a radius of a hand bone for most of
  the take follows that bone while it is held (Copy Location onto an empty
  parented to the bone, influence keyed on the held frames). The radius
  comes from the rope by default (:func:`ropemocap_addon.core.align.hold_radius`:
  a hand's reach plus the end segment's length), so a rope held by a handle,
  or marked some way from its end, is found too.

Coordinates here are Blender world metres, Z up. "Capture index" k is the
k-th frame on the take's contiguous frame grid (file frame number minus the
first); the scene frame of capture index 0 is `first_frame` (the session
importer's start frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import align
from ..core.session import UNIT_TO_METRES
from . import anim_keys, tags

SKELETON_EXTENSIONS = (".bvh", ".fbx")

#: Custom properties written on the armature object (read by the panel and the batch).
PROP_OFFSET = "ropemocap_offset"  # capture index of skeleton frame 0 (float)
PROP_RESIDUAL = "ropemocap_residual_m"  # metres
PROP_SPREAD = "ropemocap_spread_m"  # metres
PROP_RATE = "ropemocap_skeleton_fps"
PROP_MATCHES = "ropemocap_matches"  # "bone -> marker; ..." for the panel
PROP_HOLDS = "ropemocap_hold_offer"  # rope ends near a hand, not attached yet ("" when none)
PROP_FRAME0 = "ropemocap_frame0"  # import frame of the file's frame 0 (before alignment)


class SkeletonError(Exception):
    """A skeleton file could not be imported or aligned; the message says what to do."""


@dataclass
class SkeletonAlignment:
    """What :func:`align_skeleton` did, for reports and the batch summary."""

    armature: object  #: the armature object
    skeleton_fps: float
    capture_fps: float
    #: capture index (0-based, may be fractional with a rate change) where the skeleton file's
    #: frame 0 sits (BVH: its first frame; FBX: time 0, which a solver keeping the capture's
    #: timeline puts on the capture's frame 0)
    offset: float
    automatic: bool  #: True when the offset was searched, False for a manual override
    residual_m: float  #: mean joint-to-marker distance, metres
    #: mean over joints of the standard deviation of that distance over time, metres: a marker
    #: sits on the skin a few cm from the joint centre, so the residual is that far even when
    #: aligned, but the distance then stays constant (spread near 0)
    spread_m: float = 0.0
    joints: list[str] = field(default_factory=list)  #: end joints used
    matched_markers: list[str] = field(default_factory=list)  #: marker matched to each joint
    margin: float = float("inf")  #: how much worse the best competing offset is (near 1: ambiguous)
    #: how the length unit was chosen, for the report, e.g. "BVH unit m (guessed ...)"
    unit_note: str = ""

    def message(self) -> str:
        how = "found" if self.automatic else "given"
        unit = f"{self.unit_note}, " if self.unit_note else ""
        return (f"skeleton {self.armature.name}: {unit}"
                f"{self.skeleton_fps:g} fps resampled to {self.capture_fps:g} fps, "
                f"offset {self.offset:g} capture frames ({how}), residual {self.residual_m * 1000:.1f} mm "
                f"(varying by {self.spread_m * 1000:.1f} mm) over {len(self.joints)} end joints")


# --- import ---------------------------------------------------------------------------


def read_bvh_frame_time(path) -> float | None:
    """Seconds per frame from a BVH's ``Frame Time:`` line (None when absent).

    Only this header line is read: the motion itself is Blender's importer's job.
    """
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            words = line.split()
            if len(words) == 3 and words[0].lower() == "frame" and words[1].lower() == "time:":
                try:
                    value = float(words[2])
                except ValueError:
                    return None
                return value if value > 0 else None
    return None


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def set_scene_fps(scene, fps: float) -> None:
    """Set the scene rate exactly (119.88 -> fps 120, fps_base 1.001)."""
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps


def _ensure_importer(addon: str, operator) -> None:
    """Enable Blender's bundled importer add-on (io_anim_bvh, io_scene_fbx) when it is off."""
    try:
        operator.get_rna_type()
        return
    except KeyError:
        pass
    import addon_utils

    addon_utils.enable(addon, default_set=False)
    try:
        operator.get_rna_type()
    except KeyError:
        raise SkeletonError(f"Blender's importer add-on {addon} is not available: enable it in "
                            "Preferences > Add-ons") from None


def import_skeleton(context, filepath, *, global_scale: float = 1.0, axis_forward: str = "-Z",
                    axis_up: str = "Y"):
    """Import a BVH or FBX skeleton with Blender's importer; returns (armature, skeleton fps).

    The scene's frame rate is left as it was (the FBX importer changes it;
    we put it back). The skeleton fps is the file's own rate. The import frame
    holding the file's frame 0 is stored as ``armature["ropemocap_frame0"]``
    (BVH: 1, the importer's start frame; FBX: 0, time 0 with no offset).
    """
    path = Path(filepath)
    if not path.is_file():
        raise SkeletonError(f"{path}: no such skeleton file")
    ext = path.suffix.lower()
    if ext not in SKELETON_EXTENSIONS:
        raise SkeletonError(f"{path}: a skeleton must be a .bvh or .fbx file")
    scene = context.scene
    fps_before = (scene.render.fps, scene.render.fps_base)
    before = set(bpy.data.objects)
    try:
        if ext == ".bvh":
            frame_time = read_bvh_frame_time(path)
            if frame_time is None:
                raise SkeletonError(f"{path}: the BVH has no 'Frame Time:' line; add one (seconds per frame)")
            _ensure_importer("io_anim_bvh", bpy.ops.import_anim.bvh)
            result = bpy.ops.import_anim.bvh(filepath=str(path), target='ARMATURE', global_scale=global_scale,
                                             frame_start=1, use_fps_scale=False, update_scene_fps=False,
                                             update_scene_duration=False, rotate_mode='NATIVE',
                                             axis_forward=axis_forward, axis_up=axis_up)
            skeleton_fps = 1.0 / frame_time
            frame0 = 1
        else:
            _ensure_importer("io_scene_fbx", bpy.ops.import_scene.fbx)
            result = bpy.ops.import_scene.fbx(filepath=str(path), global_scale=global_scale, use_anim=True,
                                              anim_offset=0.0, axis_forward=axis_forward, axis_up=axis_up,
                                              ignore_leaf_bones=False)
            skeleton_fps = scene_fps(scene)  # the FBX importer set the scene to the file's rate
            frame0 = 0
    except RuntimeError as exc:  # Blender's importers raise RuntimeError with their report
        raise SkeletonError(f"{path}: Blender could not import it: {str(exc).strip()}") from None
    finally:
        scene.render.fps, scene.render.fps_base = fps_before
    if 'FINISHED' not in result:
        raise SkeletonError(f"{path}: Blender's importer did not finish ({', '.join(result)})")
    new = [ob for ob in bpy.data.objects if ob not in before]
    armatures = [ob for ob in new if ob.type == 'ARMATURE']
    if not armatures:
        raise SkeletonError(f"{path}: the file holds no skeleton (no armature was imported)")
    armature = max(armatures, key=lambda ob: len(ob.data.bones))
    armature[PROP_RATE] = float(skeleton_fps)
    armature[PROP_FRAME0] = frame0
    return armature, float(skeleton_fps)


# --- sampling -------------------------------------------------------------------------


def action_frame_range(armature) -> tuple[int, int]:
    """(first, last) integer frames the armature's keys span."""
    frames = [kp.co.x for fc in anim_keys.fcurves_of(armature) for kp in (fc.keyframe_points[0],
                                                                           fc.keyframe_points[-1])
              if len(fc.keyframe_points)]
    if not frames:
        raise SkeletonError(f"the skeleton {armature.name} has no animation")
    return int(math.floor(min(frames) + 1e-6)), int(math.ceil(max(frames) - 1e-6))


def sample_bone_heads(scene, armature, bone_names, frames) -> np.ndarray:
    """(len(frames), J, 3) world positions (metres) of the bones' heads at the given scene frames."""
    frame_before = scene.frame_current
    out = np.empty((len(frames), len(bone_names), 3), dtype=np.float64)
    bones = [armature.pose.bones[name] for name in bone_names]
    for i, frame in enumerate(frames):
        whole = int(math.floor(frame))
        scene.frame_set(whole, subframe=float(frame - whole))
        mw = armature.matrix_world
        for j, pb in enumerate(bones):
            out[i, j] = mw @ pb.head
    scene.frame_set(frame_before)
    return out


def sample_bone_matrices(scene, armature, bone_name, frames) -> np.ndarray:
    """(len(frames), 4, 4) world matrices of a pose bone at the given scene frames."""
    frame_before = scene.frame_current
    pb = armature.pose.bones[bone_name]
    out = np.empty((len(frames), 4, 4), dtype=np.float64)
    for i, frame in enumerate(frames):
        scene.frame_set(int(frame))
        out[i] = np.array(armature.matrix_world @ pb.matrix)
    scene.frame_set(frame_before)
    return out


def sample_object_paths(scene, objects, frames) -> np.ndarray:
    """(len(frames), M, 3) world positions of objects at scene frames; NaN where hidden.

    What the panel uses when the character markers exist only as animated
    empties (a hidden empty is a gap in its trajectory).
    """
    frame_before = scene.frame_current
    out = np.full((len(frames), len(objects), 3), np.nan, dtype=np.float64)
    for i, frame in enumerate(frames):
        scene.frame_set(int(frame))
        for m, ob in enumerate(objects):
            if not ob.hide_viewport:
                out[i, m] = ob.matrix_world.translation
    scene.frame_set(frame_before)
    return out


# --- alignment ------------------------------------------------------------------------


def end_joints(armature) -> list[str]:
    """Names of the armature's wrist/hand/foot bones (what the offset search matches)."""
    names = [b.name for b in armature.data.bones]
    return [names[i] for i in align.pick_joints(names)]


def retime_action(armature, scale: float, shift: float) -> None:
    """Move every key of the armature: frame x -> scale * x + shift (handles too)."""
    for fc in anim_keys.fcurves_of(armature):
        points = fc.keyframe_points
        n = len(points)
        if n == 0:
            continue
        for prop in ("co", "handle_left", "handle_right"):
            xy = np.empty(2 * n, dtype=np.float32)
            points.foreach_get(prop, xy)
            xy[0::2] = xy[0::2] * scale + shift
            points.foreach_set(prop, xy)
        fc.update()


def align_skeleton(context, armature, markers, marker_names, *, capture_fps: float, first_frame: int,
                   skeleton_fps: float, offset: float | None = None, joints: list[str] | None = None,
                   report=None) -> SkeletonAlignment:
    """Put a freshly imported skeleton on the capture's clock.

    markers: (F, M, 3) character trajectories in Blender metres (NaN where
    absent), row k = capture index k (scene frame ``first_frame + k``).
    marker_names: the M names (for the report). `offset`: None to search, or
    the capture index where skeleton frame 0 sits (manual override). The
    armature's keys must still be where the importer put them (one import
    frame per skeleton frame). Sets the scene rate to `capture_fps`.
    """
    scene = context.scene
    set_scene_fps(scene, capture_fps)
    joints = list(joints) if joints else end_joints(armature)
    if not joints:
        raise SkeletonError(f"the skeleton {armature.name} has no bone named like a wrist, hand or foot; "
                            "name the end joints or give the offset by hand")
    first, last = action_frame_range(armature)
    frame0 = int(armature.get(PROP_FRAME0, first))
    import_frames = np.arange(first, last + 1)
    paths = sample_bone_heads(scene, armature, joints, import_frames)  # (S, J, 3)
    ratio = capture_fps / skeleton_fps
    on_grid = align.resample_paths(paths, skeleton_fps, capture_fps)  # sample i = import frame first + i/ratio
    markers = np.asarray(markers, dtype=np.float64)
    try:
        if offset is None:
            found = align.find_offset(on_grid, markers)
        else:
            grid_offset = int(round(offset + (first - frame0) * ratio))
            found = align.find_offset(on_grid, markers, offsets=[grid_offset])
    except ValueError as exc:
        raise SkeletonError(f"the skeleton {armature.name} could not be aligned: {exc}") from None
    # skeleton frame 0 sits `(first - frame0) * ratio` capture frames before import frame `first`
    offset0 = float(found.offset - (first - frame0) * ratio) if offset is None else float(offset)
    # import frame x -> scene frame first_frame + offset0 + (x - frame0) * ratio
    retime_action(armature, ratio, first_frame + offset0 - frame0 * ratio)
    result = SkeletonAlignment(
        armature=armature, skeleton_fps=skeleton_fps, capture_fps=capture_fps, offset=offset0,
        automatic=offset is None, residual_m=float(found.residual), spread_m=float(np.nanmean(found.joint_spread)),
        joints=joints,
        matched_markers=[marker_names[m] for m in found.matches], margin=found.margin)
    armature[PROP_OFFSET] = offset0
    armature[PROP_RESIDUAL] = result.residual_m
    armature[PROP_SPREAD] = result.spread_m
    armature[PROP_MATCHES] = "; ".join(f"{j} -> {m}" for j, m in zip(joints, result.matched_markers, strict=True))
    if report is not None:
        report_alignment(result, report)
    return result


def report_alignment(result: SkeletonAlignment, report) -> None:
    """Report an alignment (INFO), and a WARNING when its offset is ambiguous."""
    report({'INFO'}, result.message())
    if result.margin < 1.2:
        report({'WARNING'}, f"the offset of {result.armature.name} is ambiguous (the next best is only "
                            f"{result.margin:.2f}x worse): check it, or give it by hand")


# --- rope ends to hands ---------------------------------------------------------------


@dataclass
class Attachment:
    rope_end: str  #: the rope end object's name
    bone: str  #: the hand bone it follows
    fraction: float  #: share of the take the end was within the radius of the hand
    mean_distance_m: float


def hand_bones(armature) -> list[str]:
    names = [b.name for b in armature.data.bones]
    return [names[i] for i in align.pick_joints(names, align.HAND_WORDS)]


def find_rope_holds(context, armature, rope_ends, frames, *, radius_m: float | None = None,
                    min_fraction: float = 0.6, rope_paths=None, neighbours=None):
    """Which rope end objects stay within a radius of a hand bone for most of the take.

    rope_ends: objects (usually the first and last rope trace); frames: scene
    frames to compare at; rope_paths: optional (len(frames), E, 3) known
    positions (otherwise sampled from the objects). radius_m: metres, or
    None: per end from the rope (:func:`ropemocap_addon.core.align.hold_radius`
    with `neighbours`, the trace next to each end; without them, a hand's
    reach plus 20 cm). Returns a list of (rope end object, bone name, HandHold).
    """
    hands = hand_bones(armature)
    if not hands or not rope_ends:
        return []
    scene = context.scene
    hand_paths = sample_bone_heads(scene, armature, hands, frames)
    if rope_paths is None:
        rope_paths = sample_object_paths(scene, rope_ends, frames)
    if radius_m is None and neighbours:
        radius_m = align.hold_radius(rope_paths, sample_object_paths(scene, neighbours, frames))
    elif radius_m is None:
        radius_m = align.HAND_REACH_M + 0.2
    holds = align.find_hand_holds(rope_paths, hand_paths, radius=radius_m, min_fraction=min_fraction)
    return [(rope_ends[h.rope_end], hands[h.hand], h) for h in holds]


def attach_to_bone(context, rope_end, armature, bone_name, frames, held=None, take=None) -> bpy.types.Object:
    """Make `rope_end` follow `bone_name` while it is held, moving as it moved relative to the bone.

    frames: (G,) scene frames; held: (G,) bool, the frames the hand holds the
    end (None: all). A small empty ("<rope end> hold") is parented to the
    bone; its location is keyed, on every held frame, to the rope end's
    tracked position in the bone's own space (rest value: the mean of those),
    so with this skeleton the end stays exactly where it was tracked, and with
    a retargeted one it keeps its motion relative to the hand (a rope end
    marked on the rope some way past the grip swings about the fist: a fixed
    offset would pin it up to a segment's length off). The rope end gets a
    Copy Location constraint "Hold" onto the empty, its influence keyed 1
    where held and 0 elsewhere (CONSTANT keys at the changes only). The
    tracked keys stay (mute the constraint to see them); the hook on the rope
    curve follows the end. When the skeleton is retargeted, parent the hold
    empty to the new hand bone.
    """
    frames = np.asarray(frames)
    held = np.ones(len(frames), dtype=bool) if held is None else np.asarray(held, dtype=bool)
    for con in [c for c in rope_end.constraints if c.name == "Hold"]:
        rope_end.constraints.remove(con)  # measure the tracked position, not an old hold
    scene = context.scene
    frame_before = scene.frame_current
    pb = armature.pose.bones[bone_name]
    local = []
    for frame in frames[held]:
        scene.frame_set(int(frame))
        # bone-parented children sit at the bone's tail: child world = arm @ pose @ T(0, length, 0) @ local
        tail_space = armature.matrix_world @ pb.matrix @ Matrix.Translation((0.0, pb.bone.length, 0.0))
        local.append(np.array(tail_space.inverted() @ rope_end.matrix_world.translation))
    scene.frame_set(frame_before)
    hold = bpy.data.objects.new(f"{rope_end.name} hold", None)
    hold.empty_display_type = 'SPHERE'
    hold.empty_display_size = 0.02
    tags.tag(hold, "rope_hold", take)
    for coll in rope_end.users_collection:
        coll.objects.link(hold)
    hold.parent = armature
    hold.parent_type = 'BONE'
    hold.parent_bone = bone_name
    hold.matrix_parent_inverse = Matrix.Identity(4)
    hold.location = Vector(np.mean(local, axis=0))
    anim_keys.key_vector(hold, "location", frames[held], np.asarray(local, dtype=np.float64).reshape(-1, 3))
    con = rope_end.constraints.new('COPY_LOCATION')
    con.name = "Hold"
    con.target = hold
    path = 'constraints["Hold"].influence'
    old = anim_keys.find_fcurve(rope_end, path, 0)
    if old is not None:
        old.keyframe_points.clear()
    if not held.all():
        change = np.r_[True, held[1:] != held[:-1]]
        fc = old or anim_keys.new_fcurve(rope_end, path, 0, group="Rope Mocap")
        anim_keys.set_keys(fc, frames[change], held[change].astype(np.float32), interpolation="CONSTANT")
    return hold


def attach_rope_ends(context, armature, rope_ends, frames, *, radius_m: float | None = None,
                     min_fraction: float = 0.6, min_run: int = 30, rope_paths=None, neighbours=None, report=None,
                     take=None) -> list[Attachment]:
    """Attach every rope end held by a hand (see :func:`find_rope_holds`) to that hand, while held.

    min_run: holds and releases shorter than this many frames are ignored
    (a flicker of the distance around the radius is not a release).
    """
    attached = []
    for rope_end, bone, hold in find_rope_holds(context, armature, rope_ends, frames, radius_m=radius_m,
                                                min_fraction=min_fraction, rope_paths=rope_paths,
                                                neighbours=neighbours):
        held = align.clean_runs(hold.near, min_run)
        if not held.any():  # only brief holds, each shorter than min_run
            continue
        attach_to_bone(context, rope_end, armature, bone, frames, held=held, take=take)
        attached.append(Attachment(rope_end.name, bone, hold.fraction, hold.mean_distance))
        if report is not None:
            report({'INFO'}, f"{rope_end.name} follows {bone} (within {hold.radius * 100:.0f} cm for "
                             f"{hold.fraction:.0%} of the take, {hold.mean_distance * 1000:.0f} mm on average)")
    if not attached and report is not None:
        within = "its hold radius" if radius_m is None else f"{radius_m * 100:g} cm"
        report({'WARNING'}, f"no rope end stays within {within} of a hand for {min_fraction:.0%} "
                            "of the take: nothing attached")
    return attached


# --- one take, as the panel and the batch use it ----------------------------------------


def _take_objects(take, role):
    return [ob for ob in bpy.data.objects if tags.role_of(ob) == role and tags.take_of(ob) == take]


def grid_frames(frame_numbers, first_frame: int) -> np.ndarray:
    """(G,) scene frames of the take's contiguous grid first_frame .. first_frame + last - first."""
    frame_numbers = np.asarray(frame_numbers, dtype=np.int64)
    return first_frame + np.arange(int(frame_numbers[-1] - frame_numbers[0]) + 1)


def on_grid(frame_numbers, values) -> np.ndarray:
    """(F, ...) per take frame -> (G, ...) on the contiguous grid, NaN on missing frame numbers."""
    frame_numbers = np.asarray(frame_numbers, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    out = np.full((int(frame_numbers[-1] - frame_numbers[0]) + 1,) + values.shape[1:], np.nan)
    out[frame_numbers - frame_numbers[0]] = values
    return out


def character_markers_from_scene(context, take):
    """(G, M, 3) character marker paths on the take's grid (sampled from its empties) and their names."""
    from . import session_store

    markers = sorted(_take_objects(take, "character_marker"), key=lambda ob: ob.name)
    if not markers:
        raise SkeletonError(f"the take '{take.name}' has no character markers yet: track the rope first "
                            "(Track Rope builds the character set)")
    session, options = session_store.load(take)
    frames = grid_frames(session.frame_numbers, options["start_frame"])
    return sample_object_paths(context.scene, markers, frames), [ob.name for ob in markers]


def _rope_traces(take) -> list:
    return sorted(_take_objects(take, "rope_trace"), key=lambda ob: int(ob.get("ropemocap_trace", 0)))


def rope_end_objects(take) -> list:
    """The first and last rope trace empties of a take (trace 0, trace R-1)."""
    traces = _rope_traces(take)
    if len(traces) < 2:
        return traces
    return [traces[0], traces[-1]]


def rope_end_neighbours(take) -> list:
    """The traces next to the ends (trace 1, trace R-2), as :func:`rope_end_objects` lists the ends;
    [] when the rope has fewer than 3 traces (then no end segment to measure)."""
    traces = _rope_traces(take)
    return [traces[1], traces[-2]] if len(traces) >= 3 else []


def guess_bvh_scale(context, armature, markers, capture_fps: float, skeleton_fps: float):
    """(unit name, metres per unit, size ratio) of a BVH imported at scale 1, from the character markers.

    markers: (G, M, 3) character paths in Blender metres on the capture's
    grid, NaN where absent. Sizes come from every bone head at up to 60
    frames spread over the action; the residual test from the end joints
    over the whole action (:func:`ropemocap_addon.core.align.guess_unit_scale`).
    Raises SkeletonError when there is too little to compare.
    """
    first, last = action_frame_range(armature)
    frames = np.unique(np.linspace(first, last, min(60, last - first + 1)).round())
    joints = sample_bone_heads(context.scene, armature, [b.name for b in armature.data.bones], frames)
    ends = end_joints(armature)
    end_paths = None
    if ends:
        end_paths = align.resample_paths(
            sample_bone_heads(context.scene, armature, ends, np.arange(first, last + 1)), skeleton_fps, capture_fps)
    try:
        return align.guess_unit_scale(joints, markers, end_paths=end_paths)
    except ValueError as exc:
        raise SkeletonError(f"{armature.name}: the BVH's length unit could not be guessed ({exc}); "
                            "give it (metres per unit)") from None


def _remove_armature(armature) -> None:
    data = armature.data
    bpy.data.objects.remove(armature)
    if data is not None and data.users == 0:
        bpy.data.armatures.remove(data)


def remove_skeletons(take) -> None:
    """Delete skeletons (and rope holds) a previous run imported for `take`."""
    for ob in _take_objects(take, "rope_hold"):
        bpy.data.objects.remove(ob)
    for ob in _take_objects(take, "skeleton"):
        _remove_armature(ob)
    for ob in _take_objects(take, "rope_trace"):
        for con in [c for c in ob.constraints if c.name == "Hold"]:
            ob.constraints.remove(con)


def recombine_take(context, take, skeleton_path, *, start_frame: float | None = None, scale: float | None = None,
                   up_axis: str = "Y", attach: bool = True, hand_radius_m: float | None = None, markers=None,
                   marker_names=None, rope_paths=None, report=None):
    """Import `skeleton_path` beside `take`, align it and (optionally) attach the rope ends to its hands.

    start_frame: the capture's file frame number where the skeleton's frame 0
    lies (manual override), None to find it. scale: metres per skeleton unit
    (default: a BVH's unit is guessed from the size of the body it moves
    compared with the character markers, see :func:`guess_bvh_scale`; an FBX
    states its unit, only the take's extra import scale is applied). up_axis:
    the skeleton file's up axis ("Y" for BVH/FBX by convention, or "Z").
    markers/marker_names: (G, M, 3) character paths on the take's grid in
    Blender metres (default: sampled from the take's character empties);
    rope_paths: (G, 2, 3) the rope ends on that grid (default: sampled).
    hand_radius_m: how near a hand a held end stays (None: from the rope, see
    :func:`find_rope_holds`).
    Returns (SkeletonAlignment, [Attachment]).
    """
    from . import session_store

    session, options = session_store.load(take)
    first_frame = int(options["start_frame"])
    if markers is None:
        markers, marker_names = character_markers_from_scene(context, take)
    axes = {"Y": ("-Z", "Y"), "Z": ("Y", "Z")}
    if up_axis not in axes:
        raise SkeletonError(f"the skeleton's up axis must be Y or Z, not {up_axis!r}")
    remove_skeletons(take)
    axis_options = {"axis_forward": axes[up_axis][0], "axis_up": axes[up_axis][1]}
    unit_note = f"scale {scale:g} m per unit (given)" if scale is not None else ""
    if scale is None and Path(skeleton_path).suffix.lower() == ".fbx":
        # FBX states its unit and Blender's importer applies it: keep only the take's extra import scale
        scale = float(options["scale"]) / UNIT_TO_METRES[options["units"]]
    elif scale is None:
        # BVH states no unit: import at 1, compare the body's size with the markers', import again
        armature, file_fps = import_skeleton(context, skeleton_path, global_scale=1.0, **axis_options)
        try:
            unit, scale, ratio = guess_bvh_scale(context, armature, markers, session.fps, file_fps)
        finally:
            _remove_armature(armature)
        unit_note = f"BVH unit {unit} (guessed: then the skeleton is {ratio:.2f}x the markers' size)"
    armature, skeleton_fps = import_skeleton(context, skeleton_path, global_scale=scale, **axis_options)
    tags.tag(armature, "skeleton", take)
    offset = None if start_frame is None else float(start_frame) - float(session.frame_numbers[0])
    alignment = align_skeleton(context, armature, markers, marker_names, capture_fps=session.fps,
                               first_frame=first_frame, skeleton_fps=skeleton_fps, offset=offset, report=None)
    alignment.unit_note = unit_note
    if report is not None:
        report_alignment(alignment, report)
    attachments = []
    ends = rope_end_objects(take)
    frames = grid_frames(session.frame_numbers, first_frame)
    if attach:
        attachments = attach_rope_ends(context, armature, ends, frames, radius_m=hand_radius_m,
                                       min_run=max(1, int(round(0.25 * session.fps))), rope_paths=rope_paths,
                                       neighbours=rope_end_neighbours(take), report=report, take=take)
    elif ends:
        # not attached now: remember the offer for the panel's "Attach Rope Ends to Hands"
        holds = find_rope_holds(context, armature, ends, frames, radius_m=hand_radius_m, rope_paths=rope_paths,
                                neighbours=rope_end_neighbours(take))
        armature[PROP_HOLDS] = "; ".join(f"{end.name} -> {bone} ({hold.fraction:.0%})" for end, bone, hold in holds)
        if holds and report is not None:
            report({'INFO'}, f"rope ends near a hand for most of the take: {armature[PROP_HOLDS]} "
                             "(Attach Rope Ends to Hands makes them follow)")
    return alignment, attachments


def skeleton_of(take):
    """The skeleton imported for `take` (the newest), or None."""
    found = _take_objects(take, "skeleton")
    return found[-1] if found else None


def attach_take_rope_ends(context, take, *, hand_radius_m: float | None = None, min_fraction: float = 0.6,
                          report=None):
    """Attach the take's rope ends to its skeleton's hands (the panel's offer). Returns [Attachment]."""
    from . import session_store

    armature = skeleton_of(take)
    if armature is None:
        raise SkeletonError(f"the take '{take.name}' has no skeleton: import the solved skeleton first")
    ends = rope_end_objects(take)
    if not ends:
        raise SkeletonError(f"the take '{take.name}' has no rope traces: track the rope first")
    for ob in _take_objects(take, "rope_hold"):
        bpy.data.objects.remove(ob)
    for end in ends:
        for con in [c for c in end.constraints if c.name == "Hold"]:
            end.constraints.remove(con)
    session, options = session_store.load(take)
    frames = grid_frames(session.frame_numbers, int(options["start_frame"]))
    attached = attach_rope_ends(context, armature, ends, frames, radius_m=hand_radius_m,
                                min_fraction=min_fraction, min_run=max(1, int(round(0.25 * session.fps))),
                                neighbours=rope_end_neighbours(take), report=report, take=take)
    armature[PROP_HOLDS] = ""
    return attached
