"""A simple human skeleton: joint hierarchy, forward kinematics, two-bone IK, body markers.

Metres, right-handed, **Y up**, the character faces +Z at zero yaw, so its
left is +X. Every joint's rest frame is aligned with the world axes (the rest
pose stands upright with the arms hanging down), as in a BVH file whose
OFFSETs are the rest bone vectors.

Body markers are rigidly attached: marker k sits at ``offset_k`` in the rest
frame of joint ``joint_k``, so its world position is
``p_joint + R_joint_world @ offset_k`` at every frame. The BVH written from the
same motion (``bvh.write_bvh``) therefore reproduces the markers exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: (name, parent name, rest offset from the parent joint in metres)
JOINTS = [
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("Spine", "Hips", (0.0, 0.10, 0.0)),
    ("Chest", "Spine", (0.0, 0.17, 0.0)),
    ("Neck", "Chest", (0.0, 0.23, 0.0)),
    ("Head", "Neck", (0.0, 0.09, 0.0)),
    ("LeftShoulder", "Chest", (0.03, 0.17, 0.0)),
    ("LeftArm", "LeftShoulder", (0.15, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (0.0, -0.29, 0.0)),
    ("LeftHand", "LeftForeArm", (0.0, -0.26, 0.0)),
    ("RightShoulder", "Chest", (-0.03, 0.17, 0.0)),
    ("RightArm", "RightShoulder", (-0.15, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (0.0, -0.29, 0.0)),
    ("RightHand", "RightForeArm", (0.0, -0.26, 0.0)),
    ("LeftUpLeg", "Hips", (0.09, -0.07, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.42, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -0.41, 0.0)),
    ("LeftToe", "LeftFoot", (0.0, -0.06, 0.13)),
    ("RightUpLeg", "Hips", (-0.09, -0.07, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -0.42, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -0.41, 0.0)),
    ("RightToe", "RightFoot", (0.0, -0.06, 0.13)),
]
#: BVH "End Site" offsets of the leaf joints (metres)
END_SITES = {
    "Head": (0.0, 0.17, 0.0),
    "LeftHand": (0.0, -0.17, 0.0),
    "RightHand": (0.0, -0.17, 0.0),
    "LeftToe": (0.0, 0.0, 0.05),
    "RightToe": (0.0, 0.0, 0.05),
}
#: height of the Hips joint standing upright (m); the legs reach the floor from here
HIPS_HEIGHT_M = 0.98
ANKLE_HEIGHT_M = HIPS_HEIGHT_M - 0.07 - 0.42 - 0.41

#: Body markers: (name, joint, offset in that joint's rest frame, metres). 39 markers.
MARKERS = [
    ("LFHD", "Head", (0.07, 0.09, 0.08)), ("RFHD", "Head", (-0.07, 0.09, 0.08)),
    ("LBHD", "Head", (0.07, 0.10, -0.07)), ("RBHD", "Head", (-0.07, 0.10, -0.07)),
    ("C7", "Neck", (0.0, 0.02, -0.08)), ("T10", "Spine", (0.0, 0.05, -0.12)),
    ("CLAV", "Chest", (0.0, 0.20, 0.09)), ("STRN", "Chest", (0.0, 0.05, 0.12)),
    ("RBAK", "Chest", (-0.08, 0.10, -0.12)),
    ("LSHO", "LeftArm", (0.0, 0.05, 0.0)), ("RSHO", "RightArm", (0.0, 0.05, 0.0)),
    ("LUPA", "LeftArm", (0.05, -0.15, -0.02)), ("RUPA", "RightArm", (-0.05, -0.12, -0.02)),
    ("LELB", "LeftForeArm", (0.0, 0.0, -0.045)), ("RELB", "RightForeArm", (0.0, 0.0, -0.045)),
    ("LFRM", "LeftForeArm", (0.04, -0.13, 0.0)), ("RFRM", "RightForeArm", (-0.04, -0.15, 0.0)),
    ("LWRA", "LeftHand", (0.0, 0.0, 0.03)), ("LWRB", "LeftHand", (0.0, 0.0, -0.03)),
    ("RWRA", "RightHand", (0.0, 0.0, 0.03)), ("RWRB", "RightHand", (0.0, 0.0, -0.03)),
    ("LFIN", "LeftHand", (0.035, -0.08, 0.0)), ("RFIN", "RightHand", (-0.035, -0.08, 0.0)),
    ("LASI", "Hips", (0.11, 0.0, 0.09)), ("RASI", "Hips", (-0.11, 0.0, 0.09)),
    ("LPSI", "Hips", (0.05, 0.02, -0.10)), ("RPSI", "Hips", (-0.05, 0.02, -0.10)),
    ("LTHI", "LeftUpLeg", (0.07, -0.22, 0.02)), ("RTHI", "RightUpLeg", (-0.07, -0.18, 0.02)),
    ("LKNE", "LeftLeg", (0.05, 0.0, 0.0)), ("RKNE", "RightLeg", (-0.05, 0.0, 0.0)),
    ("LTIB", "LeftLeg", (0.05, -0.20, 0.02)), ("RTIB", "RightLeg", (-0.05, -0.24, 0.02)),
    ("LANK", "LeftFoot", (0.04, 0.0, 0.0)), ("RANK", "RightFoot", (-0.04, 0.0, 0.0)),
    ("LHEE", "LeftFoot", (0.0, -0.03, -0.06)), ("RHEE", "RightFoot", (0.0, -0.03, -0.06)),
    ("LTOE", "LeftToe", (0.0, 0.02, 0.02)), ("RTOE", "RightToe", (0.0, 0.02, 0.02)),
]

#: Where a hand holds the rope, in the hand joint's rest frame (m): in the fist, palm side,
#: about 4 cm from the hand marker (L/RFIN) so rope end and hand marker are close but distinct.
GRIP_OFFSETS = {"LeftHand": (-0.005, -0.09, 0.01), "RightHand": (0.005, -0.09, 0.01)}

#: Occluder spheres for camera visibility: (joint, child joint or None, radius m, count).
#: `count` spheres are spaced along the bone from the joint to its child (or sit at the joint).
_OCCLUDERS = [
    ("Hips", "Spine", 0.14, 2), ("Spine", "Chest", 0.14, 2), ("Chest", "Neck", 0.14, 3),
    ("LeftArm", "LeftForeArm", 0.05, 3), ("RightArm", "RightForeArm", 0.05, 3),
    ("LeftForeArm", "LeftHand", 0.04, 3), ("RightForeArm", "RightHand", 0.04, 3),
    ("LeftUpLeg", "LeftLeg", 0.08, 3), ("RightUpLeg", "RightLeg", 0.08, 3),
    ("LeftLeg", "LeftFoot", 0.06, 3), ("RightLeg", "RightFoot", 0.06, 3),
    ("LeftFoot", "LeftToe", 0.05, 2), ("RightFoot", "RightToe", 0.05, 2),
]
_OCCLUDER_POINTS = [  # (joint, offset in its rest frame, radius)
    ("Head", (0.0, 0.09, 0.01), 0.11),
    ("LeftHand", (0.0, -0.07, 0.0), 0.05),
    ("RightHand", (0.0, -0.07, 0.0), 0.05),
]

JOINT_NAMES = [j[0] for j in JOINTS]
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
PARENTS = np.array([-1 if p is None else JOINT_INDEX[p] for _, p, _ in JOINTS], dtype=np.int64)
OFFSETS = np.array([o for _, _, o in JOINTS], dtype=np.float64)


@dataclass
class SkeletonMotion:
    """Joint hierarchy and its motion. J joints, F frames; metres, Y up.

    Local rotation of joint j maps its rest frame into its parent's frame:
    ``R_world[j] = R_world[parent] @ local_rotations[:, j]`` and
    ``p_world[j] = p_world[parent] + R_world[parent] @ offsets[j]``; the root's
    world position is ``root_position`` (its offset is zero).
    """

    joint_names: list
    #: (J,) int64, parent index, -1 for the root; parents come before children
    parents: np.ndarray
    #: (J, 3) float64 rest offsets from the parent (m)
    offsets: np.ndarray
    #: (F, 3) float64 root (Hips) world position (m)
    root_position: np.ndarray
    #: (F, J, 3, 3) float64 local rotation matrices
    local_rotations: np.ndarray
    fps: float
    #: leaf joint name -> (3,) End Site offset (m)
    end_sites: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.root_position)

    def world(self):
        """World rotations (F, J, 3, 3) and joint positions (F, J, 3)."""
        f, j = self.local_rotations.shape[:2]
        rot = np.empty((f, j, 3, 3))
        pos = np.empty((f, j, 3))
        for k in range(j):
            p = self.parents[k]
            if p < 0:
                rot[:, k] = self.local_rotations[:, k]
                pos[:, k] = self.root_position + self.offsets[k]
            else:
                rot[:, k] = rot[:, p] @ self.local_rotations[:, k]
                pos[:, k] = pos[:, p] + rot[:, p] @ self.offsets[k]
        return rot, pos


def attach(world_rot, world_pos, joint: str, offset) -> np.ndarray:
    """(F, 3) world path of a point fixed at `offset` (m) in `joint`'s rest frame."""
    j = JOINT_INDEX[joint]
    return world_pos[:, j] + world_rot[:, j] @ np.asarray(offset, dtype=np.float64)


