"""Bad input: a ReadError naming file, line and column, never a traceback or a half-filled session."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ropemocap_addon.core import formats
from ropemocap_addon.core.session import ReadError

HEADER = ("Format Version,1.23,Take Name,t,Export Frame Rate,120.000000,Length Units,Millimeters\n\n"
          ",Type,Marker,Marker,Marker,Marker,Marker,Marker\n,Name,A,A,A,B,B,B\n,ID,1,1,1,2,2,2\n"
          ",,Position,Position,Position,Position,Position,Position\nFrame,Time (Seconds),X,Y,Z,X,Y,Z\n")
GOOD_ROWS = "0,0.000000,1,2,3,4,5,6\n1,0.008333,1.5,2.5,3.5,,,\n2,0.016667,1,2,3,4,5,6\n"


def write(tmp_path, text, name="f.csv"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def read_error(path) -> ReadError:
    with pytest.raises(ReadError) as info:
        formats.read(path)
    err = info.value
    assert str(path) in str(err)
    assert "please report" not in str(err)  # an expected error, not the safety net for reader bugs
    return err


def test_good_hand_file_reads(tmp_path):
    s = formats.read(write(tmp_path, HEADER + GOOD_ROWS))
    assert list(s.counts) == [2, 1, 2]


def test_empty_file(tmp_path):
    assert "empty" in read_error(write(tmp_path, "")).reason


def test_truncated_last_row(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS + "3,0.025,1,2"))
    assert err.line == 11 and "ends in the middle" in err.reason


def test_non_numeric_cell_names_line_and_column(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("1.5,2.5", "1.5,abc")))
    assert (err.line, err.column) == (9, 4) and "'abc' is not a number" in err.reason


def test_number_followed_by_junk_is_not_a_number(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("4,5,6\n1", "4,5,6x\n1")))
    assert (err.line, err.column) == (8, 8)
    # The very last cell of the file: the count of numbers would still match.
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS[:-1] + "x\n"))
    assert (err.line, err.column) == (10, 8)


def test_wrong_column_count(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("1.5,2.5,3.5,,,", "1.5,2.5,3.5,,")))
    assert err.line == 9 and "7 cells" in err.reason and "8" in err.reason
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("1.5,2.5,3.5,,,", "1.5,2.5,3.5,,,,9")))
    assert err.line == 9


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e400"])
def test_nan_and_inf_are_errors(tmp_path, bad):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("1.5,2.5", f"{bad},2.5")))
    assert (err.line, err.column) == (9, 3) and "not a finite number" in err.reason


def test_absurd_coordinates(tmp_path):
    # 2e9 mm = 2000 km from the origin: not a capture volume.
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("3.5,,,", "2e9,,,")))
    assert (err.line, err.column) == (9, 5) and "farther than" in err.reason
    s = formats.read(write(tmp_path, HEADER + GOOD_ROWS.replace("3.5,,,", "2e8,,,")))  # 200 km: allowed
    assert s.n_points == 5


def test_binary_garbage(tmp_path):
    rng = np.random.default_rng(3)
    garbage = rng.integers(0, 256, 4000, dtype=np.uint8).tobytes()
    garbage = b"\x00" + garbage[1:]
    err = read_error(write(tmp_path, garbage, "g.csv"))
    assert "binary" in err.reason


def test_non_utf8_bytes_in_data_and_in_take_name(tmp_path):
    err = read_error(write(tmp_path, (HEADER + GOOD_ROWS).encode().replace(b"1.5,", b"1\xe9,")))
    assert err.line == 9 and err.column == 3
    # A take name typed in a Windows code page: read, with a warning.
    s = formats.read(write(tmp_path, (HEADER + GOOD_ROWS).encode().replace(b"Take Name,t", b"Take Name,Caf\xe9")))
    assert s.metadata["Take Name"] == "Café" and any("Latin-1" in w for w in s.warnings)


def test_frame_numbers_must_increase(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("2,0.016667", "1,0.016667")))
    assert err.line == 10 and "follows frame 1" in err.reason


def test_empty_frame_cell(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("1,0.008333", ",0.008333")))
    assert (err.line, err.column) == (9, 1)


def test_blank_line_inside_data(tmp_path):
    err = read_error(write(tmp_path, HEADER + GOOD_ROWS.replace("\n2,", "\n\n2,")))
    assert "blank line" in err.reason
    s = formats.read(write(tmp_path, HEADER + GOOD_ROWS + "\n\n"))  # trailing blank lines are fine
    assert s.n_frames == 3


def test_header_without_frame_row(tmp_path):
    err = read_error(write(tmp_path, HEADER.split("Frame,")[0]))
    assert "Frame" in err.reason


def test_unknown_units_and_missing_rate(tmp_path):
    err = read_error(write(tmp_path, (HEADER + GOOD_ROWS).replace("Millimeters", "Inches")))
    assert "Inches" in err.reason and err.line == 1
    err = read_error(write(tmp_path, (HEADER + GOOD_ROWS).replace("Export Frame Rate,120.000000,", "")))
    assert "Frame Rate" in err.reason


def test_carriage_return_inside_a_header_line(tmp_path):
    # A CRLF file whose LF got lost: the CR is left inside the line, which csv cannot split.
    err = read_error(write(tmp_path, (HEADER + GOOD_ROWS).replace(",Name,A", ",Na\rme,A")))
    assert err.line == 4 and "line ends are broken" in err.reason


def test_unknown_format_and_missing_file(tmp_path):
    assert "unknown file format" in read_error(write(tmp_path, "hello,world\n1,2\n")).reason
    with pytest.raises(ReadError, match="cannot open"):
        formats.read(tmp_path / "missing.csv")
    with pytest.raises(ReadError, match="folder"):
        formats.read(tmp_path)


# --- fuzzing: mutate real files; only ReadError may escape, and a session that comes back is consistent.

def seeds(shared_data):
    out = []
    for rel, limit in [("optitrack-motive-file-converter/test_markers_enabled.csv", 60_000),
                       ("hmv-s16/sample_optitrack_take.csv", 40_000), ("pyomeca/markers.csv", 40_000),
                       ("ezc3d/Qualisys.c3d", None)]:
        data = (shared_data / rel).read_bytes()
        out.append((rel.rsplit(".", 1)[1], data if limit is None else data[:limit]))
    return out


mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**9), st.integers(0, 255)),
    st.tuples(st.just("truncate"), st.integers(0, 10**9), st.just(0)),
    st.tuples(st.just("delete_line"), st.integers(0, 10**9), st.just(0)),
    st.tuples(st.just("duplicate_line"), st.integers(0, 10**9), st.just(0)),
)


def mutate(data: bytes, kind: str, where: int, value: int) -> bytes:
    if not data:
        return data
    if kind == "flip":
        i = where % len(data)
        return data[:i] + bytes([value]) + data[i + 1:]
    if kind == "truncate":
        return data[: where % (len(data) + 1)]
    lines = data.split(b"\n")
    k = where % len(lines)
    if kind == "delete_line":
        return b"\n".join(lines[:k] + lines[k + 1:])
    return b"\n".join(lines[: k + 1] + lines[k:])


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 3), st.lists(mutation, min_size=1, max_size=3))
def test_fuzz_only_read_error_escapes(shared_data, tmp_path, which, mutations):
    ext, data = seeds(shared_data)[which]
    for kind, where, value in mutations:
        data = mutate(data, kind, where, value)
    path = tmp_path / f"fuzz.{ext}"
    path.write_bytes(data)
    try:
        s = formats.read(path)
    except ReadError as exc:
        assert "please report" not in str(exc), str(exc)
        return
    s.validate()  # a session that comes back is whole and consistent
    assert np.all(np.isfinite(s.points))
