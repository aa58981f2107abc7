"""``[output] stream = true``: the series goes to disk as the run proceeds.

Same numbers as the in-memory series; the traced Python memory of a run does not grow
with its length (the in-memory series does, by its own size); the files written and
read back are the same as an in-memory run's (``q.npy``/``qd.npy`` instead of
``results.nc``)."""

from __future__ import annotations

import dataclasses
import importlib
import tracemalloc

import numpy as np

import flexdeploy
from conftest import paper
from flexdeploy import simulate


def _stream(model, on: bool = True, t_end: float | None = None):
    out = dataclasses.replace(model.output, stream=on)
    sv = model.solver if t_end is None else dataclasses.replace(model.solver, t_end_s=t_end)
    return dataclasses.replace(model, output=out, solver=sv)


def test_streamed_series_equals_the_in_memory_one():
    model = paper("mesh.elements_per_link=2", "mesh.element_order=2", "solver.t_end_s=3.2")
    mem, st = simulate(model), simulate(_stream(model))
    assert st.storage is not None and isinstance(st.q, np.memmap)
    assert list(st.columns) == list(mem.columns)
    for k in mem.columns:
        assert np.array_equal(st.columns[k], mem.columns[k], equal_nan=True), k
    assert np.array_equal(st.q, mem.q) and np.array_equal(st.qd, mem.qd)
    assert st.summary["events"] == mem.summary["events"]


def test_streamed_run_memory_does_not_grow_with_t_end():
    """Traced peak of the run (numpy buffers included) at 1 s and at 4 s of simulated time,
    every step kept: in memory it grows by about the size of the extra series; streamed
    it stays within a fixed margin (the kernels' buffers of one call)."""
    base = paper("mesh.elements_per_link=2", "mesh.element_order=2", "solver.dt_s=1e-3")
    peaks = {}
    for on in (False, True):
        for t_end in (1.0, 4.0):
            model = _stream(base, on, t_end)
            simulate(_stream(base, on, 0.01))  # warm up (compilation, caches)
            tracemalloc.start()
            r = simulate(model)
            peaks[on, t_end] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            del r
    extra_series = 3000 * 8 * (25 + 2 * 18)  # 3000 more rows of 25 columns and q, qd (18 DOFs)
    assert peaks[False, 4.0] - peaks[False, 1.0] > 0.8 * extra_series
    assert peaks[True, 4.0] - peaks[True, 1.0] < 0.1 * extra_series


def test_streamed_result_files_round_trip(tmp_path):
    model = _stream(paper("mesh.elements_per_link=2", "mesh.element_order=2", "solver.t_end_s=1.0"))
    r = simulate(model)
    out = r.write(tmp_path / "run")
    assert (out / "q.npy").exists() and not (out / "results.nc").exists()
    back = flexdeploy.load(out)
    assert np.allclose(back.q, r.q) and np.allclose(back["theta_1_deg"], r["theta_1_deg"], rtol=1e-11)
    assert back.model.output.stream


def test_in_memory_series_grows_from_a_small_reservation(monkeypatch):
    """The in-memory recorder reserves at most ``INITIAL_BYTES`` at first and grows by
    half: with a reservation of 1024 rows a 3.2 s run (3201 rows, a lock and phase 2)
    records the same series, bit for bit; and a run that stops at its lock with a nominal
    end of 1e6 s (1e9 steps, whose full reservation would be some 200 GB) runs, and holds
    no more than twice its series."""
    model = paper("mesh.elements_per_link=2", "mesh.element_order=2", "solver.t_end_s=3.2")
    full = simulate(model)
    monkeypatch.setattr(importlib.import_module("flexdeploy.recorder").Recorder, "INITIAL_BYTES", 1)
    small = simulate(model)
    assert full.q.shape[0] > 3 * 1024
    for k in full.columns:
        assert np.array_equal(small.columns[k], full.columns[k], equal_nan=True), k
    assert np.array_equal(small.q, full.q) and np.array_equal(small.qd, full.qd)
    monkeypatch.undo()
    far = simulate(paper('model.beam_theory="rigid"', "solver.stop_at_lock=true", "solver.t_end_s=1e6"))
    assert far.events[0]["kind"] == "stop" and far.q.shape[0] < 4000
    base = far.q.base if far.q.base is not None else far.q
    assert base.shape[0] <= 2 * far.q.shape[0]
