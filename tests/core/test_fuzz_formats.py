"""Fuzzing every reader: a few thousand damaged files (fixed seed, bounded time) must each come back
as a whole session or one ReadError; never another exception, the readers' safety net, or a hang.

The same seeds and mutations as `bench fuzz` (core/bench/fuzz.py), which runs longer."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ropemocap_addon.core.bench.fuzz import KINDS, read_outcome, seed_files
from ropemocap_addon.core.bench.fuzz import mutate as apply

#: Files per seed: 11 seeds (7 formats, Motive 1.24, 3 real exports) x 300 = 3,300 files, ~20 s here.
EXAMPLES_PER_SEED = 300
#: A read of one of these small files takes milliseconds; this long is a hang.
HANG_SECONDS = 10.0


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return seed_files(tmp_path_factory.mktemp("seeds"))


SEED_NAMES = ["motive", "long", "trc", "c3d", "vicon", "qualisys", "legacy", "motive-1.24",
              "real:test_markers_enabled.csv", "real:sample_optitrack_take.csv", "real:markers.csv"]

mutation = st.tuples(st.sampled_from(KINDS), st.integers(0, 1 << 30), st.integers(0, 1 << 16))


@pytest.mark.parametrize("name", SEED_NAMES)
def test_damaged_files_are_read_whole_or_refused_in_one_line(seeds, tmp_path, name):
    assert name in seeds, f"seed {name} missing (tests/data is part of the checkout)"
    ext, original = seeds[name]
    path = tmp_path / f"fuzz{ext}"

    @settings(max_examples=EXAMPLES_PER_SEED, derandomize=True, database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(st.lists(mutation, min_size=1, max_size=4))
    def damaged(steps):
        data = original
        for kind, where, value in steps:
            data = apply(data, kind, where, value, binary=ext == ".c3d")
        path.write_bytes(data)
        outcome, detail = read_outcome(path, HANG_SECONDS)
        assert outcome in ("read", "refused"), f"{outcome}: {detail}"
        if outcome == "refused":
            assert str(path) in detail and "\n" not in detail, detail

    damaged()
