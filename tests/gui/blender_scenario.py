"""The GUI scenario, run by a real Blender window: `blender --python blender_scenario.py -- --work DIR ...`.

A scenario is a generator of steps driven by a Blender timer, so Blender's
event loop keeps running between steps and the real X events that
tests/gui/driver.py sends (splash click, ctrl + right-drag lasso) reach Blender
exactly as an animator's mouse would. A step yields:

- ``Request(action, **fields)``: written to requests/NNN.json; the scenario
  resumes when the driver's ack appears (the ack is sent back into the generator);
- a number: wait that many seconds (UI keeps running);

Checks are recorded with ``check(name, ok, detail)`` and written to
result.json at the end, after which Blender quits. Any exception in a step is
recorded as the run's error (and printed, so it is also in Blender's log).

Scenarios:
- ``empties``: the harness on its own: 10 "rope" empties and 6 "body" empties,
  a real lasso around the rope ones, selection must be exactly those.
- ``addon``: the animator's path through the installed ropemocap extension
  (see scenario_addon).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
import traceback
from pathlib import Path

import bpy
from bpy_extras.view3d_utils import location_3d_to_region_2d
from mathutils import Euler, Quaternion, Vector

sys.path.insert(0, str(Path(__file__).resolve().parent))
import lasso_geometry  # noqa: E402 - lives next to this script, which Blender runs by path

ARGS = None
RESULT: dict = {"checks": [], "timings": {}, "blender_version": bpy.app.version_string}


def check(name: str, ok: bool, detail="") -> bool:
    RESULT["checks"].append({"name": name, "ok": bool(ok), "detail": str(detail)[:2000]})
    print(f"scenario check {'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)
    return bool(ok)


class Request:
    counter = 0

    def __init__(self, action: str, **fields):
        Request.counter += 1
        self.name = f"{Request.counter:03d}.json"
        self.body = {"action": action, **fields}


# --- the view -------------------------------------------------------------------------
def main_view3d():
    """(window, area, region, space, region_3d) of the largest 3D viewport in the first window."""
    window = bpy.context.window_manager.windows[0]
    areas = [a for a in window.screen.areas if a.type == "VIEW_3D"]
    area = max(areas, key=lambda a: a.width * a.height)
    region = next(r for r in area.regions if r.type == "WINDOW")
    space = area.spaces.active
    return window, area, region, space, space.region_3d


#: View rotations for the orthographic axis views (the quaternions Blender's numpad views use).
VIEW_ROTATIONS = {
    "TOP": Quaternion((1, 0, 0, 0)),
    "BOTTOM": Euler((math.pi, 0, 0)).to_quaternion(),
    "FRONT": Euler((math.pi / 2, 0, 0)).to_quaternion(),
    "BACK": Euler((math.pi / 2, 0, math.pi)).to_quaternion(),
    "RIGHT": Euler((math.pi / 2, 0, math.pi / 2)).to_quaternion(),
    "LEFT": Euler((math.pi / 2, 0, -math.pi / 2)).to_quaternion(),
}


def to_window(window, region, p2d):
    """Region pixel (origin bottom left) -> window pixel (origin top left), what X and xdotool use."""
    return (region.x + p2d.x, window.height - (region.y + p2d.y))


def safe_box(region, window):
    """The part of the 3D view where a drag only draws the lasso: clear of the toolbar, gizmos and header.

    Returned in window pixels (x0, y0, x1, y1), origin top left.
    """
    x0, x1 = region.x + 70, region.x + region.width - 110
    top = window.height - (region.y + region.height)
    return (x0, top + 110, x1, top + region.height - 40)


def set_ortho_view(view: str, points: list[Vector], fill: float = 0.55):
    """Orthographic axis view centred on points, zoomed so they span about `fill` of the safe box."""
    window, area, region, space, rv3d = main_view3d()
    rv3d.view_perspective = "ORTHO"
    rv3d.view_rotation = VIEW_ROTATIONS[view]
    centre = sum(points, Vector()) / len(points)
    rv3d.view_location = centre
    rv3d.view_distance = 10.0
    box = safe_box(region, window)
    for _ in range(3):  # ortho extent is linear in view_distance: two corrections converge
        rv3d.update()
        xy = [to_window(window, region, location_3d_to_region_2d(region, rv3d, p)) for p in points]
        span_x = max(x for x, _ in xy) - min(x for x, _ in xy)
        span_y = max(y for _, y in xy) - min(y for _, y in xy)
        scale = max(span_x / (fill * (box[2] - box[0])), span_y / (fill * (box[3] - box[1])), 1e-6)
        rv3d.view_distance *= scale
        # centre the points in the safe box, not the region (the box is off-centre)
        rv3d.update()
    area.tag_redraw()


def project(points: list[Vector]) -> list[tuple[float, float]]:
    window, area, region, space, rv3d = main_view3d()
    rv3d.update()
    out = []
    for p in points:
        p2d = location_3d_to_region_2d(region, rv3d, p)
        out.append(to_window(window, region, p2d) if p2d is not None else (math.nan, math.nan))
    return out


def choose_lasso(inner: list[Vector], outer: list[Vector], views=tuple(VIEW_ROTATIONS), margin: float = 14.0):
    """Pick the axis view and the lassos that split `inner` from `outer` most simply and safely.

    Tries every axis view: one buffered hull where that keeps the outer points out,
    else concave pieces (see lasso_geometry.plan). Prefers fewer lassos, then more
    clearance. Leaves the view set to the winner and returns (view, method,
    polygons in window pixels, clearance in px; negative = some point on the wrong side).
    """
    best, best_key = None, None
    t0 = time.monotonic()
    for view in views:
        set_ortho_view(view, inner + outer)
        method, polys, clear = lasso_geometry.plan(project(inner), project(outer), margin)
        key = (clear >= 2, -len(polys), clear)
        if best_key is None or key > best_key:
            best, best_key = (view, method, polys, clear), key
    set_ortho_view(best[0], inner + outer)
    RESULT["timings"]["choose_lasso_s"] = round(time.monotonic() - t0, 2)
    return best


class Heartbeat:
    """Counts Blender's event-loop iterations into work/heartbeat while real input is being sent.

    A timer with interval 0 runs once per loop iteration, also while a modal
    operator (the lasso) runs; the driver paces its mouse moves on this count.
    """

    def __init__(self, work: Path):
        self.path, self.count, self.running = work / "heartbeat", 0, False

    def _tick(self):
        if not self.running:
            return None
        self.count += 1
        self.path.write_text(str(self.count))
        return 0.0

    def start(self):
        self.running = True
        bpy.app.timers.register(self._tick, first_interval=0.0)

    def stop(self):
        self.running = False


def lasso(polys, screenshot=None):
    """Yield steps that draw one real lasso per polygon (window pixels), largest last.

    The screenshot is taken during the last (largest) one, before the button is released,
    so it shows the lasso being drawn and the earlier lassos' selection.
    """
    polys = sorted(polys, key=lasso_geometry.area)
    beat = Heartbeat(Path(ARGS.work))
    beat.start()
    acks = []
    try:
        for i, poly in enumerate(polys):
            last = i == len(polys) - 1
            acks.append((yield Request("lasso", polygon=poly, screenshot=screenshot if last else None)))
    finally:
        beat.stop()
    stalled = [a.get("detail") for a in acks if not a.get("ok")]
    check("lasso drawn at Blender's pace", not stalled,
          "; ".join(stalled) or f"{len(acks)} lasso(s), {sum(a.get('points', 0) for a in acks)} moves "
                                f"in {sum(a.get('seconds', 0) for a in acks):.1f} s")
    yield 0.5
    return acks


def selected_names() -> set[str]:
    return {o.name for o in bpy.context.view_layer.objects if o.select_get()}


def splash_click_point():
    """A point on the status bar: clicking there closes the splash and does nothing else."""
    window = bpy.context.window_manager.windows[0]
    return {"x": window.width // 2, "y": window.height - 6}


# --- scenarios ----------------------------------------------------------------------------
def scenario_empties():
    """The harness alone: a rope of 10 empties curled 3/4 round a 6-empty body column.

    Every axis view but the top one puts a body empty on the rope's line, and from the
    top the rope's hull holds the body: so the one lasso that works is a concave one
    (lasso_geometry capsules). Then again as two lassos, one per half of the rope,
    which must add up (ctrl + right-drag adds to the selection).
    """
    yield 1.0
    ack = yield Request("find_window")
    check("blender window found on the X screen", ack.get("ok"), ack.get("origin"))
    yield Request("click", button=1, **splash_click_point())
    yield 0.5
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    coll = bpy.context.scene.collection
    rope, body = [], []
    for i in range(10):
        a = 1.5 * math.pi * i / 9
        ob = bpy.data.objects.new(f"rope.{i:02d}", None)
        ob.location = (math.cos(a), math.sin(a), 1.0)
        coll.objects.link(ob)
        rope.append(ob)
    for i in range(6):
        ob = bpy.data.objects.new(f"body.{i:02d}", None)
        ob.location = (0.0, 0.0, 0.4 + 0.3 * i)  # one of them at the rope's height, 1.0 m
        coll.objects.link(ob)
        body.append(ob)
    for ob in rope + body:
        ob.empty_display_size = 0.05
        ob.empty_display_type = "SPHERE"
    bpy.context.view_layer.update()
    rope_xyz = [o.matrix_world.translation.copy() for o in rope]
    body_xyz = [o.matrix_world.translation.copy() for o in body]
    view, method, polys, clearance = choose_lasso(rope_xyz, body_xyz)
    check("an ortho view separates rope and body", clearance >= 2,
          f"{view}, {len(polys)} lasso(s) ({method}), nearest wrong-side margin {clearance:.0f} px")
    check("the lasso has to be concave here", method != "hull", method)
    yield 1.0
    yield Request("screenshot", name="empties_01_before")
    yield from lasso(polys, screenshot="empties_02_lasso")
    got, want = selected_names(), {o.name for o in rope}
    check("real lasso selects exactly the rope empties", got == want,
          f"missing {sorted(want - got)}, extra {sorted(got - want)}")
    yield Request("screenshot", name="empties_03_selected")

    # the same selection from two lassos, one per half of the rope
    window, area, region, space, rv3d = main_view3d()
    box = safe_box(region, window)
    yield Request("move", x=box[0] + 5, y=box[3] - 5)
    yield Request("key", keys=["alt+a"])
    yield 0.5
    check("Alt+A over the view deselects all", not selected_names(), sorted(selected_names()))
    halves = [lasso_geometry.buffered_hull(project(rope_xyz[:5]), 14.0),
              lasso_geometry.buffered_hull(project(rope_xyz[5:]), 14.0)]
    check("each half's hull keeps the body out", lasso_geometry.clearance(halves, project(rope_xyz),
                                                                          project(body_xyz)) >= 2)
    yield from lasso(halves, screenshot="empties_04_second_lasso")
    got = selected_names()
    check("two real lassos add up to the whole rope", got == want,
          f"missing {sorted(want - got)}, extra {sorted(got - want)}")


EXT_MODULE = "bl_ext.user_default.ropemocap"
ROPE_TAB = "Rope Mocap"


def view3d_override():
    window, area, region, space, rv3d = main_view3d()
    return bpy.context.temp_override(window=window, area=area, region=region, screen=window.screen)


def redraw_all():
    """Tag every area for redraw: a button press redraws its region, an operator run from a timer does not."""
    for area in bpy.context.window_manager.windows[0].screen.areas:
        area.tag_redraw()


def role(idb):
    value = idb.get("ropemocap_role")
    return value if isinstance(value, str) else None


def load_truth(session_path: Path) -> dict:
    """{"idle_frame": file frame number, "rope_fragments": [names in rope order]} for the session.

    From the sample generator's SCENARIO.truth.npz (its "facts" JSON: idle_frame,
    rope_names_at_idle) or from make_session.py's SCENARIO.truth.json.
    """
    npz = session_path.with_suffix(".truth.npz")
    if npz.exists():
        import numpy as np

        with np.load(npz, allow_pickle=False) as data:
            facts = json.loads(str(data["facts"]))
        return {"idle_frame": int(facts["idle_frame"]), "rope_fragments": list(facts["rope_names_at_idle"])}
    truth_path = session_path.with_suffix(".truth.json")
    if truth_path.exists():
        return json.loads(truth_path.read_text())
    raise FileNotFoundError(f"no ground truth next to {session_path} ({npz.name} or {truth_path.name})")


def sidebar_region():
    window, area, region, space, rv3d = main_view3d()
    return next(r for r in area.regions if r.type == "UI")


def open_rope_tab():
    """Open the 3D View's sidebar and reach the Rope Mocap tab with real input on its tab strip.

    The tabs are drawn in a strip along the sidebar's right edge; Blender's API does
    not say where each tab is, so: ctrl + wheel over the strip (which steps through
    the tabs), then, if that did not get there, clicks down the strip; after each
    event `Region.active_panel_category` says which tab is open.
    """
    window, area, region, space, rv3d = main_view3d()
    space.show_region_ui = True
    area.tag_redraw()
    yield 0.5
    ui = sidebar_region()
    if not hasattr(ui, "active_panel_category"):
        check("sidebar tab reached by real input", False, "Region.active_panel_category is missing in this Blender")
        return
    strip_x = ui.x + ui.width - 10
    top = window.height - (ui.y + ui.height)
    yield Request("move", x=strip_x, y=top + ui.height // 2)
    for wheel in ["5"] * 6 + ["4"] * 12:  # down through the tabs, then back up
        if ui.active_panel_category == ROPE_TAB:
            break
        yield Request("key", keys=[], wheel=wheel)
        yield 0.3
    for y in range(top + 15, top + min(ui.height, 600), 20):
        if ui.active_panel_category == ROPE_TAB:
            break
        yield Request("click", x=strip_x, y=y)
        yield 0.3
    check("sidebar tab reached by real input", ui.active_panel_category == ROPE_TAB,
          f"active tab {ui.active_panel_category!r}")


def scenario_addon():
    """Import, idle frame, ortho view, real lasso on the rope, Set Rope Markers, Track Rope, results."""
    scene = bpy.context.scene
    session_path = Path(ARGS.session)
    truth = load_truth(session_path)
    yield 1.0
    ack = yield Request("find_window")
    check("blender window found on the X screen", ack.get("ok"), ack.get("origin"))
    yield Request("click", button=1, **splash_click_point())
    yield 0.5
    check("the add-on is enabled", EXT_MODULE in bpy.context.preferences.addons,
          sorted(k for k in bpy.context.preferences.addons.keys() if "ropemocap" in k))
    for ob in list(bpy.data.objects):  # the default cube, light and camera would only be in the way
        bpy.data.objects.remove(ob)

    # 1. import the take (the operator the panel's "Import Session..." button opens)
    t0 = time.monotonic()
    with view3d_override():
        ret = bpy.ops.ropemocap.import_session(filepath=str(session_path))
    RESULT["timings"]["import_s"] = round(time.monotonic() - t0, 2)
    take = scene.ropemocap.take
    check("import_session finished and set the take", ret == {"FINISHED"} and take is not None,
          f"{ret}, take {take.name if take else None}")
    if take is None:
        return
    yield from open_rope_tab()

    # 2. the idle frame, and the rope's fragments visible there (from the ground truth, not the add-on)
    store = sys.modules[EXT_MODULE + ".blender.session_store"]
    session, options = store.load(take)
    idle = int(scene.frame_start + (truth["idle_frame"] - int(session.frame_numbers[0])))
    scene.frame_set(idle)
    markers = [ob for ob in take.all_objects if role(ob) == "marker"]
    visible = [ob for ob in markers if not ob.hide_viewport and ob.visible_get()]
    rope_names = set(truth["rope_fragments"])
    rope = [ob for ob in visible if ob.get("ropemocap_fragment", ob.name) in rope_names]
    body = [ob for ob in visible if ob not in rope]
    check("every rope fragment of the truth is a visible empty at the idle frame",
          len(rope) == len(rope_names) >= 3,
          f"frame {idle}: {len(rope)} of {len(rope_names)} rope, {len(body)} other visible empties of {len(markers)}")

    # 3. a view where the rope is apart from the body; deselect with a real Alt+A over the view
    view, method, polys, clearance = choose_lasso([o.matrix_world.translation.copy() for o in rope],
                                                  [o.matrix_world.translation.copy() for o in body])
    check("an ortho view separates rope and body", clearance >= 2,
          f"{view}, {len(polys)} lasso(s) ({method}), nearest wrong-side margin {clearance:.0f} px")
    window, area, region, space, rv3d = main_view3d()
    box = safe_box(region, window)
    yield Request("move", x=box[0] + 5, y=box[3] - 5)
    yield Request("key", keys=["alt+a"])
    yield 0.5
    check("nothing selected before the lasso", not selected_names(), sorted(selected_names())[:5])
    yield Request("screenshot", name="addon_01_idle_frame")

    # 4. the real lasso
    yield from lasso(polys, screenshot="addon_02_lasso")
    got, want = selected_names(), {o.name for o in rope}
    check("real lasso selects exactly the rope's fragments at the idle frame", got == want,
          f"{len(got)} selected; missing {sorted(want - got)[:6]}, extra {sorted(got - want)[:6]}")

    # 5. the panel's buttons, invoked from this timer (see test_gui_lasso.py for why not clicked)
    with view3d_override():
        ret = bpy.ops.ropemocap.set_rope_markers()
    n_set = len(scene.ropemocap.rope_markers)
    check("Set Rope Markers from Selection stores the lasso's markers", ret == {"FINISHED"} and n_set == len(want),
          f"{ret}, {n_set} stored at frame {scene.ropemocap.init_frame}")
    redraw_all()
    yield 1.0
    yield Request("screenshot", name="addon_03_panel_markers_set")
    scene.ropemocap.rope_radius = 0.012  # the panel's Rope Radius: thick enough to see in the screenshots
    t0 = time.monotonic()
    with view3d_override():
        ret = bpy.ops.ropemocap.track_rope("INVOKE_DEFAULT")
    check("Track Rope starts", ret in ({"RUNNING_MODAL"}, {"FINISHED"}), ret)
    deadline = time.monotonic() + 180
    while scene.ropemocap.tracked_frames == 0 and time.monotonic() < deadline:
        yield 0.25
    RESULT["timings"]["track_s"] = round(time.monotonic() - t0, 2)
    check("Track Rope finished", scene.ropemocap.tracked_frames > 0, scene.ropemocap.last_report)
    yield 1.0

    # the numbers the panel shows (and the screenshots) are those of the tracker run on the same selection,
    # as `python -m ropemocap_addon track` runs it
    track_ops = sys.modules[EXT_MODULE + ".blender.track_ops"]
    build_rope = sys.modules[EXT_MODULE + ".blender.build_rope"]
    job = track_ops.prepare(bpy.context)
    direct = sys.modules[EXT_MODULE + ".core.tracker"].track(job.session, job.selection, job.init_frame_number,
                                                             job.params)
    _percent, longest = build_rope.trace_stats(direct)
    invented = float((direct.rope_status == 1).mean() * 100.0)
    trajectories = len({int(t) for t in direct.point_track if t >= 0})
    props = scene.ropemocap
    check("the panel's numbers are the tracker's on the same selection",
          (f"{props.invented_percent:.1f}", props.longest_gap, props.character_count)
          == (f"{invented:.1f}", int(longest.max(initial=0)), trajectories),
          f"panel {props.invented_percent:.1f}% / gap {props.longest_gap} / {props.character_count} trajectories, "
          f"tracker {invented:.1f}% / gap {int(longest.max(initial=0))} / {trajectories}")

    # Track Rope removes the raw empties (their points stay in the take's session: raw_take.py); the
    # panel's Raw Markers toggle builds them again, for the picture of the rope among them
    check("Track Rope hides the raw take", not any(role(ob) == "marker" for ob in take.all_objects))
    with view3d_override():
        ret = bpy.ops.ropemocap.show_raw_markers(show=True)
    scene.frame_set(idle)
    markers = [ob for ob in take.all_objects if role(ob) == "marker"]
    rope = [ob for ob in markers if not ob.hide_viewport and ob.get("ropemocap_fragment", ob.name) in rope_names]
    check("Raw Markers shows the raw take again", ret == {"FINISHED"} and len(rope) == len(rope_names),
          f"{ret}, {len(rope)} of {len(rope_names)} rope fragments shown at frame {idle}")

    # 6. results: collections, trace empties, curve; the curve moves
    colls = {role(c) for c in bpy.data.collections if c.get("ropemocap_take") == take}
    check("result collections exist", {"rope"} <= colls, sorted(c for c in colls if c))
    traces = [ob for ob in bpy.data.objects if role(ob) == "rope_trace" and ob.get("ropemocap_take") == take]
    curves = [ob for ob in bpy.data.objects if role(ob) == "rope_curve" and ob.get("ropemocap_take") == take]
    check("rope trace empties exist", len(traces) >= 3, len(traces))
    # the rope is a mesh of knots on hooks that the "Rope Mocap Rope" Geometry Nodes modifier draws as a tube
    check("one rope object exists, drawn by its Geometry Nodes",
          len(curves) == 1 and curves[0].type == "MESH" and any(m.type == "NODES" for m in curves[0].modifiers),
          [(c.name, c.type, [m.type for m in c.modifiers]) for c in curves])
    if not curves:
        return
    moving = min(scene.frame_end, idle + int(round(0.75 * scene.render.fps)) + 30)
    a, b = curve_points(curves[0], idle), curve_points(curves[0], moving)
    shift = max((p - q).length for p, q in zip(a, b, strict=True)) if a and len(a) == len(b) else 0.0
    check("rope curve moves between frames", shift > 0.05, f"frames {idle}->{moving}: max point shift {shift:.3f} m")
    scene.frame_set(idle)
    at_idle = [ob.matrix_world.translation.copy() for ob in traces]
    scene.frame_set(moving)
    moved = sum((ob.matrix_world.translation - p).length > 0.05 for ob, p in zip(traces, at_idle, strict=True))
    check("rope trace empties move between frames", moved >= len(traces) // 2,
          f"{moved} of {len(traces)} moved more than 5 cm from frame {idle} to {moving}")

    # the curve runs along the rope: its consecutive points (= its hooked trace empties, in hook
    # order) are no farther apart than neighbouring rope markers are in the truth's rope order
    scene.frame_set(idle)
    hooked = [m.object for m in curves[0].modifiers if m.type == "HOOK" and m.object is not None]
    by_fragment = {ob.get("ropemocap_fragment", ob.name): ob for ob in rope}
    truth_chain = [by_fragment[n] for n in truth["rope_fragments"] if n in by_fragment]
    true_gap = max(((a.matrix_world.translation - b.matrix_world.translation).length
                    for a, b in itertools.pairwise(truth_chain)), default=0.0)
    curve_gap = max(((a.matrix_world.translation - b.matrix_world.translation).length
                     for a, b in itertools.pairwise(hooked)), default=math.inf)
    check("rope curve runs along the rope at the idle frame", curve_gap <= 1.5 * true_gap,
          f"longest curve segment {curve_gap:.3f} m, longest true neighbour spacing {true_gap:.3f} m")

    # 7. the reconstructed rope next to the raw markers, mid-motion, seen from the front and above,
    # at the moving frame where the rope spreads widest in that view
    VIEW_ROTATIONS["OBLIQUE"] = Euler((math.radians(75), 0, math.radians(20))).to_quaternion()
    space.overlay.show_relationship_lines = False  # the hooks' dashed lines would hide the rope
    scene.ropemocap.show_order = False  # the order overlay is for picking; here it would hide the rope
    best_frame, best_spread = moving, -1.0
    for frame in range(idle + 20, scene.frame_end + 1, 8):
        scene.frame_set(frame)
        set_ortho_view("OBLIQUE", [o.matrix_world.translation.copy() for o in markers], fill=0.85)
        xy = project([o.matrix_world.translation.copy() for o in traces])
        spread = (max(x for x, _ in xy) - min(x for x, _ in xy)) * (max(y for _, y in xy) - min(y for _, y in xy))
        if spread > best_spread:
            best_frame, best_spread = frame, spread
    scene.frame_set(best_frame)
    set_ortho_view("OBLIQUE", [o.matrix_world.translation.copy() for o in markers], fill=0.85)
    redraw_all()
    yield 1.0
    yield Request("screenshot", name="addon_04_tracked_rope")

    # 8. a tracker's swap fixed with real clicks, and the gap view (issue 18)
    yield from fix_a_swap(scene, take, idle)


def fix_a_swap(scene, take, idle):
    """Make a known swap in the stored result (two middle traces exchanged from a frame where both are seen),
    select the two traces with a real click and a real shift-click, Swap Traces (invoked, as the panel's
    buttons are), check the traces are the tracker's own again; then the gap view in a Dope Sheet with a
    screenshot, and a real click on a trace's bar that goes to that frame."""
    from dataclasses import replace

    import numpy as np

    ext = sys.modules
    store = ext[EXT_MODULE + ".blender.result_store"]
    session, options = ext[EXT_MODULE + ".blender.session_store"].load(take)
    to_blender = ext[EXT_MODULE + ".blender.import_session"].to_blender
    raw = store.load_result(take, session)
    traces = sorted((ob for ob in bpy.data.objects if role(ob) == "rope_trace" and ob.get("ropemocap_take") == take),
                    key=lambda ob: ob["ropemocap_trace"])
    a, b = len(traces) // 2 - 1, len(traces) // 2
    idle_k = int(idle - scene.frame_start)
    both = (raw.rope_status[:, a] == 0) & (raw.rope_status[:, b] == 0)
    ks = np.flatnonzero(both[idle_k + int(scene.render.fps):]) + idle_k + int(scene.render.fps)
    if not check("a frame where both traces are seen", len(ks), f"traces {a + 1}, {b + 1}"):
        return
    # the longest run of frames where both are seen (a swap the gap view shows), from its tenth frame on
    edges = np.flatnonzero(np.diff(np.r_[0, both.astype(np.int8), 0]))
    runs = [(s, e) for s, e in zip(edges[::2], edges[1::2], strict=True) if s >= ks[0]]
    start, stop = max(runs, key=lambda r: r[1] - r[0])
    k, run_end = int(start + min(10, (stop - start) // 2)), int(stop - 1)
    swapped = [arr.copy() for arr in (raw.rope, raw.rope_status, raw.rope_point_index)]
    for arr in swapped:
        arr[k:, [a, b]] = arr[k:, [b, a]]
    store.save_result(take, replace(raw, rope=swapped[0], rope_status=swapped[1], rope_point_index=swapped[2]))
    with view3d_override():
        bpy.ops.ropemocap.show_raw_markers(show=False)  # only the traces to click on
        bpy.ops.ropemocap.clear_corrections()  # the scene rebuilt from the swapped result
    frame = int(scene.frame_start) + k
    scene.frame_set(frame)
    for ob in bpy.data.objects:  # a click on a trace must pick the trace, not the tube through it (or the light)
        ob.hide_select = role(ob) != "rope_trace"
    window, area, region, space, rv3d = main_view3d()
    pts = [ob.matrix_world.translation.copy() for ob in traces]
    best = None
    for view in VIEW_ROTATIONS:  # the view where the two traces are farthest from every other trace
        set_ortho_view(view, pts, fill=0.8)
        xy = project(pts)
        gap = min(math.dist(xy[i], xy[j]) for i in (a, b) for j in range(len(xy)) if j != i)
        if best is None or gap > best[0]:
            best = (gap, view)
    set_ortho_view(best[1], pts, fill=0.8)
    xy = project(pts)
    check("the two traces are apart on screen", best[0] >= 12, f"{best[1]}: {best[0]:.0f} px")
    box = safe_box(region, window)
    yield Request("move", x=box[0] + 5, y=box[3] - 5)
    yield Request("key", keys=["alt+a"])
    yield 0.3
    want_selected = {traces[a].name, traces[b].name}
    attempts = 0
    while attempts < 3:  # (a shift that reaches Blender after the click makes a plain click: again)
        attempts += 1
        yield Request("click", button=1, x=round(xy[a][0]), y=round(xy[a][1]))
        yield 0.5
        first = selected_names()
        yield Request("click", button=1, x=round(xy[b][0]), y=round(xy[b][1]), modifiers=["shift"])
        yield 0.8
        if selected_names() == want_selected:
            break
    check("a real click selects the first trace", first == {traces[a].name}, sorted(first))
    check("a real click and shift-click select the two traces", selected_names() == want_selected,
          f"{sorted(selected_names())} (attempt {attempts})")
    with view3d_override():
        ret = bpy.ops.ropemocap.swap_traces()
    frames = sorted({k, (k + run_end) // 2, run_end})
    want = to_blender(raw.rope[frames][:, [a, b]], options)
    got = []
    for f in frames:
        scene.frame_set(int(scene.frame_start) + f)
        got.append([traces[a].matrix_world.translation[:], traces[b].matrix_world.translation[:]])
    err = float(np.abs(np.array(got) - want).max())
    check("Swap Traces gives the traces back their own markers", ret == {"FINISHED"} and err < 1e-4,
          f"{ret}, frames {frames}: largest difference {err:.2e} m; {scene.ropemocap.last_report}")

    # the gap view: the big area as a Dope Sheet, the bars along its bottom
    area.ui_type = "DOPESHEET"
    scene.ropemocap.show_gap_view = True
    area.spaces.active.dopesheet.show_only_selected = True  # the rope traces' channels, the bars below them
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob in traces)
    yield 0.5
    dope = next(r for r in area.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=window, area=area, region=dope):
        bpy.ops.action.view_all()
    scene.frame_set(frame)
    area.tag_redraw()
    yield 1.0
    yield Request("screenshot", name="addon_05_gap_view")
    gap_view = ext[EXT_MODULE + ".blender.gap_view"]
    bottom, bar, gap = gap_view.bar_geometry(dope.height, len(traces), bpy.context.preferences.system.ui_scale)
    target = frame + (run_end - k) // 2
    x_reg = dope.view2d.view_to_region(float(target), 0.0, clip=False)[0]
    y_reg = bottom + a * (bar + gap) + bar / 2
    yield Request("click", button=1, x=round(dope.x + x_reg), y=round(window.height - (dope.y + y_reg)))
    yield 0.5
    check("a real click on a trace's bar in the gap view goes to that frame",
          abs(scene.frame_current - target) <= 1 and bpy.context.view_layer.objects.active == traces[a],
          f"frame {scene.frame_current} (clicked {target}), active "
          f"{getattr(bpy.context.view_layer.objects.active, 'name', None)}")
    area.ui_type = "VIEW_3D"


def curve_points(ob, frame):
    """World positions of the evaluated (hooked) curve's vertices at `frame`."""
    bpy.context.scene.frame_set(frame)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    mesh = ev.to_mesh()
    try:
        return [ev.matrix_world @ v.co for v in mesh.vertices]
    finally:
        ev.to_mesh_clear()


SCENARIOS = {"empties": scenario_empties, "addon": scenario_addon}


# --- the timer that runs a scenario ----------------------------------------------------
class Runner:
    def __init__(self, gen, work: Path):
        self.gen, self.work = gen, work
        self.waiting: Request | None = None
        self.send = None
        self.t0 = time.monotonic()

    def tick(self):
        try:
            if self.waiting is not None:
                ack_path = self.work / "acks" / self.waiting.name
                if not ack_path.exists():
                    return 0.05
                self.send = json.loads(ack_path.read_text())
                self.waiting = None
            step = self.gen.send(self.send)
            self.send = None
            if isinstance(step, Request):
                tmp = self.work / "requests" / (step.name + ".tmp")
                tmp.write_text(json.dumps(step.body))
                tmp.rename(self.work / "requests" / step.name)
                self.waiting = step
                return 0.05
            return float(step or 0.01)
        except StopIteration:
            self.finish()
        except Exception:
            RESULT["error"] = traceback.format_exc()[-3000:]
            print("scenario error:\n" + RESULT["error"], flush=True)
            self.finish()
        return None

    def finish(self):
        RESULT["timings"]["scenario_in_blender_s"] = round(time.monotonic() - self.t0, 2)
        tmp = self.work / "result.json.tmp"
        tmp.write_text(json.dumps(RESULT, indent=1))
        tmp.rename(self.work / "result.json")
        bpy.app.timers.register(quit_blender, first_interval=0.5)


def quit_blender():
    with bpy.context.temp_override(window=bpy.context.window_manager.windows[0]):
        bpy.ops.wm.quit_blender()


def main():
    global ARGS
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", required=True)
    ap.add_argument("--scenario", default="addon")
    ap.add_argument("--session", default=None)
    ARGS = ap.parse_args(argv)
    bpy.context.preferences.view.smooth_view = 0  # view changes land at once, not animated
    runner = Runner(SCENARIOS[ARGS.scenario](), Path(ARGS.work))
    bpy.app.timers.register(runner.tick, first_interval=1.0)


main()
