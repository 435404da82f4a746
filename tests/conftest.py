"""Test-wide environment: headless GL, a private Prefect home, a shared asset cache."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PREFECT_HOME", tempfile.mkdtemp(prefix="imengine-prefect-"))
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
# The embedded server logs its shutdown at exit, after pytest has closed the streams.
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
# The ephemeral API server gets 20 s to start by default; on two loaded cores (a benchmark
# beside the suite) it took longer and the Dask build test failed to connect.
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90")
# Convex decompositions are content-addressed, so a cache shared by all tests (and
# kept between local runs) is always correct and saves CoACD time.
os.environ.setdefault("IMENGINE_CACHE", str(Path(__file__).resolve().parents[1] / ".cache" / "imengine"))

import pytest


@pytest.fixture(scope="session")
def cache_dir() -> str:
    return os.environ["IMENGINE_CACHE"]
