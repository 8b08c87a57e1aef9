"""Shared fixtures. Tests on the real recordings in ../shared/data skip when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("BORESIGHT_SHARED", REPO.parent / "shared"))

# `boresight run` in a test runs its stages in its own process unless the test passes --jobs
# (tests/test_parallel.py does): the suite already runs on every core
os.environ.setdefault("BORESIGHT_JOBS", "1")


def shared_file(rel: str) -> Path:
    """Path of a file under ../shared/data, or skip the test when it is not there."""
    p = SHARED / "data" / rel
    if not p.exists():
        pytest.skip(f"real recording not available: {p}")
    return p


@pytest.fixture
def shared():
    """The ../shared/data folder (skips when absent)."""
    p = SHARED / "data"
    if not p.is_dir():
        pytest.skip("../shared/data not available")
    return p


@pytest.fixture
def project(tmp_path, monkeypatch):
    """An empty project root (studies/, data/, reports/) as BORESIGHT_ROOT."""
    (tmp_path / "studies").mkdir()
    monkeypatch.setenv("BORESIGHT_ROOT", str(tmp_path))
    return tmp_path
