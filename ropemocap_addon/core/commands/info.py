"""`info FILE`: what a capture file holds (format, rate, frames, units, points per frame, fragments)."""

from __future__ import annotations

import json

from ..errors import CommandError


def add_arguments(parser):
    parser.add_argument("file", help="capture file (Motive/Vicon CSV, Qualisys TSV, TRC, C3D, long CSV)")
    parser.add_argument("--json", action="store_true", help="print the facts as one JSON object")
    parser.add_argument("--include-asset-markers", action="store_true",
                        help="Motive: also read Rigid Body Marker and Bone Marker columns")


def describe(session) -> dict:
    """The facts `info` prints (plain Python types)."""
    facts = session.summary()
    facts["take_name"] = session.metadata.get("Take Name", "")
    return facts


def run(args) -> int:
    from .. import formats

    try:
        session = formats.read(args.file, include_asset_markers=args.include_asset_markers)
    except FileNotFoundError:  # pragma: no cover - readers turn this into ReadError
        raise CommandError(f"{args.file}: no such file") from None
    facts = describe(session)
    if args.json:
        print(json.dumps(facts, indent=2))
        return 0
    version = f" {facts['format_version']}" if facts["format_version"] else ""
    first, last = facts["first_frame"], facts["last_frame"]
    lines = [
        f"file:        {facts['source']}",
        f"format:      {facts['format']}{version}",
        f"frame rate:  {facts['fps']:g} fps",
        f"frames:      {facts['frames']}" + (f" (numbered {first}..{last})" if facts["frames"] else ""),
        f"units:       {facts['units']}",
        f"up axis:     {facts['up_axis']}",
        f"points:      {facts['points']} in all; per frame min {facts['points_per_frame_min']}, "
        f"median {facts['points_per_frame_median']:g}, max {facts['points_per_frame_max']}",
        f"fragments:   {facts['fragments'] if facts['fragments'] is not None else 'none (no IDs in this format)'}",
    ]
    if facts["take_name"]:
        lines.insert(2, f"take:        {facts['take_name']}")
    for w in facts["warnings"]:
        lines.append(f"warning:     {w}")
    print("\n".join(lines))
    return 0
