"""Regenerate sample_sessions/ deterministically (same seed, same bytes).

    .venv/bin/python tools/make_sample_sessions.py [--out sample_sessions] [--only jump_rope ...]

Writes, per scenario, SCENARIO.csv (Motive 1.23 wide CSV, millimetres),
SCENARIO.truth.npz and SCENARIO.bvh (the character's skeleton; not for the
hybrid), then sample_sessions/README.md with one table row per session. The
hybrid reads tests/data/ezc3d/Vicon.c3d (or $ROPEMOCAP_VICON_C3D) and is
skipped with a message when the file is absent.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ropemocap_addon.core.errors import CommandError  # noqa: E402
from ropemocap_addon.core.formats import write  # noqa: E402
from ropemocap_addon.core.synth import generate, write_bvh  # noqa: E402

#: scenario -> (seconds, fps); None seconds = the scenario's default length
SAMPLES = {
    "jump_rope": (12.0, 120.0),
    "ribbon_swing": (14.0, 120.0),
    "hook_pickup": (14.0, 120.0),
    "whip": (12.0, 120.0),
    "floor_drag": (14.0, 120.0),
    "vicon_hybrid": (None, 100.0),
}
SEED = 0

README_HEAD = """# Sample sessions

Synthetic captures of a person with a rope, with ground truth, made by
`tools/make_sample_sessions.py` (deterministic: seed {seed}; rerun it to regenerate byte for byte):

    .venv/bin/python tools/make_sample_sessions.py

Or one at a time with the CLI: `python -m ropemocap_addon synth SCENARIO OUT.csv [--seed --fps --seconds --units]`.

Per session:
- `SCENARIO.csv`: OptiTrack Motive 1.23 wide CSV, millimetres, Motive's axes (right-handed, Y up, floor at y = 0).
  Every point is an un-indexed "Unlabeled NNNN" fragment (rope and body alike); fragments change at every gap,
  merge and close approach, as a passive optical system's would.
- `SCENARIO.truth.npz`: ground truth, read with `ropemocap_addon.core.synth.Truth.load(path)`: the true position
  of every rope marker at every frame (also when hidden, rope order, marker 0 = the end higher at the idle frame),
  the true identity of every written point (rope marker j, body marker k, ghost), the body markers, the idle
  frame and the rope's fragment names there, the rest spacing, the corruption parameters.
- `SCENARIO.bvh`: the synthetic character's skeleton (metres, Y up, Blender imports it with
  `bpy.ops.import_anim.bvh`; BVH frame 0 lands on Blender frame 1). The body markers are rigidly attached to its
  joints. Not for the hybrid (its body is a real capture).

The idle frame is inside the opening idle stretch (the rope lies or hangs still, clear of the body; every rope
marker is seen there): use it as the tracker's init frame with the names listed.

| scenario | fps | frames | units | idle frame | rope fragments at the idle frame (rope order) |
|---|---|---|---|---|---|
"""

README_TAIL = """
`vicon_hybrid` combines the real body markers of `Vicon.c3d` from pyomeca/ezc3d (MIT licence, which allows
derivatives such as this generated file; copyright the ezc3d authors) with a simulated 1.5 m rope held just
beyond the right index-knuckle marker. The file itself is not in this repository: the generator reads it from
`tests/data/ezc3d/Vicon.c3d` (or `$ROPEMOCAP_VICON_C3D`). The capture starts mid-motion, so its first frame is
held for 0.6 s in front of it (frames 0-59; the file's frames follow from frame 60).
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "sample_sessions"))
    parser.add_argument("--only", nargs="*", choices=list(SAMPLES), help="regenerate only these")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    readme = out / "README.md"
    old_rows = _read_rows(readme)
    for name, (seconds, fps) in SAMPLES.items():
        if args.only and name not in args.only:
            if name in old_rows:
                rows[name] = old_rows[name]
            continue
        t0 = time.perf_counter()
        try:
            session, truth = generate(name, seed=SEED, fps=fps, seconds=seconds, units="mm")
        except CommandError as exc:
            print(f"{name}: skipped ({exc})", file=sys.stderr)
            if name in old_rows:
                rows[name] = old_rows[name]
            continue
        csv_path = out / f"{name}.csv"
        write(session, csv_path, take_name=name)
        truth.save(out / f"{name}.truth.npz")
        if truth.skeleton is not None:
            write_bvh(truth.skeleton, out / f"{name}.bvh")
        names = ", ".join(f"`{n}`" for n in truth.rope_names_at_idle)
        rows[name] = (f"| {name} | {session.fps:g} | {session.n_frames} | {session.units} | {truth.idle_frame} "
                      f"| {names} |")
        size = csv_path.stat().st_size / 1e6
        print(f"{name}: {session.n_frames} frames, {len(session.fragment_names)} fragments, {size:.1f} MB csv, "
              f"{time.perf_counter() - t0:.1f} s")
    readme.write_text(README_HEAD.format(seed=SEED) + "\n".join(rows[n] for n in SAMPLES if n in rows) + "\n"
                      + README_TAIL, encoding="utf-8")
    return 0


def _read_rows(readme: Path) -> dict:
    """Existing table rows by scenario, kept for sessions not regenerated this time."""
    if not readme.is_file():
        return {}
    rows = {}
    for line in readme.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells and cells[0] in SAMPLES:
            rows[cells[0]] = line
    return rows


if __name__ == "__main__":
    sys.exit(main())
