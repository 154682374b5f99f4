"""The Blender layer: one module per job, registered in one place (registration.MODULES).

- properties.py      scene.ropemocap: the take, the picked rope markers, parameters, results
- import_session.py  File > Import > Rope Mocap Session: a capture file -> a take of animated empties
- track_ops.py       Set Rope Markers / Auto-detect / Track Rope / Jump to Gap / Select Invented Frames
- build_rope.py      "<take> Rope": trace empties (invented frames marked) + a curve hooked to them
- build_character.py "<take> Character": one empty per character trajectory
- panel.py, overlay.py  the 3D View sidebar tab and the order/invented overlay
- anim_keys.py       F-curves and bulk keys on 4.2 (legacy), 4.4+ (slotted actions) and 5.0
- empties.py, marker_slots.py, timeline.py, tags.py, session_store.py  shared helpers
- bench_import.py    `bench import` (import speed vs keyframe_insert)
"""
