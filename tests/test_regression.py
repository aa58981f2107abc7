"""Optimized code gives the results of the code before optimizing, to round-off.

``tests/data/reference_results.npz`` was written by ``benchmarks/make_reference.py`` from
the numpy implementation before any performance work; the cases are defined there. Each
case is compared on its lock times, lock energy losses, final coordinates and rates and
energy-balance residual, to 1e-10 relative to the size of each quantity (for a vector:
to its largest entry, so that tiny elastic coordinates are not held to a bound below
round-off of the joint angles they share a state with; the energy residual relative to
the largest kinetic energy of the run, of which it is a small difference).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import make_reference  # noqa: E402

RTOL = 1e-10
REF = np.load(ROOT / "tests" / "data" / "reference_results.npz")
CASES = make_reference.cases()


def _close(name: str, key: str, got, ref, scale: float | None = None) -> None:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    assert got.shape == ref.shape, f"{name}/{key}: shape {got.shape} != {ref.shape}"
    s = scale if scale is not None else float(np.max(np.abs(ref), initial=0.0))
    err = float(np.max(np.abs(got - ref), initial=0.0))
    assert err <= RTOL * s + 1e-300, f"{name}/{key}: |diff| {err:.3e} > {RTOL:g} x {s:.3e}"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_same_results_as_before_optimizing(name):
    got = make_reference.run(CASES[name])
    ref = {k.split("/", 1)[1]: REF[k] for k in REF.files if k.startswith(name + "/")}
    assert np.array_equal(got["lock_joint"], ref["lock_joint"])
    for key in ("lock_t", "lock_energy_lost", "q_final", "qd_final"):
        _close(name, key, got[key], ref[key])
    e_scale = float(ref["energy_kinetic_max"])
    for key in ("energy_residual_final", "energy_residual_max"):
        _close(name, key, got[key], ref[key], e_scale)
