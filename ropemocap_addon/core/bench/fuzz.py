"""`bench fuzz`: thousands of damaged capture files of every format; counts crashes and hangs.

Seeds are small takes of every format a reader exists for (written by
`bench read`'s :func:`~.read_bench.write_every_format`, plus a hand-made
Motive 1.24 header with a Parent row and a TimeCode column, and the first
lines of the real exports in ``tests/data`` when this is a checkout). Each
file is a seed with one to four mutations: a byte changed, the file cut, a
line deleted, doubled or swapped with another, a token inserted (a delimiter,
a quote, a line end, NUL, "nan", "1e400", 2^63, ...), or a number replaced by
an extreme one. Every damaged file is read with ``formats.read`` under a time
limit. Outcomes:

* ``read``: a session came back and it is whole (``Session.validate``, finite points);
* ``refused``: a ReadError, the one line a user sees;
* ``crash``: anything else escaped, a ReadError came from the readers' safety
  net ("please report"), or a session came back broken;
* ``hang``: the read took longer than ``--timeout`` seconds.

It prints the counts per format and the recipe of every crash and hang (so it
can be replayed), and exits non-zero when there is any. The CI test
(tests/core/test_fuzz_formats.py) runs the same mutations through hypothesis
with a fixed seed and a bounded budget; this is the longer run.
"""

from __future__ import annotations

import signal
import tempfile
import time
from pathlib import Path

import numpy as np

#: Mutation kinds (see :func:`mutate`).
KINDS = ("flip", "truncate", "delete_line", "duplicate_line", "swap_lines", "insert", "extreme_number")
#: What "insert" puts into a file: the bytes that break parsers.
TOKENS = (b",", b"\t", b"\n", b"\r", b"\r\n", b'"', b"-", b".", b"e", b"#", b"\x00", b"\xff\xfe", b"nan", b"inf",
          b"1e400", b"-1e308", b"9223372036854775808", b"99999999999", b"Frame", b"Trajectories", b"\n\n")
#: What "extreme_number" puts in place of a number.
EXTREMES = (b"0", b"-1", b"-0", b"1e308", b"-1e308", b"1e-320", b"NaN", b"inf", b"9223372036854775808",
            b"18446744073709551616", b"4294967296", b"65536", b"1e9", b"0.000001", b"", b"1.2.3", b"--5")
#: C3D damage is where the header and parameters are: mutations land in the first bytes of a binary seed.
BINARY_HEAD_BYTES = 16384

MOTIVE_124 = (
    b"Format Version,1.24,Take Name,hand,Capture Frame Rate,240.000000,Export Frame Rate,120.000000,"
    b"Total Frames in Take,3,Total Exported Frames,3,Rotation Type,Quaternion,Length Units,Centimeters,"
    b"Coordinate Space,Global\r\n\r\n"
    b",Type,Marker,Marker,Marker,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Marker,Marker,Marker\r\n"
    b',Name,"Same",Same,Same,Body,Body,Body,Body,Other,Other,Other\r\n'
    b',ID,1,1,1,"A","A","A","A",2,2,2\r\n'
    b",Parent,,,,,,,,,,\r\n"
    b",,Position,Position,Position,Rotation,Rotation,Rotation,Rotation,Position,Position,Position\r\n"
    b"Frame,Time (Seconds),TimeCode,X,Y,Z,X,Y,Z,W,X,Y,Z\r\n"
    b"0,0.000000,00:00:00:00,1.5,2.5,3.5,0,0,0,1,4.5,5.5,6.5\r\n"
    b"1,0.008333,00:00:00:01,1.6,2.6,3.6,0,0,0,1,,,\r\n"
    b"2,0.016667,00:00:00:02,1.7,2.7,3.7,0,0,0,1,4.7,5.7,6.7\r\n")

#: Real exports kept with the tests: (path under tests/data, lines kept).
REAL_SEEDS = (("optitrack-motive-file-converter/test_markers_enabled.csv", 40),
              ("hmv-s16/sample_optitrack_take.csv", 30), ("pyomeca/markers.csv", 20))


def seed_files(folder) -> dict[str, tuple[str, bytes]]:
    """{seed name: (file extension, bytes)}: a 1-second take in every format, the hand-made Motive 1.24
    file, and the first lines of the real exports in tests/data when they are there."""
    from .read_bench import make_take, write_every_format

    session = make_take(1 / 60, 120.0, 6, 0.2, seed=11)
    seeds = {name: (path.suffix, path.read_bytes()) for name, path in write_every_format(session, folder).items()}
    seeds["motive-1.24"] = (".csv", MOTIVE_124)
    data = Path(__file__).resolve().parents[3] / "tests" / "data"
    for rel, n_lines in REAL_SEEDS:
        if (data / rel).is_file():
            lines = (data / rel).read_bytes().split(b"\n")[:n_lines]
            seeds[f"real:{rel.split('/')[-1]}"] = (".csv", b"\n".join(lines) + b"\n")
    return seeds


