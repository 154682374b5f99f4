"""Damaged files that used to read silently wrong, or hold memory without bound: each is a one-line
ReadError naming the file (and line, column where there is one), or reads right."""

from __future__ import annotations

import struct
import tracemalloc
import warnings

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.bench.read_bench import make_take, write_every_format
from ropemocap_addon.core.formats.cells import MAX_LINE_BYTES
from ropemocap_addon.core.session import ReadError, Session

INTERNALS = ("AssertionError", "UnboundLocalError", "unpack requires", "struct", "Traceback", "please report")


def read_error(path) -> ReadError:
    with pytest.raises(ReadError) as info:
        formats.read(path)
    err = info.value
    assert str(path) in str(err) and "\n" not in str(err)
    assert not any(word in str(err) for word in INTERNALS), str(err)
    return err


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    """A 1-second take in every format a reader exists for."""
    session = make_take(1 / 60, 120.0, 8, 36.0, seed=2)
    return write_every_format(session, tmp_path_factory.mktemp("every"))


# --- a file cut inside its last value -------------------------------------------------------------

def test_vicon_nexus_cut_inside_the_last_z(shared_data, tmp_path):
    data = (shared_data / "pyomeca" / "markers.csv").read_bytes()
    last = data.rstrip(b"\r\n").rsplit(b"\n", 1)[1]
    z = last.rsplit(b",", 1)[1]
    cut = data.rstrip(b"\r\n")[: -len(z) + 2]  # "99.6826" -> "99"
    path = tmp_path / "cut.csv"
    path.write_bytes(cut)
    err = read_error(path)
    assert "ends in the middle of a value" in err.reason and err.line == data.count(b"\n")
    path.write_bytes(data.rstrip(b"\r\n"))  # whole, only the last line end missing: reads
    assert formats.read(path).n_frames == 580


@pytest.mark.parametrize("layout", ["motive", "long", "trc", "vicon", "qualisys"])
def test_every_text_layout_cut_inside_a_number(small_files, tmp_path, layout):
    data = small_files[layout].read_bytes().rstrip(b"\r\n")
    path = tmp_path / small_files[layout].name
    # cut two digits into the last value of the last row (the writers print 6 decimals)
    head, _, tail = data.rpartition(b".")
    path.write_bytes(head + b"." + tail[:1])
    err = read_error(path)
    assert "ends in the middle" in err.reason, err.reason


def test_ragged_layout_cut_between_cells(small_files, tmp_path):
    # TRC rows may be short (missing trailing markers): a final line without its end that is shorter
    # than the row before it is a cut file, not a short row
    data = small_files["trc"].read_bytes().rstrip(b"\r\n")
    path = tmp_path / "cut.trc"
    path.write_bytes(data[: data.rfind(b"\t", 0, len(data) - 30)])
    assert "ends in the middle of a row" in read_error(path).reason


# --- TRC header -----------------------------------------------------------------------------------

TRC = ("PathFileType\t4\t(X/Y/Z)\tx.trc\n"
       "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
       "60\t60\t2\t{n}\tmm\t60\t1\t2\n"
       "Frame#\tTime\tA\t\t\tB\t\t\n"
       "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
       "\n"
       "1\t0\t0.1\t0.2\t0.3\t1\t2\t3\n"
       "2\t0.0167\t0.1\t0.2\t0.3\t1.5\t2.5\t3.5\n")


@pytest.mark.parametrize("n, message", [("5", "says 5 markers but"), ("500", "says 500 markers"),
                                        ("0", "is not a number of markers"), ("-3", "is not a number of markers"),
                                        ("many", "is not a number of markers")])
def test_trc_num_markers_must_match_the_columns(tmp_path, n, message):
    path = tmp_path / "x.trc"
    path.write_text(TRC.format(n=n))
    err = read_error(path)
    assert message in err.reason and (err.line, err.column) == (3, 4)
    path.write_text(TRC.format(n="2"))
    assert formats.read(path).n_points == 4


# --- frame numbers ----------------------------------------------------------------------------------

MOTIVE = ("Format Version,1.23,Take Name,t,Export Frame Rate,120.000000,Length Units,Millimeters\n\n"
          ",Type,Marker,Marker,Marker\n,Name,A,A,A\n,ID,1,1,1\n,,Position,Position,Position\n"
          "Frame,Time (Seconds),X,Y,Z\n0,0.0,1,2,3\n{frame},0.0083,1,2,3\n")


@pytest.mark.parametrize("frame", ["9223372036854775808", "1e19", "-9.3e18", "9007199254740993"])
def test_frame_numbers_beyond_2_53_are_refused(tmp_path, frame):
    path = tmp_path / "big.csv"
    path.write_text(MOTIVE.format(frame=frame))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning on the cast would be a failure
        err = read_error(path)
    assert "2^53" in err.reason and (err.line, err.column) == (9, 1)


