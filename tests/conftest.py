"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: The small real capture files the tests read, kept in the repository (see tests/data/README.md)
#: so that a fresh clone with nothing beside it runs every test.
TEST_DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to tests/data (real exports with their licences). It is part of every checkout, so a
    missing folder is a broken clone: fail loudly rather than skip."""
    if not TEST_DATA.is_dir():
        pytest.fail(f"real capture files not found at {TEST_DATA}: the checkout is incomplete "
                    "(tests/data is part of the repository)")
    return TEST_DATA
