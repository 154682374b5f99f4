"""The Blender layer: one module per job, registered in one place (registration.MODULES).

- properties.py      scene.ropemocap: the take, the picked rope markers, parameters, results
- import_session.py  File > Import > Rope Mocap Session: a capture file -> a take of animated empties
- raw_take.py        the raw take's empties, hidden once tracked (the Raw Markers toggle)
- track_ops.py       Set Rope Markers / Track Rope / Jump to Gap / Select Invented Frames
- autodetect_ops.py  Auto-detect Rope (and the frame to pick it at)
- correction_ops.py  Swap Traces / Assign Fragment / Delete Samples / Re-track from Frame, corrections I/O
- result_store.py    the tracker's result and the corrections, stored with the take in the .blend
- gap_view.py        per-trace observed / invented / corrected bars over the Dope Sheet
- build_rope.py      "<take> Rope": trace empties (invented frames marked) + the rope tube (rope_nodes.py,
                     rope_ends.py); build_character.py "<take> Character"; made.py what a build made, so a
                     re-run updates it in place and keeps what the user attached
- recombine.py, recombine_ops.py, pose_sampling.py, hand_holds.py, name_markers.py, long_bvh.py
                     a solved skeleton recombined: aligned, rope ends held, markers named after bones
- export_ops.py, render.py, stage.py  export, preview renders, the camera and light
- panel.py, overlay.py  the 3D View sidebar tab and the order/invented overlay
- batch.py, batch_dask.py  `build` of one take or a folder (Dask); bench_import.py, bench_batch.py benchmarks
- anim_keys.py       F-curves and bulk keys on 4.2 (legacy), 4.4+ (slotted actions) and 5.0
- empties.py, marker_slots.py, timeline.py, tags.py, palette.py, node_math.py, session_store.py  shared helpers
"""
