"""Registration and the UI's wiring: operators, the File ▸ Import entry, the sidebar panels.

Panels cannot be drawn without a window, so their draw() runs on a recording
stand-in for UILayout: every property it shows must exist on the object it
names, and every operator button must be a registered operator.
"""

from __future__ import annotations

import importlib.util

import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import import_session, panel, registration, track_ops

OPERATORS = ["import_session", "set_rope_markers", "select_rope_markers", "auto_detect_rope", "track_rope",
             "jump_to_gap", "select_invented"]


def test_operators_registered_with_register_and_undo():
    for name in OPERATORS:
        rna = getattr(bpy.ops.ropemocap, name).get_rna_type()  # KeyError when not registered
        assert rna.identifier.startswith("ROPEMOCAP_OT_")
    for cls in track_ops.classes + (import_session.ROPEMOCAP_OT_import_session,):
        assert {"REGISTER", "UNDO"} <= set(cls.bl_options), cls.__name__
        assert cls.bl_idname.startswith("ropemocap.") and cls.bl_idname == cls.bl_idname.lower()


def test_import_menu_entry_and_scene_settings():
    draw_funcs = bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert import_session.menu_func_import in draw_funcs
    scene_props = bpy.types.Scene.bl_rna.properties
    assert "ropemocap" in scene_props
    rna = bpy.context.scene.ropemocap.bl_rna.properties
    for name in ("gamma_m", "max_temp_markers", "init_window", "method", "online", "take"):
        assert rna[name].description, f"{name} needs a plain-words description"
    assert "metres" in rna["gamma_m"].description and "frames" in rna["init_window"].description.lower()


