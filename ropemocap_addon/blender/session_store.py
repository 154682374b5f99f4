"""Keep an imported session inside the .blend, so tracking never needs the source file.

Where: custom properties (IDProperties) of a Text datablock, one per take.
The arrays are IDProperty *arrays* (float32 points, int32 counts/frame
numbers/fragment IDs), written from numpy in one copy and read back through
the buffer protocol without a copy; the small facts (fps, units, names,
import options) are one JSON string.

Why a Text datablock and IDProperty arrays (checked on 4.2.23 and 5.0.1: a
13-million-float array survives save -> reload bit for bit, ~40 ms to write):

* It is packed into the .blend itself: nothing beside the file to lose when
  the .blend is moved, sent or versioned; undo and save handle it like any data.
* Text datablocks have no Custom Properties panel: Blender's panel calls
  ``to_list()`` on every array it draws, which would freeze the UI on a
  long take if the arrays sat on the Scene, an Object or a Collection.
* Mesh/point-cloud attributes would also work, but a 4-million-vertex mesh
  invites accidental editing and point clouds are experimental in 4.2.

The Text's body says what it is, so a user who finds it in the Text Editor
knows not to delete it (it has a fake user so it is saved while unlinked).
"""

from __future__ import annotations

import json

import bpy
import numpy as np

from ..core.session import Session
from . import tags

#: Bumped when the stored layout changes; load() refuses other versions.
STORE_VERSION = 1

_BODY = (
    "Rope Mocap session data for the take \"{take}\".\n\n"
    "The capture's points are stored in this text's custom properties so tracking\n"
    "works without the source file ({source}).\n"
    "Deleting this text makes the take un-trackable until it is imported again.\n"
)


def save(session: Session, take_collection, options: dict, lanes=None):
    """Store `session` (+ the import `options`, a JSON-able dict) for `take_collection`.

    `lanes`: (T,) int32, the marker empty slot of each fragment (marker_slots);
    default: fragment i has slot i (one empty per fragment).

    Returns the Text datablock; the collection points to it through its
    ``ropemocap_session`` custom property.
    """
    take = take_collection.name
    text = bpy.data.texts.new(f"{take} (Rope Mocap data)")
    text.use_fake_user = True
    text.write(_BODY.format(take=take, source=session.source or "made in memory"))
    text["_points"] = np.ascontiguousarray(session.points, dtype=np.float32).ravel()
    text["_counts"] = session.counts.astype(np.int32)
    text["_frame_numbers"] = session.frame_numbers.astype(np.int32)
    if session.fragment_ids is not None:
        text["_fragment_ids"] = session.fragment_ids.astype(np.int32)
    if lanes is None:
        lanes = np.arange(len(session.fragment_names), dtype=np.int32)
    text["_fragment_lanes"] = np.asarray(lanes, dtype=np.int32)
    facts = {
        "version": STORE_VERSION,
        "fps": float(session.fps),
        "units": session.units,
        "up_axis": session.up_axis,
        "fragment_names": list(session.fragment_names),
        "has_fragment_ids": session.fragment_ids is not None,
        "source": session.source,
        "format": session.format,
        "format_version": session.format_version,
        "metadata": {str(k): str(v) for k, v in session.metadata.items()},
        "warnings": list(session.warnings),
        "options": options,
    }
    text["_facts"] = json.dumps(facts)
    tags.tag(text, "session", take_collection)
    take_collection["ropemocap_session"] = text
    return text


def _array(text, key, dtype):
    # IDPropertyArray exposes the buffer protocol: a zero-copy view, copied once here
    # so the Session owns its memory (the IDProperty may be freed by undo).
    return np.array(np.asarray(text[key]), dtype=dtype)


def find(take_collection):
    """The Text holding `take_collection`'s session, or None."""
    text = take_collection.get("ropemocap_session") if take_collection is not None else None
    return text if isinstance(text, bpy.types.Text) else None


def load(take_collection):
    """(Session, import options dict) stored for `take_collection`.

    Raises LookupError with a message for the user when the data is missing.
    """
    text = find(take_collection)
    name = take_collection.name if take_collection is not None else "(none)"
    if text is None or "_facts" not in text:
        raise LookupError(f"the take '{name}' has no stored session data: import the capture file again")
    facts = json.loads(text["_facts"])
    if facts.get("version") != STORE_VERSION:
        raise LookupError(f"the take '{name}' was stored by another version of Rope Mocap: import it again")
    counts = _array(text, "_counts", np.int64)
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    fragment_ids = _array(text, "_fragment_ids", np.int32) if facts["has_fragment_ids"] else None
    session = Session(
        points=_array(text, "_points", np.float32).reshape(-1, 3),
        offsets=offsets,
        frame_numbers=_array(text, "_frame_numbers", np.int64),
        fps=facts["fps"],
        units=facts["units"],
        up_axis=facts["up_axis"],
        fragment_ids=fragment_ids,
        fragment_names=list(facts["fragment_names"]),
        source=facts["source"],
        format=facts["format"],
        format_version=facts["format_version"],
        metadata=dict(facts["metadata"]),
        warnings=list(facts["warnings"]),
    )
    return session, dict(facts["options"])


def fragment_lanes(take_collection) -> np.ndarray:
    """(T,) int32: the marker empty slot (``ropemocap_lane``) of each fragment of the take."""
    text = find(take_collection)
    if text is None or "_fragment_lanes" not in text:
        raise LookupError(f"the take '{take_collection.name}' has no stored session data: import it again")
    return _array(text, "_fragment_lanes", np.int32)


def options(take_collection) -> dict:
    """Only the import options stored for `take_collection` (cheap: no arrays)."""
    text = find(take_collection)
    if text is None or "_facts" not in text:
        raise LookupError(f"the take '{take_collection.name}' has no stored session data: import it again")
    return dict(json.loads(text["_facts"])["options"])
