"""Shared test fixtures: where the real data lives, and CI's rule for missing peers.

``../shared/data`` (beside the checkout) holds real test data.  CI has it; a
user's fresh clone may not, so tests that need it skip outside CI and fail in
CI when it is absent.  The same rule holds for real protocol peers (socat,
oscdump, olad, ...): see :func:`require_program`.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "rehearse" / "data"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def shared_data_dir() -> Path | None:
    """``$REHEARSE_SHARED_DATA`` or ``../shared/data`` beside the checkout, if present."""
    env = os.environ.get("REHEARSE_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


def missing(reason: str) -> None:
    """Skip outside CI, fail in CI: a test's real counterpart is not here."""
    if IN_CI:
        pytest.fail(f"in CI this must be present: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = shared_data_dir()
    if d is None:
        missing("../shared/data is not beside this checkout (set REHEARSE_SHARED_DATA)")
    return d  # type: ignore[return-value]


def require_program(name: str) -> str:
    """The path of a peer program; skips outside CI and fails in CI when it is missing."""
    path = shutil.which(name)
    if path is None:
        missing(f"{name} is not installed (make test installs it with apt-get when run as root)")
    return path  # type: ignore[return-value]


@pytest.fixture
def out_dir(request, tmp_path) -> Path:
    """A folder for files a person may want to look at after the run (test-output/<test>)."""
    d = REPO / "test-output" / request.node.name.replace("/", "_").replace("[", "_").replace("]", "")
    d.mkdir(parents=True, exist_ok=True)
    return d
