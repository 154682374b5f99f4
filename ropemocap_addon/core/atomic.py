"""Outputs that are all-or-nothing: a killed or failed run leaves the old output or the new one, whole.

Everything is written beside its target under a hidden name that carries the
writing process's id, and moved into place with one rename when complete:

* :func:`atomic_file` -> ``.NAME.PID.TOKEN.tmp`` then ``os.replace`` onto NAME
  (atomic on POSIX and Windows, also over an existing file);
* :func:`atomic_folder` -> ``.NAME.res.PID.TOKEN/`` then, if NAME does not
  exist, one rename; if it does, the two folders are exchanged in one step
  (Linux ``renameat2(RENAME_EXCHANGE)``) and the old one deleted. Where the
  system has no exchange, NAME is first renamed ``.NAME.old.PID.TOKEN`` and
  put back by the next run if the process dies between the two renames.

Leftovers of killed runs (a hidden name whose process no longer exists) are
removed, or for an ``.old`` folder restored, by the next run that writes the
same target. The guarantee is against the process being killed or failing;
files are not fsync'ed, so a power cut may still lose the latest output.
"""

from __future__ import annotations

import ctypes
import os
import re
import secrets
import shutil
import sys
import time
from contextlib import contextmanager
from pathlib import Path

#: Where a process's liveness cannot be asked (Windows), a leftover this old is a dead run's.
STALE_SECONDS = 24 * 3600


def _hidden(target: Path, kind: str) -> Path:
    """A fresh hidden sibling of `target` for this process: kind is "tmp", "res" or "old"."""
    token = secrets.token_hex(4)
    if kind == "tmp":
        return target.with_name(f".{target.name}.{os.getpid()}.{token}.tmp")
    return target.with_name(f".{target.name}.{kind}.{os.getpid()}.{token}")


def _leftover_pattern(target: Path) -> re.Pattern:
    name = re.escape(target.name)
    # .NAME.PID.TOKEN.tmp | .NAME.res.PID.TOKEN | .NAME.old.PID.TOKEN | .NAME.XXXXXXXX (mkdtemp, before 0.1.1)
    return re.compile(rf"^\.{name}\.(?:(?P<pid>\d+)\.[0-9a-f]{{8}}\.tmp|(?P<kind>res|old)\.(?P<pid2>\d+)\."
                      rf"[0-9a-f]{{8}}|(?P<legacy>[a-z0-9_]{{8}}))$")


def _alive(pid: int, path: Path) -> bool:
    """Whether the run that made `path` may still be writing it."""
    if pid == os.getpid():
        return True
    if os.name != "posix":  # os.kill would terminate the process on Windows: judge by age instead
        try:
            return time.time() - path.stat().st_mtime < STALE_SECONDS
        except OSError:
            return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # it exists (another user's process)
        return True
    return True


def clean_leftovers(target, legacy_files=()) -> list[Path]:
    """Remove what killed runs left beside `target`; a lost ``.old`` folder is put back when `target`
    is missing (the run died between its two renames). A ``.NAME.XXXXXXXX`` folder (what `track`
    left before this module, with no process id to tell) goes only when it holds nothing but
    `legacy_files`. Returns the paths removed or restored."""
    target = Path(target)
    parent = target.parent if str(target.parent) else Path(".")
    pattern = _leftover_pattern(target)
    done = []
    try:
        entries = sorted(parent.iterdir())
    except OSError:
        return done
    for entry in entries:
        m = pattern.match(entry.name)
        if not m:
            continue
        if m["legacy"] is not None:
            if not legacy_files or not entry.is_dir() or not {p.name for p in entry.iterdir()} <= set(legacy_files):
                continue
        elif _alive(int(m["pid"] or m["pid2"]), entry):
            continue
        if m["kind"] == "old" and not target.exists():
            os.rename(entry, target)
        elif entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        done.append(entry)
    return done


@contextmanager
def atomic_file(target):
    """Yield a temporary path beside `target`; on success it replaces `target` in one rename,
    on any failure (or interrupt) it is deleted and `target` is untouched."""
    target = Path(target)
    clean_leftovers(target)
    tmp = _hidden(target, "tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_folder(target, legacy_files=()):
    """Yield a fresh empty folder beside `target`; on success it becomes `target` in one step
    (replacing a folder already there, whose content is deleted); on failure it is deleted.
    `legacy_files`: see :func:`clean_leftovers`."""
    target = Path(target)
    clean_leftovers(target, legacy_files)
    tmp = _hidden(target, "res")
    tmp.mkdir()
    try:
        yield tmp
        _swap_in(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap_in(new: Path, target: Path) -> None:
    if not target.exists():
        os.rename(new, target)
        return
    if _exchange(new, target):
        shutil.rmtree(new, ignore_errors=True)  # `new` now holds the old output
        return
    old = _hidden(target, "old")
    os.rename(target, old)
    os.rename(new, target)  # a kill between the two renames: the next run puts `old` back
    shutil.rmtree(old, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2); False where the system cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # a C library without it (glibc < 2.28, musl)
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: a file system without exchange
        return False
    raise OSError(err, os.strerror(err), str(b))
