"""Write a SkeletonMotion as a BVH file (what Blender's `import_anim.bvh` reads).

BVH is Y up, like the skeleton. Lengths are written in metres by default
(``units="cm"`` multiplies by 100); angles in degrees. Channel orders: the
root uses ``Zrotation Xrotation Yrotation`` (its big rotation, the heading,
is about Y, kept out of the middle slot where Euler angles lock); the other
joints use ``Zrotation Yrotation Xrotation`` (their twist about the bone, Y,
stays small). A channel list "A B C" means the local rotation matrix
R_A(a) @ R_B(b) @ R_C(c), the usual BVH reading (and Blender's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .skeleton import SkeletonMotion

ROOT_ORDER = "ZXY"
JOINT_ORDER = "ZYX"
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_LENGTH = {"m": 1.0, "cm": 100.0, "mm": 1000.0}


def matrix_to_euler(rot, order: str) -> np.ndarray:
    """(F, 3) angles (radians) with rot = R_order[0](a) @ R_order[1](b) @ R_order[2](c), rot (F, 3, 3).

    For a Tait-Bryan order (i, j, k) with parity s (+1 for cyclic XYZ/YZX/ZXY):
    b = asin(s R[i,k]), a = atan2(-s R[j,k], R[k,k]), c = atan2(-s R[i,j], R[i,i]).
    """
    i, j, k = (_AXIS[a] for a in order)
    s = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    r = np.asarray(rot, dtype=np.float64)
    b = np.arcsin(np.clip(s * r[:, i, k], -1.0, 1.0))
    a = np.arctan2(-s * r[:, j, k], r[:, k, k])
    c = np.arctan2(-s * r[:, i, j], r[:, i, i])
    return np.stack([a, b, c], axis=1)


def write_bvh(motion: SkeletonMotion, path, units: str = "m") -> None:
    """Write `motion` (metres, Y up) to `path` as BVH in `units` ("m", "cm" or "mm")."""
    scale = _LENGTH[units]
    names = list(motion.joint_names)
    children = {i: [] for i in range(len(names))}
    for i, p in enumerate(motion.parents):
        if p >= 0:
            children[int(p)].append(i)
    lines = ["HIERARCHY"]
    order_written = []

    def emit(j, depth):
        pad = "\t" * depth
        root = motion.parents[j] < 0
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {names[j]}")
        lines.append(pad + "{")
        off = motion.offsets[j] * scale
        lines.append(f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        rot_channels = " ".join(f"{a}rotation" for a in (ROOT_ORDER if root else JOINT_ORDER))
        if root:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        order_written.append(j)
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            end = np.asarray(motion.end_sites.get(names[j], (0.0, 0.0, 0.0))) * scale
            lines.append(f"{pad}\tEnd Site")
            lines.append(pad + "\t{")
            lines.append(f"{pad}\t\tOFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            lines.append(pad + "\t}")
        lines.append(pad + "}")

    for r in np.nonzero(np.asarray(motion.parents) < 0)[0]:
        emit(int(r), 0)

    f = motion.n_frames
    columns = [motion.root_position * scale]
    for j in order_written:
        order = ROOT_ORDER if motion.parents[j] < 0 else JOINT_ORDER
        ang = matrix_to_euler(motion.local_rotations[:, j], order)
        # keep each angle continuous over time (a 2 pi jump of the first or last angle is the same rotation)
        ang[:, 0] = np.unwrap(ang[:, 0])
        ang[:, 2] = np.unwrap(ang[:, 2])
        columns.append(np.degrees(ang))
    data = np.concatenate(columns, axis=1)
    lines.append("MOTION")
    lines.append(f"Frames: {f}")
    lines.append(f"Frame Time: {1.0 / motion.fps:.8f}")
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in data.tolist())
    Path(path).write_text("\n".join(lines) + "\n" + body + "\n", encoding="utf-8")
