"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: The real capture files live beside the clone (../shared/data), never inside it.
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to ../shared/data (real exports); skips with the reason when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real capture files not found at {SHARED_DATA} (expected ../shared/data beside the clone)")
    return SHARED_DATA
