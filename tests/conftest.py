import os

import pytest
import warp as wp


@pytest.fixture(scope="session", autouse=True)
def _warp_quiet():
    wp.config.log_level = wp.LOG_WARNING
    os.environ.setdefault("MPLBACKEND", "Agg")
    yield
