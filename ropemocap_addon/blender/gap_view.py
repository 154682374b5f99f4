"""The gap view: per rope trace, a bar along the timeline showing where its marker was seen, where the tracker
invented it and where the animator corrected it, drawn over the Timeline and the Dope Sheet; the worst gaps
listed in the panel, each a button that jumps there.

The spans are computed once per build (:func:`store_spans`, from the tracker's result and the corrected
one) and kept on each trace empty as ``ropemocap_spans``: an int array of (first scene frame, last scene
frame + 1, kind) triples, kind OBSERVED_SPAN / INVENTED_SPAN / CORRECTED_SPAN, saved with the .blend. The
draw callback only reads them.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import IntProperty, StringProperty

from ..core.tracker.api import INVENTED
from . import palette, tags, timeline

OBSERVED_SPAN, INVENTED_SPAN, CORRECTED_SPAN = 0, 1, 2
SPANS = "ropemocap_spans"
#: bar colours (RGBA): seen = the rope's orange, invented = red, corrected = green
COLOURS = {OBSERVED_SPAN: palette.COLOURS["rope"][:3] + (0.85,),
           INVENTED_SPAN: palette.COLOURS["invented"][:3] + (0.95,),
           CORRECTED_SPAN: (0.15, 0.8, 0.3, 0.95)}
#: the strip behind the bars (they are drawn over the editor's own channels)
BACKGROUND = (0.08, 0.08, 0.08, 0.85)
#: a bar's height and the gap between two bars, in pixels (at UI scale 1)
BAR_PX, GAP_PX, BOTTOM_PX = 4, 1, 18
#: how many gaps the panel lists
WORST = 5

_handles: list = []


def sample_kinds(raw, result) -> np.ndarray:
    """(F, R) uint8 per sample: CORRECTED_SPAN where the corrections changed it (its point or its status),
    else INVENTED_SPAN or OBSERVED_SPAN as the corrected result says."""
    kinds = np.where(result.rope_status == INVENTED, INVENTED_SPAN, OBSERVED_SPAN).astype(np.uint8)
    if raw is not None and raw.rope_status.shape == result.rope_status.shape:
        changed = (raw.rope_point_index != result.rope_point_index) | (raw.rope_status != result.rope_status)
        kinds[changed] = CORRECTED_SPAN
    return kinds


def runs(column) -> np.ndarray:
    """(M, 3) int64 (first index, last index + 1, value) of the runs of equal values of a (F,) column."""
    column = np.asarray(column)
    if not len(column):
        return np.zeros((0, 3), dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
    stops = np.r_[starts[1:], len(column)]
    return np.stack([starts, stops, column[starts].astype(np.int64)], axis=1)


def store_spans(traces, raw, result, options) -> None:
    """Keep each trace empty's spans (scene frames) for drawing; `traces` in trace order."""
    kinds = sample_kinds(raw, result)
    frames = timeline.scene_frames(result.frame_numbers, options["start_frame"])
    for j, ob in enumerate(traces):
        r = runs(kinds[:, j])
        if len(r):
            last = frames[r[:, 1] - 1] + 1
            r = np.stack([frames[r[:, 0]], last, r[:, 2]], axis=1)
        if SPANS in ob:  # (assigning an array of another length over an IDProperty array corrupts the heap:
            del ob[SPANS]  # Blender 5.0.1 copies into the old buffer)
        ob[SPANS] = r.astype(np.int32).ravel()


def spans_of(ob) -> np.ndarray:
    """(M, 3) int (first scene frame, last + 1, kind) of a trace empty; empty when it has none."""
    value = ob.get(SPANS)
    if value is None or len(value) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    return np.asarray(value, dtype=np.int64).reshape(-1, 3)


def trace_objects(take):
    objs = [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take
            and SPANS in ob]
    return sorted(objs, key=lambda ob: ob.get("ropemocap_trace", 0))


