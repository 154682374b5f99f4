"""A small jump-rope take for the GUI tier when no bundled sample session is there yet.

`python tests/gui/make_session.py OUT.csv` writes OUT.csv (through the core's own
writer, so the add-on reads it with the core's reader) and OUT.truth.json:
{"idle_frame": file frame number, "rope_fragments": [names], "body_fragments": [names]}.

Geometry (metres, Blender's Z up; the file is Y up like Motive's): hands at x = ±0.25 m, 1.0 m high; a
10-marker "body" column at x = y = 0 from 0.2 m to 1.7 m; a 12-marker rope loop
hanging 0.9 m below the hands, tilted 40° behind the body while idle (frames 0-59),
then turning about the hands' axis at 1 turn/s. Rope markers sit from 12% to 88%
along the loop so none is near a hand. 120 fps, 240 frames.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

FPS = 120.0
N_FRAMES = 240
IDLE_FRAMES = 60
N_ROPE, N_BODY = 12, 10


def make():
    t = np.arange(N_FRAMES) / FPS
    moving = np.clip(t - IDLE_FRAMES / FPS, 0.0, None)
    theta = np.deg2rad(40.0) + 2 * np.pi * moving ** 2 / (moving + 0.25)  # eases into 1 turn/s
    s = np.linspace(0.12, 0.88, N_ROPE)
    along = 0.25 * np.cos(np.pi * s)                      # x along the hands' axis
    sag = 0.9 * np.sin(np.pi * s)                         # distance below the hands' axis
    rope = np.empty((N_FRAMES, N_ROPE, 3))
    rope[:, :, 0] = along
    rope[:, :, 1] = sag[None, :] * np.sin(theta)[:, None]   # + y = behind the body
    rope[:, :, 2] = 1.0 - sag[None, :] * np.cos(theta)[:, None]
    body = np.zeros((N_FRAMES, N_BODY, 3))
    body[:, :, 2] = np.linspace(0.2, 1.7, N_BODY)
    body[:, :, 0] = 0.02 * np.sin(2 * np.pi * 0.5 * t)[:, None]
    dense = np.concatenate([rope, body], axis=1).astype(np.float32)
    rope_names = [f"Unlabeled {2001 + j}" for j in range(N_ROPE)]
    body_names = [f"Unlabeled {1001 + k}" for k in range(N_BODY)]
    return dense, rope_names, body_names


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0])
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from ropemocap_addon.core import formats, units
    from ropemocap_addon.core.session import Session

    dense, rope_names, body_names = make()
    # Written as Motive writes: metres, Y up (the reader turns it back to Blender's Z up).
    file_xyz = units.blender_to_file(dense, "m", "Y").astype(np.float32)
    session = Session.from_dense(file_xyz, names=rope_names + body_names, frame_numbers=np.arange(N_FRAMES),
                                 fps=FPS, units="m", up_axis="Y")
    out.parent.mkdir(parents=True, exist_ok=True)
    formats.write(session, out)
    truth = {"idle_frame": IDLE_FRAMES // 2, "rope_fragments": rope_names, "body_fragments": body_names,
             "source": "tests/gui/make_session.py"}
    out.with_suffix(".truth.json").write_text(json.dumps(truth, indent=1))
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
