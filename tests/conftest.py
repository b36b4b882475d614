"""Shared test fixtures.

``../shared`` beside the repository holds reference data (the official RAFT-Stereo fixture). Tests
that need it skip where it is absent, except under CI (``CI=true``), where its absence fails them.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from headless_chromium import Browser, find_chromium

# Under pytest-xdist every worker is a process of its own: one intra-op thread each, so that the
# workers do not oversubscribe the cores (OpenMP threads that wait on each other are very slow).
if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"


def _devices() -> list[str]:
    devices = ["cpu"]
    if torch.cuda.is_available():
        devices.append("cuda")
    return devices


@pytest.fixture(params=_devices())
def device(request: pytest.FixtureRequest) -> torch.device:
    return torch.device(request.param)


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED_DIR.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"the shared reference data is missing: expected it at {SHARED_DIR}")
        pytest.skip("the shared reference data (../shared) is not present")
    return SHARED_DIR


@pytest.fixture(scope="session")
def official_fixture_dir(shared_dir: Path) -> Path:
    path = shared_dir / "fixtures" / "raft_stereo_official"
    if not path.is_dir():
        pytest.fail(f"missing the official RAFT-Stereo fixture: expected {path}")
    return path


@pytest.fixture(scope="session")
def chromium() -> str:
    """The Chromium executable; skips where there is none, fails under CI (``CI=true``)."""
    path = find_chromium()
    if path is None:
        reason = (
            "Chromium is not installed (apt-get install chromium, or set KSTEREO_CHROMIUM); "
            "./dev test installs it under CI=true"
        )
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


@pytest.fixture
def browser(chromium: str) -> Iterator[Browser]:
    """A started headless Chromium with one blank page, closed afterwards."""
    b = Browser(chromium)
    try:
        yield b
    finally:
        b.close()