def mutate(data: bytes, kind: str, where: int, value: int, binary: bool = False) -> bytes:
    """`data` with one mutation; `where` and `value` are any non-negative ints (taken modulo)."""
    if not data:
        return data
    n = min(len(data), BINARY_HEAD_BYTES) if binary else len(data)
    if kind == "flip":
        i = where % n
        return data[:i] + bytes([value % 256]) + data[i + 1:]
    if kind == "truncate":
        return data[: where % (len(data) + 1)]
    if kind == "insert":
        i = where % (n + 1)
        return data[:i] + TOKENS[value % len(TOKENS)] + data[i:]
    if kind == "extreme_number":
        digits = [i for i in range(len(data)) if 48 <= data[i] <= 57] if not binary else []
        if not digits:
            return mutate(data, "flip", where, value, binary)
        i = digits[where % len(digits)]
        j = i
        while j < len(data) and data[j] in b"0123456789.eE+-":
            j += 1
        while i > 0 and data[i - 1] in b"0123456789.-":
            i -= 1
        return data[:i] + EXTREMES[value % len(EXTREMES)] + data[j:]
    lines = data.split(b"\n")
    k = where % len(lines)
    if kind == "delete_line":
        return b"\n".join(lines[:k] + lines[k + 1:])
    if kind == "duplicate_line":
        return b"\n".join(lines[: k + 1] + lines[k:])
    if kind == "swap_lines":
        m = value % len(lines)
        lines[k], lines[m] = lines[m], lines[k]
        return b"\n".join(lines)
    raise ValueError(f"unknown mutation {kind!r}")


class _Hang(BaseException):
    """Raised by the timer in the middle of a read (BaseException: no reader's handler takes it)."""


def read_outcome(path, timeout_s: float = 10.0) -> tuple[str, str]:
    """Read `path` once: ("read" | "refused" | "crash" | "hang", detail)."""
    from .. import formats
    from ..session import ReadError

    timed = hasattr(signal, "setitimer")
    if timed:
        def on_alarm(signum, frame):
            raise _Hang()
        previous = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        session = formats.read(path)
    except _Hang:
        return "hang", f"no answer within {timeout_s:g} s"
    except ReadError as exc:
        if "please report" in str(exc):
            return "crash", str(exc)
        return "refused", str(exc)
    except Exception as exc:  # what formats.read must never let out
        return "crash", f"{type(exc).__name__}: {exc}"
    finally:
        if timed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
    try:
        session.validate()
        if not np.all(np.isfinite(session.points)):
            raise ValueError("non-finite points")
    except ValueError as exc:
        return "crash", f"a broken session came back: {exc}"
    return "read", ""


def add_arguments(parser):
    parser.add_argument("--files", type=int, default=20000, help="damaged files to read (default 20000)")
    parser.add_argument("--seconds", type=float, default=None, help="stop after this long, whatever --files says")
    parser.add_argument("--seed", type=int, default=0, help="random seed (the run is reproducible)")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds a read may take before it is a hang")


def run(args) -> int:
    rng = np.random.default_rng(args.seed)
    counts: dict[str, dict[str, int]] = {}
    bad: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ropemocap-fuzz-") as tmp:
        folder = Path(tmp)
        seeds = seed_files(folder)
        names = sorted(seeds)
        n_done = 0
        while n_done < args.files:
            n_done += 1
            name = names[int(rng.integers(len(names)))]
            ext, data = seeds[name]
            recipe = []
            for _ in range(int(rng.integers(1, 5))):
                step = (KINDS[int(rng.integers(len(KINDS)))], int(rng.integers(1 << 30)), int(rng.integers(1 << 16)))
                recipe.append(step)
                data = mutate(data, *step, binary=ext == ".c3d")
            path = folder / f"fuzz{ext}"
            path.write_bytes(data)
            outcome, detail = read_outcome(path, args.timeout)
            per = counts.setdefault(name, {"read": 0, "refused": 0, "crash": 0, "hang": 0})
            per[outcome] += 1
            if outcome in ("crash", "hang"):
                bad.append(f"{outcome} on {name} with {recipe}: {detail[:200]}")
            if args.seconds is not None and time.perf_counter() - t0 > args.seconds:
                break
    total = {k: sum(c[k] for c in counts.values()) for k in ("read", "refused", "crash", "hang")}
    print(f"bench fuzz: {n_done} damaged files from {len(names)} seeds in {time.perf_counter() - t0:.0f} s "
          f"(seed {args.seed}, time limit {args.timeout:g} s a read)")
    print(f"{'seed':32s} {'files':>6s} {'read':>6s} {'refused':>8s} {'crashes':>8s} {'hangs':>6s}")
    for name in names:
        c = counts.get(name, {"read": 0, "refused": 0, "crash": 0, "hang": 0})
        print(f"{name:32s} {sum(c.values()):6d} {c['read']:6d} {c['refused']:8d} {c['crash']:8d} {c['hang']:6d}")
    print(f"{'all':32s} {sum(total.values()):6d} {total['read']:6d} {total['refused']:8d} {total['crash']:8d} "
          f"{total['hang']:6d}")
    print(f"crashes {total['crash']}, hangs {total['hang']}")
    for line in bad[:20]:
        print(f"  {line}")
    return 1 if bad else 0
