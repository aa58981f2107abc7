"""Where the compiled kernels are cached: ``compiled.cache_is_warm`` asks numba's own cache
locator, and the tests' cache directory is keyed by the kernel sources (``testkit``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import testkit

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import numpy as np
from flexdeploy.compiled import cache_is_warm, dense_lu
before = cache_is_warm(dense_lu.lu_factor)
dense_lu.lu_factor(np.eye(2), np.zeros(2, dtype=np.int64))   # a small cached kernel: compiled, then cached
print(before, cache_is_warm(dense_lu.lu_factor))
"""


def _probe(env: dict) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]),
           **env}
    return subprocess.run([sys.executable, "-c", _PROBE], env=env, check=True, capture_output=True,
                          text=True).stdout.split()


def test_cache_is_warm_looks_where_numba_caches(tmp_path):
    """With ``NUMBA_CACHE_DIR`` an empty directory, nothing is cached there until a kernel
    compiles; then there is (whatever ``__pycache__`` beside the module holds)."""
    assert _probe({"NUMBA_CACHE_DIR": str(tmp_path)}) == ["False", "True"]
    assert any(tmp_path.rglob("dense_lu.lu_factor-*.nbi"))


def test_source_keyed_cache_changes_with_a_kernel_source(tmp_path, monkeypatch):
    """The directory's digest covers the files with numba code: a changed byte in one of
    them names another directory; an unset ``NUMBA_CACHE_DIR`` is set, a set one is kept."""
    sources = testkit._kernel_sources()
    names = {p.name for p in sources}
    assert {"assembly.py", "loop.py", "numba_internals.py"} <= names
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    first = testkit.use_source_keyed_numba_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(first)
    copy = tmp_path / "src" / "flexdeploy"
    for p in sources:
        dest = copy / p.relative_to(testkit.PACKAGE)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(p.read_bytes())
    monkeypatch.setattr(testkit, "PACKAGE", copy)
    monkeypatch.setattr(testkit, "ROOT", tmp_path)
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    same = testkit.use_source_keyed_numba_cache()
    assert same.name == first.name
    kernel = copy / "compiled" / "assembly.py"
    kernel.write_text(kernel.read_text() + "\n# changed\n")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert testkit.use_source_keyed_numba_cache().name != first.name
    assert testkit.use_source_keyed_numba_cache() is None  # set now: kept