def place_markers(world_rot, world_pos):
    """(F, K, 3) body marker positions (m) and their K names, from the joints' world motion."""
    out = np.stack([attach(world_rot, world_pos, joint, off) for _, joint, off in MARKERS], axis=1)
    return out, [m[0] for m in MARKERS]


def occluder_spheres(world_pos, world_rot):
    """Spheres approximating the body: centres (F, S, 3) and radii (S,), metres."""
    centres, radii = [], []
    for joint, child, radius, count in _OCCLUDERS:
        a = world_pos[:, JOINT_INDEX[joint]]
        b = world_pos[:, JOINT_INDEX[child]]
        for u in (np.arange(count) + 0.5) / count:
            centres.append(a + (b - a) * u)
            radii.append(radius)
    for joint, off, radius in _OCCLUDER_POINTS:
        centres.append(attach(world_rot, world_pos, joint, off))
        radii.append(radius)
    return np.stack(centres, axis=1), np.array(radii)


def solid_spheres() -> np.ndarray:
    """(S,) bool: which occluder spheres the rope collides with (torso and head; the limbs are left
    out so a hand can hold the rope and a mistimed jump does not snag it)."""
    solid = []
    for joint, _child, _radius, count in _OCCLUDERS:
        solid += [joint in ("Hips", "Spine", "Chest")] * count
    solid += [joint == "Head" for joint, _off, _radius in _OCCLUDER_POINTS]
    return np.array(solid)