def worst_gaps(take, n: int = WORST) -> list[tuple[str, int, int]]:
    """The `n` longest invented spans of the take's traces: (trace empty name, first scene frame, frames)."""
    gaps = []
    for ob in trace_objects(take):
        s = spans_of(ob)
        inv = s[s[:, 2] == INVENTED_SPAN]
        gaps += [(ob.name, int(a), int(b - a)) for a, b, _k in inv]
    gaps.sort(key=lambda g: (-g[2], g[1]))
    return gaps[:n]


def bar_geometry(region_height: float, n_traces: int, scale: float = 1.0):
    """(bottom, bar height, gap) in region pixels for `n_traces` bars in a region that tall: BAR_PX bars,
    thinner where the region is low (the Timeline), None where even 2-pixel bars would not fit."""
    bottom, gap = BOTTOM_PX * scale, GAP_PX * scale
    room = region_height - bottom - 2 * BOTTOM_PX * scale  # keep the top of the region (its ruler) clear
    if n_traces < 1 or room < n_traces * (2 + gap):
        return None
    return bottom, min(BAR_PX * scale, room / n_traces - gap), gap


def bar_rectangles(traces, frame_to_x, bottom: float, bar: float, gap: float):
    """{kind: (V, 2) triangle vertices} of every trace's bars: trace j's bar at height bottom + j*(bar+gap);
    frame_to_x(frames array) -> pixel x."""
    out = {k: [] for k in COLOURS}
    for j, ob in enumerate(traces):
        s = spans_of(ob)
        if not len(s):
            continue
        x0, x1 = frame_to_x(s[:, 0].astype(np.float64)), frame_to_x(s[:, 1].astype(np.float64))
        y0 = bottom + j * (bar + gap)
        y1 = y0 + bar
        for kind in COLOURS:
            m = s[:, 2] == kind
            if not m.any():
                continue
            a, b = x0[m], x1[m]
            quad = np.stack([np.stack([a, np.full_like(a, y0)], 1), np.stack([b, np.full_like(a, y0)], 1),
                             np.stack([b, np.full_like(a, y1)], 1), np.stack([a, np.full_like(a, y0)], 1),
                             np.stack([b, np.full_like(a, y1)], 1), np.stack([a, np.full_like(a, y1)], 1)], 1)
            out[kind].append(quad.reshape(-1, 2))
    return {k: np.concatenate(v) for k, v in out.items() if v}


def draw_bars():
    """Draw callback of the Dope Sheet / Timeline (POST_PIXEL): the active take's trace bars along the bottom."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    props = getattr(context.scene, "ropemocap", None)
    if props is None or not props.show_gap_view or not tags.is_take(props.take):
        return
    traces = trace_objects(props.take)
    if not traces:
        return
    region = context.region
    # frames at the region's two edges (floats: view_to_region rounds to whole pixels, and a frame is less
    # than a pixel wide once the whole take is in view)
    f0 = region.view2d.region_to_view(0.0, 0.0)[0]
    f1 = region.view2d.region_to_view(float(region.width), 0.0)[0]
    if not f1 > f0:
        return
    x_scale = region.width / (f1 - f0)
    x_origin = -f0 * x_scale
    geometry = bar_geometry(region.height, len(traces), context.preferences.system.ui_scale)
    if geometry is None:
        return
    bottom, bar, gap = geometry
    rects = bar_rectangles(traces, lambda f: x_origin + f * x_scale, bottom, bar, gap)
    shader = gpu.shader.from_builtin('UNIFORM_COLOR')
    gpu.state.blend_set('ALPHA')
    y0, y1 = bottom - gap, bottom + len(traces) * (bar + gap)
    back = [(0, y0), (region.width, y0), (region.width, y1), (0, y0), (region.width, y1), (0, y1)]
    batch = batch_for_shader(shader, 'TRIS', {"pos": back})
    shader.uniform_float("color", BACKGROUND)
    batch.draw(shader)
    for kind, verts in rects.items():
        batch = batch_for_shader(shader, 'TRIS', {"pos": verts.astype(np.float32).tolist()})
        shader.uniform_float("color", COLOURS[kind])
        batch.draw(shader)
    gpu.state.blend_set('NONE')


def draw_panel(layout, take):
    """The worst gaps (a jump button each) and the legend, for the Results panel."""
    gaps = worst_gaps(take)
    col = layout.column(align=True)
    if not gaps:
        col.label(text="No gaps: every trace seen", icon='CHECKMARK')
        return
    col.label(text="Longest gaps", icon='SEQ_HISTOGRAM')
    for name, first, length in gaps:
        short = name[len(take.name) + 1:] if name.startswith(take.name + " ") else name
        op = col.operator("ropemocap.go_to_gap", text=f"{short}: {length} frames at {first}")
        op.frame = first
        op.trace = name


class ROPEMOCAP_OT_go_to_gap(bpy.types.Operator):
    """Go to this gap's first frame and make its rope trace the active object"""

    bl_idname = "ropemocap.go_to_gap"
    bl_label = "Go to Gap"
    bl_options = {'REGISTER', 'UNDO'}

    frame: IntProperty(name="Frame", description="Scene frame to go to")
    trace: StringProperty(name="Trace", description="The rope trace empty to make active")

    def execute(self, context):
        context.scene.frame_set(self.frame)
        ob = bpy.data.objects.get(self.trace)
        if ob is not None and ob.name in context.view_layer.objects:
            for other in context.selected_objects:
                other.select_set(False)
            ob.select_set(True)
            context.view_layer.objects.active = ob
        at = timeline.take_frame_text(context.scene.ropemocap.take, self.frame)
        self.report({'INFO'}, f"frame {at}" + (f": {self.trace}" if ob is not None else ""))
        return {'FINISHED'}


