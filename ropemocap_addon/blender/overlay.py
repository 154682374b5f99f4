"""3D View overlay: the picked rope markers' order, and the rope traces' invented frames.

Draws, in every 3D View, a line through the picked rope markers in rope order
with their numbers (1 = the higher end at the init frame), and a red ring around each
rope trace empty on frames where the tracker invented its position. Nothing
is drawn in background mode (no window to draw in).
"""

from __future__ import annotations

import bpy

from . import marker_slots, tags

_handles: list = []


_cache: dict = {}


def _marker_objects(context):
    """The picked rope markers' empties in rope order (at the init frame's slots), visible ones only."""
    props = context.scene.ropemocap
    take = props.take
    if not tags.is_take(take) or not props.show_order or not len(props.rope_markers):
        return []
    names = tuple(m.name for m in props.rope_markers)
    key = (take.name, names, props.init_frame)
    if _cache.get("key") != key:
        # loading the session is too slow for every redraw: resolve the empties once per selection
        from . import session_store, timeline
        try:
            session, options = session_store.load(take)
            lanes = session_store.fragment_lanes(take)
        except LookupError:
            return []
        k = timeline.frame_index_at(session.frame_numbers, options["start_frame"], props.init_frame)
        found = [] if k is None else marker_slots.empties_showing(take, session, lanes, list(names), k)
        _cache.update(key=key, names=[ob.name if ob is not None else None for ob in found])
    obs = [context.scene.objects.get(n) for n in _cache["names"] if n]
    return [ob for ob in obs if ob is not None and ob.visible_get()]


def _invented_objects(context):
    take = context.scene.ropemocap.take
    if not tags.is_take(take):
        return []
    return [ob for ob in context.visible_objects
            if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take and ob.get("ropemocap_invented")]


def draw_lines():
    import gpu
    from gpu_extras.batch import batch_for_shader

    context = bpy.context
    obs = _marker_objects(context)
    shader = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
    region = context.region
    shader.uniform_float("viewportSize", (region.width, region.height))
    shader.uniform_float("lineWidth", 2.0)
    gpu.state.blend_set('ALPHA')
    if len(obs) >= 2:
        coords = [ob.matrix_world.translation[:] for ob in obs]
        batch = batch_for_shader(shader, 'LINE_STRIP', {"pos": coords})
        shader.uniform_float("color", (1.0, 0.8, 0.1, 0.9))
        batch.draw(shader)
    import math
    ring = [(math.cos(a * math.tau / 16), math.sin(a * math.tau / 16)) for a in range(17)]
    view_inv = context.region_data.view_matrix.inverted().to_3x3()
    shader.uniform_float("color", (1.0, 0.15, 0.1, 1.0))
    for ob in _invented_objects(context):
        centre = ob.matrix_world.translation
        r = max(ob.empty_display_size * 1.6, 0.01)
        pts = [(centre + view_inv @ _v(x * r, y * r))[:] for x, y in ring]
        batch_for_shader(shader, 'LINE_STRIP', {"pos": pts}).draw(shader)
    gpu.state.blend_set('NONE')


def _v(x, y):
    from mathutils import Vector
    return Vector((x, y, 0.0))


def draw_numbers():
    import blf
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    context = bpy.context
    font = 0
    blf.size(font, 14)
    blf.color(font, 1.0, 0.85, 0.2, 1.0)
    for i, ob in enumerate(_marker_objects(context)):
        xy = location_3d_to_region_2d(context.region, context.region_data, ob.matrix_world.translation)
        if xy is None:
            continue
        blf.position(font, xy.x + 8, xy.y + 4, 0)
        blf.draw(font, str(i + 1))


classes = ()


def register_extra():
    if bpy.app.background:
        return
    space = bpy.types.SpaceView3D
    _handles.append(space.draw_handler_add(draw_lines, (), 'WINDOW', 'POST_VIEW'))
    _handles.append(space.draw_handler_add(draw_numbers, (), 'WINDOW', 'POST_PIXEL'))


def unregister_extra():
    while _handles:
        bpy.types.SpaceView3D.draw_handler_remove(_handles.pop(), 'WINDOW')
