import os

import pytest
import warp as wp


@pytest.fixture(scope="session", autouse=True)
def _warp_quiet():
    wp.config.quiet = True
    os.environ.setdefault("MPLBACKEND", "Agg")
    yield
