"""One real salsa library and its graph per test session: building them takes a fraction of a second, not per test."""

from __future__ import annotations

import pytest

from rehearse.synth import MotionGraph

from .helpers import salsa_library


@pytest.fixture(scope="session")
def salsa(tmp_path_factory):
    lib = salsa_library(tmp_path_factory.mktemp("synth") / "lib")
    yield lib
    lib.close()


@pytest.fixture(scope="session")
def salsa_graph(salsa) -> MotionGraph:
    return MotionGraph.from_library(salsa)
