"""`convert IN OUT`: read any supported capture file, write it in the format of OUT's extension."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import CommandError

#: OUT extensions and what they become.
OUTPUTS = {".csv": "Motive 1.23 wide CSV (or --long: frame,time,x,y,z,name)", ".c3d": "C3D", ".trc": "TRC"}


def add_arguments(parser):
    parser.add_argument("input", help="capture file to read (format detected from its content)")
    parser.add_argument("output", help="file to write: " + "; ".join(f"{k} = {v}" for k, v in OUTPUTS.items()))
    parser.add_argument("--long", action="store_true", help="with a .csv OUT: one point per row instead of "
                                                            "Motive's wide layout")
    parser.add_argument("--include-asset-markers", action="store_true",
                        help="Motive input: also read Rigid Body Marker and Bone Marker columns")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.add_argument("--keep-axes", action="store_true",
                        help="write coordinates in the input's axes even when OUT's format is Y-up by convention "
                             "(Motive CSV, TRC); by default a Z-up input is rotated to Y-up for those")


#: Output formats whose files do not say which axis is up: readers assume Y (Motive, OpenSim).
Y_UP_OUTPUTS = {".csv", ".trc"}


def to_y_up(session):
    """A copy of `session` rotated (right-handed, no scaling) so that its up axis is Y."""
    import dataclasses

    from ..units import blender_to_file, file_to_blender

    z_up = file_to_blender(session.points, session.units, session.up_axis, scale=1.0)
    points = blender_to_file(z_up, session.units, "Y", scale=1.0)
    return dataclasses.replace(session, points=points, up_axis="Y",
                               warnings=list(session.warnings))


def run(args) -> int:
    from .. import formats

    out = Path(args.output)
    ext = out.suffix.lower()
    if ext not in OUTPUTS:
        raise CommandError(f"cannot write {args.output!r}: the extension must be one of {', '.join(OUTPUTS)}")
    if args.long and ext != ".csv":
        raise CommandError("--long only applies to a .csv output")
    if out.exists() and not args.force:
        raise CommandError(f"{args.output} exists: pass --force to overwrite it")
    if out.resolve() == Path(args.input).resolve():
        raise CommandError("input and output are the same file")
    if not out.parent.is_dir():
        raise CommandError(f"folder {str(out.parent)!r} does not exist")
    session = formats.read(args.input, include_asset_markers=args.include_asset_markers)
    if ext in Y_UP_OUTPUTS and not args.long and session.up_axis != "Y" and not args.keep_axes:
        print(f"note: {args.input} is {session.up_axis}-up; rotated to Y-up for {ext} (use --keep-axes to "
              "write the input's axes)", file=sys.stderr)
        session = to_y_up(session)
    try:  # all or nothing: a temporary file beside OUT, renamed onto it when whole (also with --force)
        formats.write(session, out, csv_layout="long" if args.long else "motive")
    except ValueError as exc:
        raise CommandError(f"cannot write {args.output}: {exc}") from None
    except OSError as exc:
        raise CommandError(f"cannot write {args.output}: {exc.strerror}") from None
    for w in session.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out} ({session.n_frames} frames, {session.n_points} points, {session.units}, "
          f"{session.fps:g} fps)")
    return 0