# --- rotations ---------------------------------------------------------------------------------

def axis_rotation(axis: int, angle) -> np.ndarray:
    """(F, 3, 3) right-handed rotations by `angle` (F,) radians about axis 0, 1 or 2."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler(order: str, *angles) -> np.ndarray:
    """(F, 3, 3) = R_a(angle_a) @ R_b(angle_b) @ R_c(angle_c) for order "XYZ"-like, radians."""
    out = None
    for axis_name, angle in zip(order, angles, strict=True):
        r = axis_rotation("XYZ".index(axis_name), angle)
        out = r if out is None else out @ r
    return out


def frame_from_axes(bone_dir, hinge) -> np.ndarray:
    """(F, 3, 3) rotation taking the rest bone direction -Y to `bone_dir` and +X to the
    part of `hinge` orthogonal to it (both (F, 3), need not be unit)."""
    y = -_unit(bone_dir)
    x = hinge - np.einsum("fi,fi->f", hinge, y)[:, None] * y
    x = _unit(x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def two_bone_ik(root, target, upper: float, lower: float, pole):
    """Middle-joint position of a two-bone chain reaching from `root` towards `target`.

    All (F, 3), metres; the middle joint bends towards `pole` (a direction). A target
    out of reach is approached along the straight line (the chain stays 0.1% short
    of straight, so the hinge axis stays defined).
    """
    d = target - root
    dist = np.linalg.norm(d, axis=1)
    dist_c = np.clip(dist, abs(upper - lower) + 1e-6, (upper + lower) * 0.999)
    u = d / np.maximum(dist, 1e-12)[:, None]
    along = (upper**2 - lower**2 + dist_c**2) / (2 * dist_c)
    h = np.sqrt(np.maximum(upper**2 - along**2, 0.0))
    q = pole - np.einsum("fi,fi->f", pole, u)[:, None] * u
    q = _unit(q)
    return root + u * along[:, None] + q * h[:, None]


# --- building a motion ----------------------------------------------------------------------------

@dataclass
class BodyPlan:
    """What a scenario specifies per frame (F frames); the rest follows by FK and IK.

    Root and torso by angles; the hands' wrist (Hand joint) positions and the ankles by
    world targets; elbows and knees bend towards pole directions. Angles in radians.
    """

    root_position: np.ndarray          # (F, 3) Hips world position
    yaw: np.ndarray                    # (F,) body heading about +Y (0 faces +Z)
    spine_flex: np.ndarray             # (F,) forward lean split over Spine and Chest (+ leans forward)
    wrist_targets: dict                # "Left"/"Right" -> (F, 3) world target of the Hand joint
    elbow_poles: dict                  # "Left"/"Right" -> (F, 3) world direction the elbow points to
    ankle_targets: dict                # "Left"/"Right" -> (F, 3) world target of the Foot joint
    hand_flex: dict = field(default_factory=dict)  # "Left"/"Right" -> (F,) wrist flexion (+ palm-ward)
    head_pitch: np.ndarray | None = None           # (F,) nod (+ looks down)


def build_motion(plan: BodyPlan, fps: float) -> SkeletonMotion:
    """Solve a BodyPlan into local joint rotations (FK for the torso, IK for limbs)."""
    f = len(plan.root_position)
    n_joints = len(JOINTS)
    local = np.broadcast_to(np.eye(3), (f, n_joints, 3, 3)).copy()
    world_rot = np.empty((f, n_joints, 3, 3))
    world_pos = np.empty((f, n_joints, 3))

    def set_world(k, rot):
        p = PARENTS[k]
        world_rot[:, k] = rot
        local[:, k] = np.swapaxes(world_rot[:, p], 1, 2) @ rot if p >= 0 else rot

    def fk(k):
        p = PARENTS[k]
        if p < 0:
            world_rot[:, k] = local[:, k]
            world_pos[:, k] = plan.root_position
        else:
            world_rot[:, k] = world_rot[:, p] @ local[:, k]
            world_pos[:, k] = world_pos[:, p] + world_rot[:, p] @ OFFSETS[k]

    # torso: yaw at the root, forward lean (negative rotation about X leans +Z-ward) split in two
    local[:, JOINT_INDEX["Hips"]] = axis_rotation(1, plan.yaw)
    lean = axis_rotation(0, 0.5 * plan.spine_flex)
    local[:, JOINT_INDEX["Spine"]] = lean
    local[:, JOINT_INDEX["Chest"]] = lean
    if plan.head_pitch is not None:
        local[:, JOINT_INDEX["Neck"]] = axis_rotation(0, 0.5 * plan.head_pitch)
    for k in range(JOINT_INDEX["LeftShoulder"]):
        fk(k)

    for side in ("Left", "Right"):
        sh, arm, fore, hand = (JOINT_INDEX[side + n] for n in ("Shoulder", "Arm", "ForeArm", "Hand"))
        fk(sh)
        fk(arm)
        s = world_pos[:, arm]
        upper = np.linalg.norm(OFFSETS[fore])
        lower = np.linalg.norm(OFFSETS[hand])
        target = plan.wrist_targets[side]
        elbow = two_bone_ik(s, target, upper, lower, plan.elbow_poles[side])
        wrist = elbow + lower * _unit(target - elbow)
        # hinge axis: (forearm x upper-arm), +X in the rest pose when the elbow bends forward
        hinge = np.cross(_unit(wrist - elbow), _unit(elbow - s))
        set_world(arm, frame_from_axes(elbow - s, hinge))
        world_pos[:, fore] = world_pos[:, arm] + world_rot[:, arm] @ OFFSETS[fore]
        set_world(fore, frame_from_axes(wrist - elbow, hinge))
        world_pos[:, hand] = world_pos[:, fore] + world_rot[:, fore] @ OFFSETS[hand]
        flex = plan.hand_flex.get(side)
        if flex is not None:
            local[:, hand] = axis_rotation(0, -flex)
        fk(hand)

    heading = axis_rotation(1, plan.yaw)
    for side in ("Left", "Right"):
        up, leg, foot, toe = (JOINT_INDEX[side + n] for n in ("UpLeg", "Leg", "Foot", "Toe"))
        fk(up)
        hip = world_pos[:, up]
        upper = np.linalg.norm(OFFSETS[leg])
        lower = np.linalg.norm(OFFSETS[foot])
        target = plan.ankle_targets[side]
        forward = heading @ np.array([0.0, 0.0, 1.0])
        knee = two_bone_ik(hip, target, upper, lower, forward)
        ankle = knee + lower * _unit(target - knee)
        # hinge for the knee is -X-ish (the shank bends backwards), keep +X as "right-hand side" of the
        # leg plane so the thigh's rest frame is the identity when standing straight
        side_axis = heading @ np.array([1.0, 0.0, 0.0])
        set_world(up, frame_from_axes(knee - hip, side_axis))
        world_pos[:, leg] = world_pos[:, up] + world_rot[:, up] @ OFFSETS[leg]
        set_world(leg, frame_from_axes(ankle - knee, side_axis))
        world_pos[:, foot] = world_pos[:, leg] + world_rot[:, leg] @ OFFSETS[foot]
        set_world(foot, heading)  # feet flat, pointing where the body faces
        fk(toe)

    return SkeletonMotion(joint_names=list(JOINT_NAMES), parents=PARENTS.copy(), offsets=OFFSETS.copy(),
                          root_position=np.array(plan.root_position, dtype=np.float64),
                          local_rotations=local, fps=float(fps),
                          end_sites={k: np.array(v) for k, v in END_SITES.items()})
