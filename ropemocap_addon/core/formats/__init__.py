"""Readers and writers of capture files. Every reader returns a Session or raises ReadError.

``read(path)`` picks the reader from the file's *content* (its first bytes),
never from the extension alone; ``write(session, path)`` picks the writer from
the extension (``.csv`` = Motive wide CSV unless ``csv_layout="long"``).
"""

from __future__ import annotations

from pathlib import Path

from ..session import ReadError, Session
from .detect import detect_format

__all__ = ["read", "write", "detect_format", "READERS", "WRITERS"]


def _read_motive(path, **options):
    from .motive import read_motive_csv
    return read_motive_csv(path, **options)


def _read_motive_legacy(path, **options):
    from .motive_legacy import read_motive_legacy_csv
    return read_motive_legacy_csv(path, **options)


def _read_long(path, **options):
    from .long_csv import read_long_csv
    return read_long_csv(path, **options)


def _read_c3d(path, **options):
    from .c3d_file import read_c3d
    return read_c3d(path, **options)


def _read_vicon(path, **options):
    from .vicon_csv import read_vicon_csv
    return read_vicon_csv(path, **options)


def _read_qualisys(path, **options):
    from .qualisys_tsv import read_qualisys_tsv
    return read_qualisys_tsv(path, **options)


def _read_trc(path, **options):
    from .trc import read_trc
    return read_trc(path, **options)


#: format name (Session.format) -> reader(path, **options)
READERS = {
    "motive-csv": _read_motive,
    "motive-legacy-csv": _read_motive_legacy,
    "long-csv": _read_long,
    "c3d": _read_c3d,
    "vicon-csv": _read_vicon,
    "qualisys-tsv": _read_qualisys,
    "trc": _read_trc,
}

#: options each reader understands (others are ignored, so one call fits all formats)
READER_OPTIONS = {
    "motive-csv": {"include_asset_markers", "chunk_bytes"},
    "motive-legacy-csv": set(),
    "long-csv": set(),
    "c3d": {"include_unlabeled"},
    "vicon-csv": set(),
    "qualisys-tsv": set(),
    "trc": set(),
}


def read(path, **options) -> Session:
    """Read any supported capture file. Raises ReadError (never anything else).

    Options: ``include_asset_markers`` (Motive: also Rigid Body / Bone Marker columns).
    """
    fmt = detect_format(path)
    allowed = READER_OPTIONS[fmt]
    kwargs = {k: v for k, v in options.items() if k in allowed}
    try:
        return READERS[fmt](path, **kwargs)
    except ReadError:
        raise
    except MemoryError:
        raise ReadError(path, "not enough memory to read this file: close other programs or split the take") from None
    except Exception as exc:  # a reader bug must still reach the user as one clear line
        raise ReadError(path, f"could not read the file ({type(exc).__name__}: {exc}); please report this "
                              "with the file") from exc


def _write_motive(session, path, **options):
    from .motive import write_motive_csv
    write_motive_csv(session, path, **options)


def _write_long(session, path, **options):
    from .long_csv import write_long_csv
    write_long_csv(session, path, **options)


def _write_c3d(session, path, **options):
    from .c3d_file import write_c3d
    write_c3d(session, path, **options)


def _write_trc(session, path, **options):
    from .trc import write_trc
    write_trc(session, path, **options)


#: extension -> writer(session, path, **options)
WRITERS = {".csv": _write_motive, ".c3d": _write_c3d, ".trc": _write_trc}


def write(session: Session, path, csv_layout: str = "motive", **options) -> None:
    """Write `session` in the format given by `path`'s extension.

    ``.csv``: Motive wide CSV (``csv_layout="motive"``) or one point per row
    (``csv_layout="long"``: frame,time,x,y,z,name); ``.c3d``; ``.trc``.
    Raises ValueError for an unknown extension or data the format cannot hold.
    """
    ext = Path(path).suffix.lower()
    if ext == ".csv" and csv_layout == "long":
        return _write_long(session, path, **options)
    if ext == ".csv" and csv_layout != "motive":
        raise ValueError(f"unknown csv_layout {csv_layout!r}: use 'motive' or 'long'")
    if ext not in WRITERS:
        raise ValueError(f"cannot write {ext or 'files without an extension'}: use one of "
                         f"{', '.join(sorted(WRITERS))}")
    return WRITERS[ext](session, path, **options)
