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
* Rope ends: an end whose end trace stays within a radius of a hand bone for
  most of the take is held by that hand: the rope's end object follows the
  bone at one constant offset found from the take (hand_holds.py). The radius
  comes from the rope by default (:func:`ropemocap_addon.core.align.hold_radius`:
  a hand's reach plus the end segment's length), so a rope held by a handle,
  or marked some way from its end, is found too.
* Names: each character trajectory riding a bone rigidly is named after it
  (name_markers.py); the armature is called "<take> Skeleton" and lives in
  the collection "<take> Skeleton".

Coordinates here are Blender world metres, Z up. "Capture index" k is the
k-th frame on the take's contiguous frame grid (file frame number minus the
first); the scene frame of capture index 0 is `first_frame` (the session
importer's start frame).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ..core import align
from ..core.session import UNIT_TO_METRES
from . import anim_keys, empties, hand_holds, long_bvh, name_markers, pose_sampling, rope_ends, tags
from .hand_holds import Attachment, attach_rope_ends, find_rope_holds  # noqa: F401  (the recombine API)
from .pose_sampling import evaluating_only, object_paths, sample_bone_heads, sample_object_paths  # noqa: F401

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
    try:
        with _importing_alone(context):
            if ext == ".bvh":
                frame_time = read_bvh_frame_time(path)
                if frame_time is None:
                    raise SkeletonError(f"{path}: the BVH has no 'Frame Time:' line; add one (seconds per frame)")
                _ensure_importer("io_anim_bvh", bpy.ops.import_anim.bvh)

                def import_bvh(bvh):
                    return _imported_armature(path, lambda: bpy.ops.import_anim.bvh(
                        filepath=str(bvh), target='ARMATURE', global_scale=global_scale, frame_start=1,
                        use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                        rotate_mode='NATIVE', axis_forward=axis_forward, axis_up=axis_up))

                n_frames = long_bvh.frame_count(path)
                if n_frames is not None and empties.should_bake(n_frames):
                    # a long take: the importer a stretch at a time, the motion kept as baked samples
                    armature = long_bvh.import_in_stretches(path, import_bvh, bake=True)
                else:
                    armature = import_bvh(path)
                skeleton_fps = 1.0 / frame_time
                frame0 = 1
            else:
                _ensure_importer("io_scene_fbx", bpy.ops.import_scene.fbx)
                armature = _imported_armature(path, lambda: bpy.ops.import_scene.fbx(
                    filepath=str(path), global_scale=global_scale, use_anim=True, anim_offset=0.0,
                    axis_forward=axis_forward, axis_up=axis_up, ignore_leaf_bones=False))
                skeleton_fps = scene_fps(scene)  # the FBX importer set the scene to the file's rate
                frame0 = 0
    except RuntimeError as exc:  # Blender's importers raise RuntimeError with their report
        raise SkeletonError(f"{path}: Blender could not import it: {str(exc).strip()}") from None
    except ValueError as exc:  # a BVH cut in stretches that does not hold together
        raise SkeletonError(f"Blender could not import it: {exc}") from None
    finally:
        scene.render.fps, scene.render.fps_base = fps_before
    armature[PROP_RATE] = float(skeleton_fps)
    armature[PROP_FRAME0] = frame0
    return armature, float(skeleton_fps)


def _imported_armature(path, run_importer):
    """Run one of Blender's importers; the armature it made (the one with the most bones)."""
    before = set(bpy.data.objects)
    result = run_importer()
    if 'FINISHED' not in result:
        raise SkeletonError(f"{path}: Blender's importer did not finish ({', '.join(result)})")
    armatures = [ob for ob in bpy.data.objects if ob not in before and ob.type == 'ARMATURE']
    if not armatures:
        raise SkeletonError(f"{path}: the file holds no skeleton (no armature was imported)")
    return max(armatures, key=lambda ob: len(ob.data.bones))


@contextmanager
def _importing_alone(context):
    """While an importer runs: what it makes goes to the scene's own collection, and the take's
    collections are out of the view layer. (Blender's importers update the view layer and set the
    frame, which would evaluate the whole take, a copy of every action in it, for nothing.)"""
    view_layer = context.view_layer
    active = view_layer.active_layer_collection
    view_layer.active_layer_collection = view_layer.layer_collection
    try:
        with evaluating_only(context.scene, []):
            yield
    finally:
        view_layer.active_layer_collection = active


# --- sampling -------------------------------------------------------------------------


def action_frame_range(armature) -> tuple[int, int]:
    """(first, last) integer frames the armature's keys (or baked samples) span."""
    frames = [p.co.x for fc in anim_keys.fcurves_of(armature) for points in (anim_keys.points_of(fc),) if len(points)
              for p in (points[0], points[-1])]
    if not frames:
        raise SkeletonError(f"the skeleton {armature.name} has no animation")
    return int(math.floor(min(frames) + 1e-6)), int(math.ceil(max(frames) - 1e-6))


# --- alignment ------------------------------------------------------------------------


def end_joints(armature) -> list[str]:
    """Names of the armature's wrist/hand/foot bones (what the offset search matches)."""
    names = [b.name for b in armature.data.bones]
    return [names[i] for i in align.pick_joints(names)]


def retime_action(armature, scale: float, shift: float) -> None:
    """Move every key of the armature: frame x -> scale * x + shift (handles too).

    Baked samples (a long take's, one per frame) stay one per whole frame:
    moved as they are by a whole number of frames at the same rate, otherwise
    made keys again, moved, and baked again at every whole frame they span
    (the same line between the keys, LINEAR).
    """
    for fc in anim_keys.fcurves_of(armature):
        baked = anim_keys.is_baked(fc)  # (it is made keys below, and baked again after the move)
        if baked:
            samples = fc.sampled_points
            n = len(samples)
            first = int(round(samples[0].co.x))
            if scale == 1.0 and float(shift).is_integer():
                xy = np.empty(2 * n, dtype=np.float32)
                samples.foreach_get("co", xy)
                xy[0::2] += shift
                samples.foreach_set("co", xy)
                continue
            fc.convert_to_keyframes(first, first + n)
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
        if baked:
            lo, hi = points[0].co.x, points[-1].co.x
            anim_keys.bake([fc], math.ceil(lo - 1e-4), math.floor(hi + 1e-4))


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
    markers = np.asarray(markers)  # float32 or float64: a long take's markers are not copied
    pose_sampling.release_evaluation(scene)  # the search's arrays, not the skeleton's evaluated copy, at its peak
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
    """(G, C, 3) character marker paths on the take's grid (sampled from its empties), in trajectory
    order, and their names."""
    from . import session_store

    objects = name_markers.character_objects(take)
    if not objects:
        raise SkeletonError(f"the take '{take.name}' has no character markers yet: track the rope first "
                            "(Track Rope builds the character set)")
    markers = [objects[c] for c in sorted(objects)]
    session, options = session_store.load(take)
    frames = grid_frames(session.frame_numbers, options["start_frame"])
    return object_paths(context.scene, markers, frames), [ob.name for ob in markers]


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


_remove_armature = long_bvh.remove_armature


def remove_skeletons(take) -> None:
    """Delete skeletons (and rope holds) a previous run imported for `take`."""
    hand_holds.remove_holds(take)
    for ob in _take_objects(take, "skeleton"):
        _remove_armature(ob)


def _place_armature(context, take, armature) -> None:
    """Name the armature after the take's skeleton and move it into the collection "<take> Skeleton"."""
    coll = next((c for c in bpy.data.collections if tags.role_of(c) == "skeleton" and tags.take_of(c) == take),
                None)
    if coll is None:
        coll = bpy.data.collections.new(f"{take.name} Skeleton")
        tags.tag(coll, "skeleton", take)
        context.scene.collection.children.link(coll)
    for old in list(armature.users_collection):
        old.objects.unlink(armature)
    coll.objects.link(armature)
    armature.name = f"{take.name} Skeleton"
    armature.data.name = f"{take.name} Skeleton"


def _attach(context, take, armature, frames, fps, *, radius_m, rope_paths=None, min_fraction=0.6, report=None):
    """Attach the take's held rope ends to `armature`'s hands (hand_holds.attach_rope_ends)."""
    return attach_rope_ends(context, armature, rope_end_objects(take), frames, radius_m=radius_m,
                            min_fraction=min_fraction, min_run=max(1, int(round(0.25 * fps))), rope_paths=rope_paths,
                            neighbours=rope_end_neighbours(take), report=report, take=take,
                            held_objects=rope_ends.end_objects(take) or None)


def recombine_take(context, take, skeleton_path, *, start_frame: float | None = None, scale: float | None = None,
                   up_axis: str = "Y", attach: bool = True, hand_radius_m: float | None = None,
                   character_markers=None, rope_paths=None, stored=None, report=None):
    """Import `skeleton_path` beside `take`, align it and (optionally) attach the rope ends to its hands.

    start_frame: the capture's file frame number where the skeleton's frame 0
    lies (manual override), None to find it. scale: metres per skeleton unit
    (default: a BVH's unit is guessed from the size of the body it moves
    compared with the character markers, see :func:`guess_bvh_scale`; an FBX
    states its unit, only the take's extra import scale is applied). up_axis:
    the skeleton file's up axis ("Y" for BVH/FBX by convention, or "Z").
    character_markers: a function of no arguments returning (markers, names):
    (G, M, 3) character paths on the take's grid in Blender metres and their
    names (default: sampled from the take's character empties). It is called
    once, here, so the paths (a ten-minute take's: 240 MB) are held by nothing
    else and let go once the markers are named, before the rope ends are
    attached (the depsgraph copies the rope's actions then) and before a
    caller saves the file.
    rope_paths: (G, 2, 3) the rope ends on that grid (default: sampled).
    stored: (session, options) of the take as session_store.load gives them,
    when the caller has them (default: loaded here, a copy of the take's points).
    hand_radius_m: how near a hand a held end stays (None: from the rope, see
    :func:`find_rope_holds`).
    The character empties are then named after the bones they ride
    (name_markers.name_after_bones). Returns (SkeletonAlignment, [Attachment]).
    """
    from . import session_store

    session, options = session_store.load(take) if stored is None else stored
    first_frame = int(options["start_frame"])
    if character_markers is None:
        markers, marker_names = character_markers_from_scene(context, take)
    else:
        markers, marker_names = character_markers()
    axes = {"Y": ("-Z", "Y"), "Z": ("Y", "Z")}
    if up_axis not in axes:
        raise SkeletonError(f"the skeleton's up axis must be Y or Z, not {up_axis!r}")
    remove_skeletons(take)
    axis_options = {"axis_forward": axes[up_axis][0], "axis_up": axes[up_axis][1]}
    unit_note = f"scale {scale:g} m per unit (given)" if scale is not None else ""
    if scale is None and Path(skeleton_path).suffix.lower() == ".fbx":
        # FBX states its unit and Blender's importer applies it: keep only the take's extra import scale
        scale = float(options["scale"]) / UNIT_TO_METRES[options["units"]]
    armature = None
    if scale is None and Path(skeleton_path).suffix.lower() != ".fbx":
        # BVH states no unit: import at 1, compare the body's size with the markers', import again
        # (unless it is in metres: a long take's skeleton is a gigabyte to import)
        armature, skeleton_fps = import_skeleton(context, skeleton_path, global_scale=1.0, **axis_options)
        try:
            unit, scale, ratio = guess_bvh_scale(context, armature, markers, session.fps, skeleton_fps)
        finally:
            if scale != 1.0:
                _remove_armature(armature)
                armature = None
        unit_note = f"BVH unit {unit} (guessed: then the skeleton is {ratio:.2f}x the markers' size)"
    if armature is None:
        armature, skeleton_fps = import_skeleton(context, skeleton_path, global_scale=scale, **axis_options)
    tags.tag(armature, "skeleton", take)
    _place_armature(context, take, armature)
    offset = None if start_frame is None else float(start_frame) - float(session.frame_numbers[0])
    alignment = align_skeleton(context, armature, markers, marker_names, capture_fps=session.fps,
                               first_frame=first_frame, skeleton_fps=skeleton_fps, offset=offset, report=None)
    alignment.unit_note = unit_note
    if report is not None:
        report_alignment(alignment, report)
    attachments = []
    ends = rope_end_objects(take)
    frames = grid_frames(session.frame_numbers, first_frame)
    first, last = action_frame_range(armature)
    # past its keys a skeleton stands still: no evidence there (frames are sorted: a slice, no copy)
    solved = slice(int(np.searchsorted(frames, first)), int(np.searchsorted(frames, last, side="right")))
    named = name_markers.name_after_bones(context, take, armature, np.asarray(markers)[solved], frames[solved])
    n_markers = np.asarray(markers).shape[1]
    del markers  # the last use: not held while the rope ends are attached (see the docstring)
    if report is not None:
        report({'INFO'}, f"{len(named)} of {n_markers} character markers named after the bone "
                         f"they ride (within {name_markers.MAX_RESIDUAL_M * 100:g} cm)")
    if attach:
        attachments = _attach(context, take, armature, frames, session.fps, radius_m=hand_radius_m,
                              rope_paths=rope_paths, report=report)
    elif ends:
        # not attached now: remember the offer for the panel's "Attach Rope Ends to Hands"
        holds = find_rope_holds(context, armature, ends, frames, radius_m=hand_radius_m, rope_paths=rope_paths,
                                neighbours=rope_end_neighbours(take))
        armature[PROP_HOLDS] = "; ".join(f"{end.name} -> {bone} ({hold.fraction:.0%})" for end, bone, hold in holds)
    else:
        armature[PROP_HOLDS] = ""
        if holds and report is not None:
            report({'INFO'}, f"rope ends near a hand for most of the take: {armature[PROP_HOLDS]} "
                             "(Attach Rope Ends to Hands makes them follow)")
    pose_sampling.release_evaluation(context.scene)  # what saving the file next needs is not the copies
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
    if not rope_end_objects(take):
        raise SkeletonError(f"the take '{take.name}' has no rope traces: track the rope first")
    hand_holds.remove_holds(take)
    session, options = session_store.load(take)
    frames = grid_frames(session.frame_numbers, int(options["start_frame"]))
    attached = _attach(context, take, armature, frames, session.fps, radius_m=hand_radius_m,
                       min_fraction=min_fraction, report=report)
    armature[PROP_HOLDS] = ""
    return attached