class ROPEMOCAP_OT_gap_view_click(bpy.types.Operator):
    """Click a trace's bar in the gap view (bottom of the Timeline or Dope Sheet) to go to that frame and
    make the trace active"""

    bl_idname = "ropemocap.gap_view_click"
    bl_label = "Gap View: Go to Frame"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "ropemocap", None)
        return (props is not None and props.show_gap_view and tags.is_take(props.take)
                and context.area is not None and context.area.type == 'DOPESHEET_EDITOR')

    def invoke(self, context, event):
        traces = trace_objects(context.scene.ropemocap.take)
        geometry = bar_geometry(context.region.height, len(traces), context.preferences.system.ui_scale)
        if geometry is None:
            return {'PASS_THROUGH'}
        bottom, bar, gap = geometry
        j = int((event.mouse_region_y - bottom) // (bar + gap))
        if event.mouse_region_y < bottom or j >= len(traces):
            return {'PASS_THROUGH'}  # not on a bar: the editor's own click
        frame, _y = context.region.view2d.region_to_view(event.mouse_region_x, event.mouse_region_y)
        bpy.ops.ropemocap.go_to_gap(frame=int(round(frame)), trace=traces[j].name)
        return {'FINISHED'}


classes = (ROPEMOCAP_OT_go_to_gap, ROPEMOCAP_OT_gap_view_click)
_keymaps: list = []


def register_extra():
    if bpy.app.background:
        return
    _handles.append(bpy.types.SpaceDopeSheetEditor.draw_handler_add(draw_bars, (), 'WINDOW', 'POST_PIXEL'))
    kc = bpy.context.window_manager.keyconfigs.addon
    if kc is not None:  # the region's keymap ("Dopesheet": its own click-select would take the click first)
        for name in ("Dopesheet", "Dopesheet Generic"):
            km = kc.keymaps.new(name=name, space_type='DOPESHEET_EDITOR')
            kmi = km.keymap_items.new(ROPEMOCAP_OT_gap_view_click.bl_idname, 'LEFTMOUSE', 'PRESS')
            _keymaps.append((km, kmi))


def unregister_extra():
    while _handles:
        bpy.types.SpaceDopeSheetEditor.draw_handler_remove(_handles.pop(), 'WINDOW')
    while _keymaps:
        km, kmi = _keymaps.pop()
        km.keymap_items.remove(kmi)
