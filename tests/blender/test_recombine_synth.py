"""The synthetic character's own skeleton (core.synth writes it as BVH) imported with Blender's
importer, starting a known number of frames into the take, at the capture's rate and at half
of it: the offset must come out to the frame, each end joint must be matched to a marker
fixed on that same bone, and the residual must be the markers' known distance from the joints.
"""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]


@pytest.fixture(scope="module")
def synth_take():
    from ropemocap_addon.core.synth import generate

    return generate("jump_rope", seed=1, fps=120.0, seconds=3.0, units="mm")


@pytest.mark.parametrize("trim, step", [(23, 1), (14, 2)])
def test_synthetic_skeleton_aligns(tmp_path, synth_take, trim, step):
    import bpy

    from ropemocap_addon.blender import recombine
    from ropemocap_addon.core import units
    from ropemocap_addon.core.synth import skeleton as synth_skeleton
    from ropemocap_addon.core.synth import write_bvh

    session, truth = synth_take
    motion = truth.skeleton
    exported = dataclasses.replace(motion, root_position=motion.root_position[trim::step],
                                   local_rotations=motion.local_rotations[trim::step], fps=motion.fps / step)
    path = tmp_path / "solved.bvh"
    write_bvh(exported, path, units="mm")  # the solver gives the skeleton back in the capture's unit

    bpy.ops.wm.read_homefile(use_empty=True)
    arm, fps = recombine.import_skeleton(bpy.context, path, global_scale=0.001)
    assert fps == pytest.approx(120.0 / step)
    markers = units.file_to_blender(truth.character, truth.units, truth.up_axis)  # (F, 39, 3) metres
    result = recombine.align_skeleton(bpy.context, arm, markers, truth.character_names, capture_fps=120.0,
                                      first_frame=1, skeleton_fps=fps)
    assert result.offset == trim
    assert set(result.joints) == {"LeftHand", "RightHand", "LeftFoot", "RightFoot", "LeftToe", "RightToe"}
    # every end joint found a marker fixed on its own bone; its distance is the marker's rest offset
    placed = {name: (joint, np.array(offset)) for name, joint, offset in synth_skeleton.MARKERS}
    expected = []
    for joint, marker in zip(result.joints, result.matched_markers, strict=True):
        assert placed[marker][0] == joint, (joint, marker)
        expected.append(np.linalg.norm(placed[marker][1]))
    assert result.residual_m == pytest.approx(np.mean(expected), abs=1e-3)
    # the distance stays constant: exactly at the capture rate, up to interpolation between 60 fps keys
    assert result.spread_m < (2e-4 if step == 1 else 3e-3)
