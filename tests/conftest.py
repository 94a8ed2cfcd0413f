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


@pytest.fixture
def counted_workers():
    """``start(jobs)`` starts ``--jobs`` workers for a test and returns ``(pool, handed)``:
    every function submitted to the pool is appended to ``handed``. Ended after the test."""
    from feedopt.workers import start_workers, stop_workers

    pools = []

    def start(jobs: int):
        pool = start_workers(jobs)
        handed: list = []
        submit = pool.submit

        def counted(fn, *args):
            handed.append(fn)
            return submit(fn, *args)

        pool.submit = counted
        pools.append(pool)
        return pool, handed

    yield start
    for pool in pools:
        stop_workers(pool, now=True)
