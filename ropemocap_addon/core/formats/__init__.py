"""Readers and writers of capture files. Every reader returns a Session or raises ReadError.

``read(path)`` picks the reader from the file's *content* (its first bytes),
never from the extension alone; ``write(session, path)`` picks the writer from
the extension (``.csv`` = Motive wide CSV unless ``csv_layout="long"``).
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from ..atomic import atomic_file
from ..session import ReadError, Session
from .detect import detect_format

__all__ = ["read", "write", "detect_format", "READERS", "WRITERS"]


def _lazy(module: str, function: str):
    """A function that imports ``.<module>`` on its first call and calls its `function`
    (so ``import formats`` stays cheap and c3d is only needed for C3D files)."""
    def call(*args, **options):
        return getattr(import_module(f"{__name__}.{module}"), function)(*args, **options)
    call.__name__ = call.__qualname__ = f"{module}.{function}"
    return call


#: format name (Session.format) -> reader(path, **options)
READERS = {
    "motive-csv": _lazy("motive", "read_motive_csv"),
    "motive-legacy-csv": _lazy("motive_legacy", "read_motive_legacy_csv"),
    "long-csv": _lazy("long_csv", "read_long_csv"),
    "c3d": _lazy("c3d_file", "read_c3d"),
    "vicon-csv": _lazy("vicon_csv", "read_vicon_csv"),
    "qualisys-tsv": _lazy("qualisys_tsv", "read_qualisys_tsv"),
    "trc": _lazy("trc", "read_trc"),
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


#: extension -> writer(session, path, **options)
WRITERS = {
    ".csv": _lazy("motive", "write_motive_csv"),
    ".c3d": _lazy("c3d_file", "write_c3d"),
    ".trc": _lazy("trc", "write_trc"),
}
_write_long = _lazy("long_csv", "write_long_csv")


#: writer -> the option through which it puts the file's own name into the file (the temporary
#: file it writes has another name)
_NAME_OPTION = {".csv": ("take_name", lambda p: p.stem), ".trc": ("file_name", lambda p: p.name)}


def write(session: Session, path, csv_layout: str = "motive", **options) -> None:
    """Write `session` in the format given by `path`'s extension, all or nothing: into a
    temporary file beside `path` that replaces it in one rename when complete (core.atomic), so
    a failure or a kill leaves the old file (or none) whole, never a part of the new one.

    ``.csv``: Motive wide CSV (``csv_layout="motive"``) or one point per row
    (``csv_layout="long"``: frame,time,x,y,z,name); ``.c3d``; ``.trc``.
    Raises ValueError for an unknown extension or data the format cannot hold.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".csv" and csv_layout == "long":
        writer = _write_long
    elif ext == ".csv" and csv_layout != "motive":
        raise ValueError(f"unknown csv_layout {csv_layout!r}: use 'motive' or 'long'")
    elif ext not in WRITERS:
        raise ValueError(f"cannot write {ext or 'files without an extension'}: use one of "
                         f"{', '.join(sorted(WRITERS))}")
    else:
        writer = WRITERS[ext]
        if ext in _NAME_OPTION:
            key, name_of = _NAME_OPTION[ext]
            options.setdefault(key, name_of(path))
    with atomic_file(path) as tmp:
        writer(session, tmp, **options)
