"""What ``flexdeploy run`` imports: none of the heavy modules a plain run does not use
(docs/performance.md, "Process start"). Run in a process of its own, whose ``sys.modules``
is inspected when the run has ended; the kernels are loaded from numba's cache, which the
session's start filled (a run that compiles imports more: numba's compiler needs scipy.linalg).
And what loading the kernels skips: numba's runtime is not initialized in full, and loaded
code that allocates still runs."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# xarray and pandas, matplotlib, dask and distributed, tqdm; scipy.linalg, scipy.io and
# scipy.sparse (results.nc is written with numpy alone, and the cached kernels
# load without numba's registries, whose arraymath imports scipy.linalg); numba.np.arrayobj
# (the cached code of a kernel that allocates imports it: the kernels a run loads allocate
# nothing); the other sub-commands' modules and the sweep file's reader (the parser of
# ``flexdeploy run`` is built without them)
HEAVY = ("xarray", "pandas", "matplotlib", "dask", "distributed", "tqdm", "scipy.linalg", "scipy.io", "scipy.sparse",
         "numba.np.arrayobj", "flexdeploy.commands.sweep", "flexdeploy.commands.plot", "flexdeploy.sweep_file")

_CHILD = """
import json, sys
from flexdeploy.cli import main
code = main(["run", "--quiet", "--out", {out!r}, "--set", "mesh.elements_per_link=1", "--set", "solver.t_end_s=3.0"])
print(json.dumps([code, sorted(m for m in {heavy!r} if m in sys.modules)]))
"""


def test_flexdeploy_run_imports_none_of_the_heavy_modules(tmp_path):
    """A run through the benchmark's lock that writes all its files, results.nc included."""
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-c", _CHILD.format(out=str(out), heavy=HEAVY)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    code, imported = json.loads(r.stdout.strip().splitlines()[-1])
    assert code == 0 and imported == []
    summary = json.loads((out / "summary.json").read_text())
    assert [e["kind"] for e in summary["events"]] == ["lock"]
    assert (out / "results.nc").stat().st_size > 0 and (out / "timeseries.csv").is_file()


def test_the_check_sees_an_imported_module(tmp_path):
    """The same child, with scipy.io imported before the run: the check reports it."""
    child = "import scipy.io\n" + _CHILD.format(out=str(tmp_path / "o"), heavy=HEAVY)
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    code, imported = json.loads(r.stdout.strip().splitlines()[-1])
    assert code == 0 and "scipy.io" in imported and "scipy.sparse" in imported


_ALLOCATING = """
import json
import numpy as np
from flexdeploy import load_model
from flexdeploy.chain import Chain
from numba.core.runtime import rtsys
model = load_model()[0]
fast, ref = Chain(model), Chain(model, backend="numpy")
q, v = fast.initial_state()
rng = np.random.default_rng(3)
Q, QD = q + rng.normal(0, 1e-2, (4, q.size)), rng.normal(0, 0.5, (4, q.size))
a = np.concatenate([np.ravel(x) for x in fast.point_outputs_many(Q, QD)])
b = np.concatenate([np.ravel(x) for x in ref.point_outputs_many(Q, QD)])
print(json.dumps([float(np.max(np.abs(a - b)) / np.max(np.abs(b))), rtsys._init]))
"""


def test_loaded_kernels_that_allocate_run_on_the_runtime_s_c_functions():
    """A kernel that allocates and returns arrays (``point_outputs_many``), loaded from the
    cache in a process that compiles nothing, gives the numpy path's numbers, with numba's
    runtime not initialized in full (``numba_internals._runtime_symbols``). The first child
    may compile the kernel (then numba initializes the runtime); the second loads it."""
    from flexdeploy.compiled import numba_internals

    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", _ALLOCATING], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        err, full_runtime = json.loads(r.stdout.strip().splitlines()[-1])
        assert err < 1e-12
    assert full_runtime is (not numba_internals.QUICK_LOAD)


@pytest.mark.parametrize("argv", [
    ["run", "--out", "o", "--set", "solver.dt_s=2e-3", "--quiet"],
    ["run", "case.toml", "--preset", "paper-fitted"],
    ["sweep", "s.toml", "--workers", "2", "--dry-run"],
    ["plot", "results", "--what", "angles"],
    ["modes", "--out", "m"],
])
def test_a_sub_command_s_parser_alone_parses_as_the_whole_parser(argv):
    """``main`` parses a command line that starts with a sub-command's name by a parser of
    that sub-command alone: the same arguments, defaults included, as the whole parser's."""
    from flexdeploy.cli import build_parser

    assert vars(build_parser((argv[0],)).parse_args(argv)) == vars(build_parser().parse_args(argv))