class Recorder:
    """Stands in for bpy.types.UILayout: accepts any layout call, records props and operators."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        return self._call(name)

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)

    def _call(self, name):
        def call(*args, **kw):
            if name == "prop":
                self.log["props"].append((args[0], args[1]))
                self.log.setdefault("texts", []).append((kw.get("text"), kw.get("icon")))
            elif name == "label":
                self.log.setdefault("texts", []).append((kw.get("text", args[0] if args else ""), kw.get("icon")))
            elif name == "operator":
                self.log["operators"].append(args[0])
                self.log.setdefault("texts", []).append((kw.get("text"), kw.get("icon")))
                return OpProps()
            elif name == "template_list":
                self.log["props"].append((args[2], args[3]))
            elif name == "panel":
                return Recorder(self.log), Recorder(self.log)
            return Recorder(self.log)
        return call


class OpProps:
    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


@pytest.mark.parametrize("with_results", [False, True])
def test_panels_draw_only_real_properties_and_operators(clean_scene, with_results):
    props = clean_scene.ropemocap
    if with_results:
        item = props.results.add()
        item.name = "Take Rope 01"
        props.rope_markers.add().name = "Unlabeled 1000"
    log = {"props": [], "operators": []}

    class Ctx:
        scene = clean_scene

    for cls in panel.classes:
        if issubclass(cls, bpy.types.Panel):
            fake = type("P", (), {"layout": Recorder(log)})()
            cls.draw(fake, Ctx)
    if with_results:
        panel.ROPEMOCAP_UL_traces.draw_item(None, Ctx, Recorder(log), props, props.results[0], 0, props, "", 0)
        panel.ROPEMOCAP_UL_markers.draw_item(None, Ctx, Recorder(log), props, props.rope_markers[0], 0, props,
                                             "", 0)
    assert log["operators"], "the panels show no buttons"
    for idname in log["operators"]:
        module, name = idname.split(".")
        getattr(getattr(bpy.ops, module), name).get_rna_type()
    for data, name in log["props"]:
        assert name in data.bl_rna.properties, f"panel shows unknown property {name!r}"


def test_unregister_and_register_again():
    registration.unregister()
    with pytest.raises(KeyError):
        bpy.ops.ropemocap.track_rope.get_rna_type()
    assert not hasattr(bpy.types.Scene, "ropemocap")
    registration.register()
    bpy.ops.ropemocap.track_rope.get_rna_type()
    assert hasattr(bpy.types.Scene, "ropemocap")


def test_overlay_finds_the_picked_markers_in_rope_order(clean_scene):
    from rope_scene import N_ROPE, make_session

    from ropemocap_addon.blender import overlay

    session, _rope, names = make_session()
    import_session.build_take(bpy.context, session, "Overlay")
    clean_scene.frame_set(11)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in names[::-1])
    bpy.ops.ropemocap.set_rope_markers()
    found = overlay._marker_objects(bpy.context)
    assert [ob["ropemocap_fragment"] for ob in found] == names and len(found) == N_ROPE
    clean_scene.ropemocap.show_order = False
    assert overlay._marker_objects(bpy.context) == []


def test_import_options_side_panel_shows_real_options():
    log = {"props": [], "operators": []}
    fake = type("Op", (), {"layout": Recorder(log)})()
    import_session.ROPEMOCAP_OT_import_session.draw(fake, None)
    shown = [name for _data, name in log["props"]]
    rna = bpy.ops.ropemocap.import_session.get_rna_type().properties
    assert shown and all(name in rna for name in shown)
    for option in ("units_override", "global_scale", "up_axis_override", "set_scene_fps", "set_frame_range",
                   "start_frame", "display_type", "display_size", "marker_empties"):
        assert option in shown, option


def test_import_browser_offers_every_reader_the_add_on_has():
    glob = bpy.ops.ropemocap.import_session.get_rna_type().properties["filter_glob"].default
    assert set(glob.split(";")) == {"*.csv", "*.c3d", "*.tsv", "*.trc"}
    assert import_session.ROPEMOCAP_FH_import_session.bl_file_extensions == ".csv;.c3d;.tsv;.trc"


def _tracked_take_with_a_skeleton(scene):
    """A tracked rope_scene take, plus a stand-in skeleton carrying long values (what the panels show)."""
    from rope_scene import make_session

    from ropemocap_addon.blender import recombine, tags

    session, _rope, names = make_session()
    take = import_session.build_take(bpy.context, session, "A Rather Long Take Name 2026-12-17")
    scene.frame_set(11)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in names)
    bpy.ops.ropemocap.set_rope_markers()
    bpy.ops.ropemocap.track_rope()
    props = scene.ropemocap
    props.tracked_frames, props.invented_percent, props.longest_gap = 72000, 100.0, 71999
    props.character_count, props.noise_points = 1234, 123456
    take["ropemocap_fragments"], take["ropemocap_frames"], take["ropemocap_fps"] = 71830, 72000, 119.88
    arm = bpy.data.objects.new(f"{take.name} Skeleton", bpy.data.armatures.new("skeleton"))
    scene.collection.objects.link(arm)
    tags.tag(arm, "skeleton", take)
    arm[recombine.PROP_RESIDUAL], arm[recombine.PROP_SPREAD], arm[recombine.PROP_OFFSET] = 0.1234, 0.0567, -1234.5
    arm[recombine.PROP_RATE] = 119.88
    arm[recombine.PROP_HOLDS] = f"{take.name} Rope 01 -> RightHandThumb1 (100%); {take.name} Rope 08 -> LeftHand (61%)"
    return take


@pytest.mark.parametrize("auto_detect", [False, True])
def test_no_label_is_cut_off_at_the_default_sidebar_width(clean_scene, auto_detect):
    """Every text the sidebar's panels draw, at its longest (long take names, five-digit frames and counts),
    fits the width Blender gives a label in its default sidebar (measured in the UI font)."""
    import blf

    from ropemocap_addon.blender import recombine_ops

    _tracked_take_with_a_skeleton(clean_scene)
    props = clean_scene.ropemocap
    props.init_frame = 71999
    if auto_detect:
        props.selection_mode = "AUTO"
    log = {"props": [], "operators": []}

    class Ctx:
        scene = clean_scene
        view_layer = bpy.context.view_layer

    for cls in panel.classes + (recombine_ops.ROPEMOCAP_PT_recombine,):
        if issubclass(cls, bpy.types.Panel):
            cls.draw(type("P", (), {"layout": Recorder(log)})(), Ctx)
    for item in props.results:
        panel.ROPEMOCAP_UL_traces.draw_item(None, Ctx, Recorder(log), props, item, 0, props, "", 0)
    for i, item in enumerate(props.rope_markers):
        panel.ROPEMOCAP_UL_markers.draw_item(None, Ctx, Recorder(log), props, item, 0, props, "", i)
    blf.size(0, 11)  # Blender's UI font at scale 1
    shown = [(text, icon) for text, icon in log["texts"] if text]
    assert len(shown) > 20
    too_long = [text for text, icon in shown
                if blf.dimensions(0, text)[0] + (20 if icon else 0) > panel.LABEL_WIDTH_PX]
    assert not too_long, too_long
