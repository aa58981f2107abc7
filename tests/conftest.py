"""pytest set-up: the shared helpers of ``testkit.py`` (repository root) on ``sys.path``,
re-exported here for the tests (``from conftest import chain_model``), and numba's cache
keyed by the kernel sources (``testkit.use_source_keyed_numba_cache``: the tests never run
compiled code older than the sources), set before anything imports numba, and the kernels
compiled (or loaded) once when collection ends, before any test's time limit runs
(pytest-timeout bounds each test to find hangs; a first compile takes minutes on a busy
machine)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()

from testkit import aluminium_link, cantilever, chain_model, local_cluster, paper  # noqa: E402

__all__ = ["aluminium_link", "cantilever", "chain_model", "local_cluster", "paper"]


def pytest_collection_finish(session):
    """Before any test runs: the public-only fallback's build started in a process of its own
    when its test is selected (``test_plain_numba.start_build``: it compiles on the second
    core beside the suite), then the compiled kernels of an ordinary run compiled or loaded
    from the cache."""
    if any(item.path.name == "test_plain_numba.py" and item.name.startswith("test_plain_numba_gives")
           for item in session.items):
        import test_plain_numba

        test_plain_numba.start_build()
    from flexdeploy import simulate

    simulate(paper("mesh.elements_per_link=1", "solver.t_end_s=2e-3"))


def pytest_sessionfinish(session):
    """The fallback's build ended if its test did not wait for it."""
    test_plain_numba = sys.modules.get("test_plain_numba")
    if test_plain_numba is not None:
        test_plain_numba.stop_build()


@pytest.fixture
def tmp_out(tmp_path):
    return tmp_path / "out"
