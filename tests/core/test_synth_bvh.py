"""The skeleton BVH: well-formed, and its joints reproduce the body markers they carry."""

import numpy as np
import pytest

from ropemocap_addon.core.synth import simulate_scene, write_bvh
from ropemocap_addon.core.synth.bvh import matrix_to_euler
from ropemocap_addon.core.synth.skeleton import MARKERS, euler


def parse_bvh(text):
    """Tiny independent BVH reader: joints (name, parent, offset, channels) and the motion table."""
    tokens = text.split()
    joints, stack, i = [], [], 0
    assert tokens[0] == "HIERARCHY"
    i = 1
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            joints.append({"name": tokens[i + 1], "parent": stack[-1] if stack else -1, "channels": []})
            pending = len(joints) - 1
            i += 2
        elif tok == "End":
            pending = None
            i += 2
        elif tok == "{":
            stack.append(pending)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            off = np.array([float(v) for v in tokens[i + 1:i + 4]])
            if stack[-1] is not None:
                joints[stack[-1]]["offset"] = off
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            joints[stack[-1]]["channels"] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            raise AssertionError(f"unexpected token {tok!r}")
    assert not stack
    assert tokens[i + 1] == "Frames:" and tokens[i + 3:i + 5] == ["Frame", "Time:"]
    n_frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    values = np.array([float(v) for v in tokens[i + 6:]])
    n_channels = sum(len(j["channels"]) for j in joints)
    assert values.size == n_frames * n_channels
    return joints, frame_time, values.reshape(n_frames, n_channels)


def world_positions(joints, motion):
    """(F, J, 3) joint positions and (F, J, 3, 3) rotations by forward kinematics of the parsed file."""
    f = len(motion)
    pos = np.zeros((f, len(joints), 3))
    rot = np.zeros((f, len(joints), 3, 3))
    col = 0
    for j, joint in enumerate(joints):
        local = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
        translation = np.zeros((f, 3))
        for ch in joint["channels"]:
            v = motion[:, col]
            col += 1
            axis = "XYZ".index(ch[0])
            if ch.endswith("position"):
                translation[:, axis] = v
            else:
                local = local @ euler(ch[0], np.radians(v))
        if joint["parent"] < 0:
            pos[:, j] = joint["offset"] + translation
            rot[:, j] = local
        else:
            p = joint["parent"]
            pos[:, j] = pos[:, p] + rot[:, p] @ joint["offset"]
            rot[:, j] = rot[:, p] @ local
    return pos, rot


@pytest.fixture(scope="module")
def floor_drag_bvh(tmp_path_factory):
    scene, _, fps = simulate_scene("floor_drag", seed=0, seconds=8.0)  # walks and turns: yaw goes past 90 deg
    path = tmp_path_factory.mktemp("bvh") / "floor_drag.bvh"
    write_bvh(scene.skeleton, path)
    return scene, fps, parse_bvh(path.read_text())


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_decomposition_round_trips(order):
    rng = np.random.default_rng(2)
    a = rng.uniform(-3.0, 3.0, (50, 3))
    a[:, 1] = rng.uniform(-1.4, 1.4, 50)  # middle angle away from the lock at +-90 deg
    rot = euler(order, a[:, 0], a[:, 1], a[:, 2])
    back = matrix_to_euler(rot, order)
    np.testing.assert_allclose(euler(order, *back.T), rot, atol=1e-12)


def test_bvh_is_well_formed(floor_drag_bvh):
    scene, fps, (joints, frame_time, motion) = floor_drag_bvh
    assert frame_time == pytest.approx(1 / fps)
    assert len(motion) == scene.skeleton.n_frames
    assert [j["name"] for j in joints] == scene.skeleton.joint_names
    assert joints[0]["channels"][:3] == ["Xposition", "Yposition", "Zposition"]
    assert all(len(j["channels"]) == 3 for j in joints[1:])
    assert scene.skeleton.world()[0][:, 0, 2, 2].min() < -0.1  # cos(yaw) < 0: turned past 90 degrees


def test_bvh_joints_reproduce_the_hand_and_foot_markers(floor_drag_bvh):
    scene, _, (joints, _, motion) = floor_drag_bvh
    pos, rot = world_positions(joints, motion)
    names = [j["name"] for j in joints]
    markers = scene.character
    cn = scene.character_names
    for side in "LR":
        hand = pos[:, names.index(("Left" if side == "L" else "Right") + "Hand")]
        wrist_mid = 0.5 * (markers[:, cn.index(side + "WRA")] + markers[:, cn.index(side + "WRB")])
        np.testing.assert_allclose(hand, wrist_mid, atol=2e-5)  # m; BVH text keeps 6 decimals
    # every marker, rebuilt from the parsed joints and its attachment offset
    for name, joint, offset in MARKERS:
        j = names.index(joint)
        rebuilt = pos[:, j] + rot[:, j] @ np.asarray(offset)
        np.testing.assert_allclose(rebuilt, markers[:, cn.index(name)], atol=5e-5, err_msg=name)


def test_bvh_in_centimetres_scales_lengths_only(tmp_path, floor_drag_bvh):
    scene, _, (joints_m, _, motion_m) = floor_drag_bvh
    write_bvh(scene.skeleton, tmp_path / "cm.bvh", units="cm")
    joints_c, _, motion_c = parse_bvh((tmp_path / "cm.bvh").read_text())
    np.testing.assert_allclose(motion_c[:, :3], motion_m[:, :3] * 100, atol=1e-4)
    np.testing.assert_allclose(motion_c[:, 3:], motion_m[:, 3:], atol=1e-6)
    np.testing.assert_allclose(joints_c[5]["offset"], joints_m[5]["offset"] * 100)
