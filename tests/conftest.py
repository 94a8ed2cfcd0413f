"""Shared fixtures: paths to the repository's configs and samples, and to ../shared/data."""
from __future__ import annotations

from pathlib import Path

import pytest

# before anything imports numpy: feedopt sets one BLAS thread (as the command runs), so that
# in-process runs and --jobs workers round alike
import feedopt  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture
def shared_data() -> Path:
    """The public toolpaths beside the repository; tests using them skip when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data not present")
    return SHARED_DATA