def test_large_frame_numbers_below_2_53_read(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text(MOTIVE.format(frame="100000000"))
    assert formats.read(path).frame_numbers.tolist() == [0, 100_000_000]


# --- C3D ------------------------------------------------------------------------------------------

def test_c3d_first_frame_after_last(shared_data, tmp_path):
    data = bytearray((shared_data / "ezc3d" / "Qualisys.c3d").read_bytes())
    data[6:8] = struct.pack("<H", 1500)  # header first frame 1500, last 1044 (no TRIAL group here)
    path = tmp_path / "q.c3d"
    path.write_bytes(data)
    assert "first frame (1500) comes after its last (1044)" in read_error(path).reason


def test_c3d_parameter_blocks_0xff(shared_data, tmp_path):
    data = bytearray((shared_data / "ezc3d" / "Vicon.c3d").read_bytes())
    data[512 + 2] = 0xFF
    path = tmp_path / "v.c3d"
    path.write_bytes(data)
    assert "parameter section claims to run to block 256" in read_error(path).reason


def test_c3d_damage_is_told_in_plain_words(shared_data, tmp_path):
    """Mutated headers and parameter sections: the package's internals never reach the message."""
    data = (shared_data / "ezc3d" / "Vicon.c3d").read_bytes()
    rng = np.random.default_rng(0)
    errors = 0
    for i in range(60):
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, 14336))] = int(rng.integers(0, 256))
        if i % 5 == 0:
            b = b[: int(rng.integers(0, 20000))]
        path = tmp_path / "m.c3d"
        path.write_bytes(bytes(b))
        try:
            formats.read(path)
        except ReadError as exc:
            errors += 1
            assert not any(word in str(exc) for word in INTERNALS), str(exc)
    assert errors > 8


@pytest.mark.parametrize("start", [1, 65535, 65536, 70000, 2**31])
def test_c3d_frame_numbers_round_trip_beyond_65535(tmp_path, start):
    s = Session.from_frames([np.ones((2, 3)) * (k + 1) for k in range(5)], frame_numbers=np.arange(start, start + 5),
                            fps=100.0, names=[["a", "b"]] * 5, units="mm", up_axis="Z")
    formats.write(s, tmp_path / "f.c3d")
    back = formats.read(tmp_path / "f.c3d")
    assert back.frame_numbers.tolist() == list(range(start, start + 5))
    np.testing.assert_array_equal(back.points, s.points)


def test_c3d_writer_refuses_a_jump_in_the_numbering_with_its_size(tmp_path):
    s = Session.from_frames([np.ones((51, 3))] * 4, frame_numbers=[1, 2, 3, 100_000_000], fps=100.0,
                            names=[[f"m{i}" for i in range(51)]] * 4, units="mm")
    with pytest.raises(ValueError, match=r"100000000 C3D frames .*81\.6 GB.*jumps from frame 3 to 100000000"):
        formats.write(s, tmp_path / "j.c3d")
    s = Session.from_frames([np.ones((3, 3))] * 2, frame_numbers=[1, 50_000], fps=100.0, names=[["a", "b", "c"]] * 2)
    with pytest.raises(ValueError, match=r"49998 of them empty, more than the take's own 2 frames"):
        formats.write(s, tmp_path / "j.c3d")
    assert list(tmp_path.iterdir()) == []  # nothing written, no temporary file left


# --- memory -----------------------------------------------------------------------------------------

def test_a_line_without_end_is_refused_before_it_is_held(tmp_path):
    head = MOTIVE.split("0,0.0,1,2,3")[0]
    for name, text in [("data.csv", head + "0,0.0," + "1" * (12 * MAX_LINE_BYTES)),
                       ("header.csv", "Format Version,1.23," + "x" * (12 * MAX_LINE_BYTES)),
                       ("long.csv", "frame,time,x,y,z\n" + "1" * (12 * MAX_LINE_BYTES)),
                       ("legacy.csv", "comment," + "c" * (12 * MAX_LINE_BYTES))]:
        path = tmp_path / name
        path.write_text(text)
        tracemalloc.start()
        err = read_error(path)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert "longer than 1 MB" in err.reason
        assert peak < 5 * MAX_LINE_BYTES, (name, peak)  # a few chunks, never the 12 MB line


#: what a reader may hold beyond 3x the float32 points: its chunk temporaries and the modules it loads
FIXED_OVERHEAD = 24e6


@pytest.fixture(scope="module")
def take_files(tmp_path_factory):
    session = make_take(1 / 3, 120.0, 60, 36.0, seed=1)  # 20 s: 140,000 points
    return write_every_format(session, tmp_path_factory.mktemp("take")), session.n_points * 12


@pytest.mark.parametrize("layout", ["motive", "long", "trc", "c3d", "vicon", "qualisys", "legacy"])
def test_every_reader_stays_within_3x_the_point_data(take_files, layout):
    paths, point_bytes = take_files
    tracemalloc.start()
    s = formats.read(paths[layout])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert s.n_points * 12 == point_bytes
    assert peak <= 3 * point_bytes + FIXED_OVERHEAD, f"{layout}: {peak / 1e6:.0f} MB for {point_bytes / 1e6:.0f} MB"
