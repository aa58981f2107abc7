"""The public-only fallback of the compiled kernels (``FLEXDEPLOY_PLAIN_NUMBA=1``,
``flexdeploy.compiled.numba_internals``): plain ``njit``, with numba's reference counting,
loaded as numba loads cached code.
Reference counting changes no arithmetic, so the results must be those of the default build
bit for bit: the paper case through its first lock, and an 8-link chain (a border of 22
coordinates: the low-rank arrowhead).

The fallback's whole build runs in a process of its own, started when the suite's collection
ends (``conftest.pytest_collection_finish`` calls :func:`start_build`), so that it compiles
on the second core while the other tests run; the test waits for it, bounded."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO, NamedTuple

import numpy as np
import pytest
import testkit

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, sys
sys.path.insert(0, {root!r})
import testkit
testkit.use_source_keyed_numba_cache()
from flexdeploy.compiled import numba_internals
assert numba_internals.PLAIN and numba_internals.NO_REFCOUNT == {{}} and not numba_internals.QUICK_LOAD
out = {{}}
for name, model in testkit.plain_fallback_cases().items():
    out[name] = {{k: v.tolist() for k, v in testkit.run(model).items()}}
print(json.dumps(out))
"""


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")]), **extra)
    return env


class _Build(NamedTuple):
    """The fallback's build (:func:`start_build`): the child process, the files its output
    goes to, and their folder."""

    proc: subprocess.Popen
    stdout: IO[str]
    stderr: IO[str]
    folder: Path


_build: list[_Build] = []  # the session's build, once started

BUILD_TIMEOUT_S = 1800  # a whole second build of the kernels, on a busy machine


def start_build() -> _Build:
    """Start the fallback's build and runs (``_CHILD``) in a process of its own, its output
    to files (no pipe to fill); once per session."""
    if not _build:
        folder = Path(tempfile.mkdtemp(prefix="flexdeploy-plain-"))
        out, err = open(folder / "stdout", "w+"), open(folder / "stderr", "w+")
        proc = subprocess.Popen([sys.executable, "-c", _CHILD.format(root=str(ROOT))],
                                env=_env(FLEXDEPLOY_PLAIN_NUMBA="1"), stdout=out, stderr=err, text=True)
        _build.append(_Build(proc, out, err, folder))
    return _build[0]


def stop_build() -> None:
    """At the session's end: the fallback's build ended if it still runs (its test did not
    wait for it), its files removed."""
    for b in _build:
        if b.proc.poll() is None:
            b.proc.kill()
            b.proc.wait(timeout=60)
        b.stdout.close()
        b.stderr.close()
        shutil.rmtree(b.folder, ignore_errors=True)
    _build.clear()


@pytest.mark.timeout(BUILD_TIMEOUT_S + 60)
def test_plain_numba_gives_the_default_builds_results_bit_for_bit():
    build = start_build()  # (already started, unless the test runs without the conftest's hook)
    rc = build.proc.wait(timeout=BUILD_TIMEOUT_S)
    build.stdout.seek(0)
    build.stderr.seek(0)
    out, err = build.stdout.read(), build.stderr.read()
    assert rc == 0, err
    plain = json.loads(out.strip().splitlines()[-1])
    from flexdeploy.compiled import numba_internals

    assert not numba_internals.PLAIN and numba_internals.NO_REFCOUNT and numba_internals.QUICK_LOAD  # the default
    for name, model in testkit.plain_fallback_cases().items():
        ref = testkit.run(model)
        for key in testkit.COMPARED:
            np.testing.assert_array_equal(np.asarray(plain[name][key]), ref[key], err_msg=f"{name}: {key}")


def test_plain_numba_needs_a_cache_directory_of_its_own():
    r = subprocess.run([sys.executable, "-c", "import flexdeploy.compiled.numba_internals"],
                       env=_env(FLEXDEPLOY_PLAIN_NUMBA="1"), capture_output=True, text=True)
    assert r.returncode != 0 and "NUMBA_CACHE_DIR" in r.stderr.strip().splitlines()[-1]
