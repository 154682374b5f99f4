"""Which reader a file needs, from its first bytes (never from the extension alone)."""

from __future__ import annotations

from pathlib import Path

from ..session import ReadError

#: How much of the file the detector looks at.
SNIFF_BYTES = 4096

#: First-cell words of the legacy Motive row-typed CSV (formats 1.0/1.1).
LEGACY_MOTIVE_WORDS = ("comment", "righthanded", "info", "frame")


def detect_format(path) -> str:
    """Return a key of ``formats.READERS`` for the file at `path`, or raise ReadError."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except IsADirectoryError:
        raise ReadError(path, "is a folder, not a capture file") from None
    except OSError as exc:
        raise ReadError(path, f"cannot open the file: {exc.strerror}") from None
    if not head:
        raise ReadError(path, "the file is empty: re-export the take")
    # C3D: byte 2 of the header block is always 0x50 ('P'), byte 1 points at the parameters.
    if len(head) >= 512 and head[1] == 0x50 and 1 <= head[0] <= 127:
        return "c3d"
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ReadError(path, "the file is UTF-16 text (saved as 'Unicode' by a spreadsheet): save it as UTF-8 "
                              "CSV, or re-export it from the capture software")
    if b"\x00" in head:
        raise ReadError(path, "the file holds binary data and is not a C3D file: it is no capture format "
                              "ropemocap reads (Motive/Vicon CSV, Qualisys TSV, TRC, C3D, long CSV)")
    text = head.decode("utf-8", "replace").lstrip("\ufeff")
    lines = text.splitlines()
    first_line = lines[0] if lines else ""
    if first_line.lstrip().startswith("#"):
        # Only the long CSV has comment lines: look at its first real row.
        rest = [ln for ln in lines if not ln.lstrip().startswith("#")]
        cells = [c.strip().strip('"').lower() for c in (rest[0] if rest else "").split(",")]
        if cells[:5] == ["frame", "time", "x", "y", "z"]:
            return "long-csv"
    stripped = first_line.strip()
    first_cell = stripped.split(",")[0].split("\t")[0].strip().strip('"').lower()
    if stripped.startswith("Format Version,"):
        return "motive-csv"
    if stripped.startswith("PathFileType"):
        return "trc"
    if first_cell in ("no_of_frames", "no_of_cameras", "no_of_markers", "file_version"):
        return "qualisys-tsv"
    if first_cell in ("trajectories", "devices", "model outputs", "joints", "segments"):
        return "vicon-csv"
    cells = [c.strip().strip('"').lower() for c in stripped.split(",")]
    if cells[:5] == ["frame", "time", "x", "y", "z"]:
        return "long-csv"
    if first_cell in LEGACY_MOTIVE_WORDS:
        return "motive-legacy-csv"
    if not stripped:
        raise ReadError(path, "the file starts with a blank line: not a capture export ropemocap knows", line=1)
    raise ReadError(path, f"unknown file format (first line starts {stripped[:40]!r}): ropemocap reads Motive "
                          "CSV, Vicon Nexus CSV, Qualisys TSV, TRC, C3D and frame,time,x,y,z[,name] CSV", line=1)
