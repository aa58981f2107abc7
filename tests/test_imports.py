"""What ``flexdeploy run`` imports: none of the heavy modules a plain run does not use
(docs/performance.md, "Process start"). Run in a process of its own, whose ``sys.modules``
is inspected when the run has ended; the kernels are loaded from numba's cache, which the
session's start filled (a run that compiles imports more: numba's compiler needs scipy.linalg)."""

from __future__ import annotations

import json
import subprocess
import sys

# xarray and pandas (0.5-0.7 s), matplotlib, dask and distributed, tqdm; scipy.linalg, scipy.io
# and scipy.sparse (0.25 s: results.nc is written with numpy alone, and the cached kernels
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
