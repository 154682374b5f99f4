"""The rope past its last markers: an end object at each end, straight on along the rope or in a hand.

Markers rarely sit at the very ends of a rope (the usual marking puts one at
the middle of each equal section, so the ends lie half a spacing past the end
markers; a jump rope's handles are further still). Each end of the rope curve
is therefore hooked to an end object, not to the end marker's trace:

* "<take> Rope End A Direction" (role ``rope_end_direction``) sits on the end
  trace (Copy Location) and points its +Y away from the next trace (Damped
  Track, -Y to it): the direction the rope arrives in at its end.
* "<take> Rope End A" (role ``rope_end``), its child, sits ``extension``
  metres along that +Y (its location Y, driven by the rope object's rope
  length: (rope length - marked length) / 2, never below 0). The rope's end
  thus carries on straight along the rope's last segment, live.

End A is the trace-0 end (the higher end at the init frame), B the last
trace's. When a hand holds an end, recombine.hold_rope_end gives the end
object a "Hold" constraint onto an empty in the hand (a constant offset).
"""

from __future__ import annotations

import bpy

from . import tags

SIDES = ("A", "B")
PROP_LENGTH = "ropemocap_rope_length"  # on the rope object: the whole rope's length, metres
PROP_MARKED = "ropemocap_marked_length"  # on the rope object: the length between the end markers, metres


def end_name(take_name: str, side: str) -> str:
    return f"{take_name} Rope End {side}"


def _empty(name, collection, role, take, display_type, size):
    ob = bpy.data.objects.new(name, None)
    ob.empty_display_type = display_type
    ob.empty_display_size = size
    tags.tag(ob, role, take)
    collection.objects.link(ob)
    return ob


def make_end(take, collection, side: str, end_trace, next_trace, display_size=0.02):
    """The end object of one side of the rope (and its direction object); returns the end object.

    How far past `end_trace` it sits is driven by the rope object's length
    (:func:`drive_extension`, once the rope object exists).
    """
    name = end_name(take.name, side)
    direction = _empty(f"{name} Direction", collection, "rope_end_direction", take, 'SINGLE_ARROW',
                       display_size * 2.5)
    on_trace = direction.constraints.new('COPY_LOCATION')
    on_trace.name = "On End Marker"
    on_trace.target = end_trace
    along = direction.constraints.new('DAMPED_TRACK')
    along.name = "Along Rope"
    along.target = next_trace
    along.track_axis = 'TRACK_NEGATIVE_Y'
    end = _empty(name, collection, "rope_end", take, 'SPHERE', display_size * 0.6)
    end.parent = direction
    end["ropemocap_end"] = SIDES.index(side)
    return end


def drive_extension(end, rope_object):
    """end.location.y = max((rope length - marked length) / 2, 0), live from the rope object
    (which must carry PROP_LENGTH and PROP_MARKED already: see :func:`set_rope_length`)."""
    end.driver_remove("location", 1)
    driver = end.driver_add("location", 1).driver
    driver.type = 'SCRIPTED'
    for var_name, prop in (("length", PROP_LENGTH), ("marked", PROP_MARKED)):
        var = driver.variables.new()
        var.name = var_name
        var.type = 'SINGLE_PROP'
        var.targets[0].id = rope_object
        var.targets[0].data_path = f'["{prop}"]'
    driver.expression = "max((length - marked) / 2, 0)"  # a simple expression: no Python scripts needed


def extension(rope_object) -> float:
    """How far each free end of the rope reaches past its end marker, metres."""
    return max((float(rope_object[PROP_LENGTH]) - float(rope_object[PROP_MARKED])) / 2.0, 0.0)


def set_rope_length(rope_object, length_m: float, marked_m: float) -> None:
    """Store the rope's length and marked length on the rope object (a user can edit the length)."""
    rope_object[PROP_LENGTH] = float(length_m)
    rope_object[PROP_MARKED] = float(marked_m)
    ui = rope_object.id_properties_ui(PROP_LENGTH)
    ui.update(subtype='DISTANCE', min=0.0, soft_max=50.0, precision=3,
              description="The whole rope's length, metres: its ends reach half of what is left past the "
                          "markers' length beyond each end marker")
    rope_object.id_properties_ui(PROP_MARKED).update(
        subtype='DISTANCE', min=0.0, description="The rope's length from end marker to end marker (the "
                                                 "tracker's rest spacing at the init frame), metres")


def end_objects(take) -> list:
    """The take's rope end objects, [A, B] (empty when the rope has none)."""
    ends = [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_end" and tags.take_of(ob) == take]
    return sorted(ends, key=lambda ob: int(ob.get("ropemocap_end", 0)))
