"""The stepping of a run (flexdeploy.compiled.loop: every step by one Newton step), its
Newton-matrix policy against full Newton, the compiled kernels against their oracles, and
the two backends against each other.

The numpy backend runs the same code as the compiled one and must take the same steps; the
matrix policy (factors kept while an iteration contracts strongly) must give the results of
full Newton (a fresh matrix at every iteration) to a small multiple of the Newton tolerance.
"""

from __future__ import annotations

import dataclasses
import importlib
from unittest import mock

import numpy as np
import pytest
import testkit  # the repository root's shared helpers (on sys.path by conftest.py)

from conftest import paper
from flexdeploy import simulate
from flexdeploy.chain import Chain
from flexdeploy.recorder import Recorder

SIM = importlib.import_module("flexdeploy.simulate")


def _full_newton(model):
    """``model`` on the numpy backend with the step's own code, but a fresh Newton matrix
    at every iteration (no chord steps, no pauses): full Newton, the reference of the
    matrix policy."""
    from flexdeploy.compiled import evaluation, loop, stepper

    full = loop.interpreted(loop.advance, {**evaluation.NUMPY_EVALUATION, "THETA_CHORD": -1.0, "B_PAUSE": 0})
    with mock.patch.object(stepper, "advance_numpy", full):
        return simulate(model, backend="numpy")


def _with(model, **solver):
    return dataclasses.replace(model, solver=dataclasses.replace(model.solver, **solver))


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}/") if isinstance(v, dict) else {prefix + k: v})
    return out


@pytest.mark.parametrize("name", ["paper_rigid", "paper_timoshenko_p3", "paper_timoshenko_galpha"])
def test_matrix_policy_gives_the_full_newton_results(name):
    """The Newton-matrix policy (``newton.newton_step``: factors kept after a strong
    contraction, pauses after a poor predictor) against full Newton (a fresh matrix at every
    iteration), with ``output.every = 7`` (the recording schedule matters): the same rows at
    the same times; lock times to 1e-9 s; up to the first lock every output column to 1e-9
    of its size (energies: of the largest kinetic energy; a flexible chain's phase 1 grows a
    round-off change to about 1e-10 by the lock, test_regression.py), rates and root moments
    to 1e-8 (a change ``eps |q|`` of the coordinates is one of ``2 eps |q| / dt`` in the
    Newmark rates). After a latch of a flexible chain small differences are amplified
    (tests/test_regression.py measures by how much: 1e-9 in q, 1e-6 in the elastic rates;
    more in the root moments, which weigh the high modes), so there the columns are held to
    1e-5 of their size. Full Newton takes more factorizations."""
    model = dataclasses.replace(testkit.cases()[name], output=dataclasses.replace(
        testkit.cases()[name].output, every=7))
    model = _with(model, t_end_s=min(model.solver.t_end_s, 1.0 if "galpha" in name else 3.0))
    fast, ref = simulate(model, backend="numpy"), _full_newton(model)
    assert [e["t_s"] for e in fast.events] == pytest.approx([e["t_s"] for e in ref.events], abs=1e-9)
    assert fast.q.shape == ref.q.shape
    assert np.allclose(fast.t, ref.t, rtol=0, atol=1e-9)
    t_lock = ref.events[0]["t_s"] if ref.events else np.inf
    before = ref.t < t_lock - 1e-9
    e_scale = float(np.max(ref.columns["energy_kinetic_j"]))
    for key, col in ref.columns.items():
        scale = float(np.nanmax(np.abs(col))) if np.any(np.isfinite(col)) else 0.0
        if key.startswith("energy") or key == "work_torque_j":
            scale = e_scale
        got = fast.columns[key]
        rel = 1e-8 if ("omega" in key or "dot" in key or "moment" in key) else 1e-9
        assert np.allclose(got[before], col[before], rtol=0, atol=rel * scale + 1e-13, equal_nan=True), key
        assert np.allclose(got, col, rtol=0, atol=1e-5 * scale + 1e-13, equal_nan=True), key
    assert fast.summary["steps"] == ref.summary["steps"]
    tips_f, tips_r = _flat(fast.summary["max_abs_tip_deflection_m"]), _flat(ref.summary["max_abs_tip_deflection_m"])
    assert tips_f.keys() == tips_r.keys()
    for k in tips_r:
        assert tips_f[k] == pytest.approx(tips_r[k], rel=1e-6, abs=1e-15), k
    if name != "paper_rigid":
        assert fast.summary["newton_matrix_factorizations"] < ref.summary["newton_matrix_factorizations"]


def test_kept_newton_matrix_is_close_and_factors_rarely():
    """``solver.newton_matrix = "reuse"`` on the paper case (2 quadratic elements per link,
    phase 1): the lock time within 1e-6 s and the lock angle within 1e-6 rad of the full
    Newton's, with a factorization in fewer than half of the steps and fewer than half of
    the full Newton's (which factors about once per step: 0.36 of it here)."""
    base = testkit.cases()["paper_timoshenko_p3"]
    model = _with(base, newton_rtol=1e-10, newton_atol=1e-12, lock_tol_rad=1e-10, stop_at_lock=True, t_end_s=3.5)
    full = simulate(model)
    kept = simulate(_with(model, newton_matrix="reuse"))
    assert abs(kept.events[0]["t_s"] - full.events[0]["t_s"]) < 1e-6
    assert abs(np.radians(kept.events[0]["theta_1_deg"] - full.events[0]["theta_1_deg"])) < 1e-6
    assert kept.summary["newton_matrix_factorizations"] < 0.5 * kept.summary["steps"]
    assert kept.summary["newton_matrix_factorizations"] < 0.5 * full.summary["newton_matrix_factorizations"]


@pytest.mark.parametrize("name", ["paper_timoshenko_p3", "paper_timoshenko_galpha", "paper_modes_6"])
def test_estimated_stop_saves_solves_and_stays_near_the_converged_state(name):
    """``solver.newton_stop = "estimate"`` (stop where the error left, estimated from the
    contraction, is below the tolerance) against the default (stop at an increment below it),
    at the default tolerance, through the first lock: at most 80 % of the linear solves a
    step (measured 71-76 %), the same steps and events, the lock time within 1e-4 s
    (measured 4e-6 to 3e-5 s), the joint angles within 1e-4 of their size (measured up to
    1.4e-5) and the tip deflections before the lock within 2e-3 (measured up to 3.4e-4: the
    unresolved modes' ringing). Errors left at the tolerance grow through phase 1 as a
    round-off change does (tests/test_regression.py). The numpy backend takes the same
    steps with it."""
    short = ["mesh.elements_per_link=2", "solver.dt_s=1e-3", "solver.t_end_s=3.0"]
    model = {"paper_timoshenko_p3": paper(*short),
             "paper_timoshenko_galpha": paper('solver.scheme="generalized-alpha"', *short),
             "paper_modes_6": paper('model.reduction="modes"', "model.modes_per_link=6", *short[1:])}[name]
    model = _with(model, stop_at_lock=True)
    ref, est = simulate(model), simulate(_with(model, newton_stop="estimate"))
    assert est.summary["steps"] == ref.summary["steps"] and len(est.events) == len(ref.events) == 1
    assert est.summary["newton_iterations_per_step"] <= 0.8 * ref.summary["newton_iterations_per_step"]
    assert abs(est.events[0]["t_s"] - ref.events[0]["t_s"]) < 1e-4
    for key, bound in (("theta_1_deg", 1e-4), ("theta_2_deg", 1e-4), ("tip_w_1_m", 2e-3), ("tip_w_2_m", 2e-3)):
        scale = float(np.max(np.abs(ref.columns[key])))
        assert np.max(np.abs(est.columns[key][:-1] - ref.columns[key][:-1])) < bound * scale, key
    slow = simulate(_with(model, newton_stop="estimate", t_end_s=0.5), backend="numpy")
    fast = simulate(_with(model, newton_stop="estimate", t_end_s=0.5))
    assert slow.summary["steps"] == fast.summary["steps"]
    assert slow.summary["newton_iterations"] == pytest.approx(fast.summary["newton_iterations"], rel=0.01)
    assert np.max(np.abs(slow.q - fast.q)) < 1e-8 * np.max(np.abs(fast.q))


def test_assembly_from_inertia_invariants_is_the_point_sum():
    """R and the Newton matrix from the per-link invariants (assembly.assemble, what
    runs) equal the point-by-point sums (the same assembly with ``points``) to
    round-off, on every reference case and for the residual-only evaluation too."""
    from flexdeploy.compiled import (
        assembly,
        layout,
    )

    for name, model in testkit.cases().items():
        ch = Chain(model)
        rng = np.random.default_rng(3)
        q, qd, qdd = (rng.normal(0, 0.3, ch.n_q) for _ in range(3))
        nq = ch.n_q
        R_pts, A_pts = np.empty(nq), np.zeros((nq, nq))
        R_inv, A_inv, R_res = np.empty(nq), np.zeros((nq, nq)), np.empty(nq)
        sc = layout.new_scratch(ch._layout)  # one workspace for every call, as in a run
        pts = layout.build_points(ch)
        for c in ((1.0, 2e3, 4e6), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
            q, qd, qdd = q + 0.1, 1.1 * qd, qdd[::-1].copy()
            assembly.assemble(ch._layout, sc, q, qd, qdd, *c, R_pts, A_pts, True, False, False, pts)
            assembly.assemble(ch._layout, sc, q, qd, qdd, *c, R_inv, A_inv, True, False, False, None)
            assembly.assemble(ch._layout, sc, q, qd, qdd, *c, R_res, A_inv.copy(), False, False, False, None)
            inertia = np.max(np.abs(ch.inertia_force(q, qd, qdd)))
            assert np.max(np.abs(R_inv - R_pts)) <= 1e-14 * inertia, name
            assert np.array_equal(R_res, R_inv), name
            assert np.max(np.abs(A_inv - A_pts)) <= 1e-13 * np.max(np.abs(A_pts)), name


def test_newton_matrix_pattern_holds_every_entry_written():
    """The assembly resets only its pattern (``Layout.Z_ptr``, ``Z_idx``) of the Newton
    matrix: on every reference case, an 8-link chain and a mode-reduced model, at a random
    state, nothing is written outside it (those entries stay zero, and a second assembly
    into the same array gives the same matrix instead of adding to them)."""
    from conftest import chain_model
    from flexdeploy import load_model
    from flexdeploy.compiled import (
        assembly,
        layout,
    )

    models = dict(testkit.cases())
    models["chain8_timoshenko"] = chain_model(8, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=1.0)
    models["paper_reduced"] = load_model(overrides=['model.reduction="modes"', "model.modes_per_link=4"])[0]
    for name, model in models.items():
        ch = Chain(model)
        nq = ch.n_q
        Z_ptr, Z_idx = ch._layout.Z_ptr, ch._layout.Z_idx
        inside = np.zeros((nq, nq), dtype=bool)
        inside[np.repeat(np.arange(nq), np.diff(Z_ptr)), Z_idx] = True
        rng = np.random.default_rng(5)
        q, qd, qdd = (rng.normal(0, 0.3, nq) for _ in range(3))
        sc = layout.new_scratch(ch._layout)
        R, A = np.empty(nq), np.zeros((nq, nq))
        assembly.assemble(ch._layout, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, A, True, False, False, None)
        first = A.copy()
        assembly.assemble(ch._layout, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, A, True, False, False, None)
        assert np.array_equal(A, first), name
        assert not np.any(first[~inside]), name
        assert np.count_nonzero(first[inside]) > 0.5 * inside.sum(), name  # the pattern is not padded out


def test_matrix_pattern_of_a_long_chain_is_sparse():
    """For 16 links the pattern holds a fraction of the n_q^2 entries (the frame-own blocks
    grow as N^2, the dense matrix as (25 N)^2)."""
    from conftest import chain_model

    ch = Chain(chain_model(16, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=1.0))
    assert ch._layout.Z_idx.size < 0.25 * ch.n_q ** 2


def test_blas_runs_single_threaded_inside_simulate(monkeypatch):
    """``simulate`` limits BLAS to one thread (the Schur update's product is small) with a
    thread-pool controller made once; the limit holds inside the run, on every run, for
    numpy's BLAS and scipy's, and is lifted after it."""
    import scipy.linalg  # noqa: F401  (its BLAS loaded too)
    import threadpoolctl

    def blas_threads():
        return [p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]

    seen = []
    real = SIM._simulate

    def spy(*args):
        seen.append((blas_threads(), SIM._blas_controller()))
        return real(*args)

    monkeypatch.setattr(SIM, "_simulate", spy)
    model = dataclasses.replace(testkit.cases()["paper_rigid"], solver=dataclasses.replace(
        testkit.cases()["paper_rigid"].solver, t_end_s=0.05))
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        simulate(model)
        simulate(model)
        assert blas_threads() == before
    assert len(seen) == 2 and all(n == 1 for run, _ in seen for n in run) and seen[0][0]
    assert seen[0][1] is seen[1][1]  # one controller, made once


_BLAS_CHILD = """
import json, sys
import threadpoolctl
import testkit
import importlib
SIM = importlib.import_module("flexdeploy.simulate")
model = testkit.paper("mesh.elements_per_link=1", "solver.t_end_s=2e-3")
SIM.simulate(model)
before = "scipy.linalg" in sys.modules
import scipy.linalg
seen = []
real = SIM._simulate
def spy(*args):
    seen.append([p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"])
    return real(*args)
SIM._simulate = spy
with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
    SIM.simulate(model)
print(json.dumps([before, seen, len(SIM._THREADPOOLS)]))
"""


def test_blas_limit_takes_in_scipys_blas_once_it_is_loaded():
    """A plain run imports no scipy.linalg, so its controller knows numpy's BLAS alone; the
    first run after scipy.linalg's import (which loads scipy's BLAS) limits both."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(testkit.ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", _BLAS_CHILD], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    before, seen, controllers = json.loads(r.stdout.strip().splitlines()[-1])
    assert before is False and controllers == 2
    assert len(seen) == 1 and len(seen[0]) == 2 and all(n == 1 for n in seen[0])


@pytest.mark.timeout(1800)  # (the low-rank arrowhead's own build of the step kernel)
@pytest.mark.parametrize("lowrank", [True, False])
def test_long_chain_compiled_step_matches_the_numpy_reference(lowrank, monkeypatch):
    """An 8-link chain (border of 22 coordinates: the low-rank arrowhead inside the compiled
    Newton step, or with it switched off the dense couplings)
    against the numpy backend (the same steps on the numpy evaluation, a dense LU): the
    same states over 30 steps, to the Newton tolerance (1e-10 of the largest coordinate; the
    rates to 1e-7, Newmark's ``2 / h`` times that), and Newton contracting as fast as it should (a wrong border
    solve that still contracts would need many more iterations)."""
    from conftest import chain_model
    from flexdeploy.compiled import ordering

    if not lowrank:
        monkeypatch.setattr(ordering, "LOWRANK_MIN_BORDER", 10**9)
    model = chain_model(8, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=0.03)
    ch = Chain(model)
    assert ordering.use_lowrank(ch._layout) == lowrank
    _, arrow = ch.arrow_order(np.arange(ch.n_q))
    blk_nb, n_border = arrow.blk_nb, ch.n_q - arrow.n_int
    assert n_border == 22 and blk_nb.max() >= 8
    fast = simulate(model)
    ref = simulate(model, backend="numpy")
    assert fast.summary["steps"] == ref.summary["steps"] == 30
    assert fast.summary["step_cuts"] == 0 and fast.summary["newton_iterations_per_step"] < 4.0
    assert np.max(np.abs(fast.q - ref.q)) < 1e-10 * np.max(np.abs(ref.q))
    assert np.max(np.abs(fast.qd - ref.qd)) < 1e-7 * np.max(np.abs(ref.qd))


@pytest.mark.parametrize("name", ["paper_rigid", "paper_timoshenko_p3", "paper_timoshenko_galpha",
                                  "chain3_eb_kitchen_sink"])
def test_numpy_backend_takes_the_same_steps(name):
    """``backend="numpy"`` runs the step's own code (predictor, Newton-matrix policy, lock
    checks, lock location, latch) with the numpy evaluation in place of the compiled one:
    the same steps, step cuts, lock-location trials and phases; Newton solves and
    factorizations within 1 % (round-off in the evaluation moves a contraction across a
    threshold now and then: measured 0 to 0.3 %); lock times within 1e-9 s and the states
    within 1e-9 of their size (measured 2e-11 s and 7e-11 on the reference cases). A
    different Newton policy on one side would miss the counts by far more: with every step
    taken by the full Newton iteration (GeneralizedAlpha.step) these cases need 4 to 23 %
    more or fewer solves."""
    model = testkit.cases()[name]
    fast, ref = simulate(model), simulate(model, backend="numpy")
    for key in ("steps", "step_cuts", "lock_location_trial_steps", "phases"):
        assert fast.summary[key] == ref.summary[key], key
    for key in ("newton_iterations", "newton_matrix_factorizations"):
        assert abs(fast.summary[key] - ref.summary[key]) <= 0.01 * ref.summary[key], key
    assert [e["joint"] for e in fast.events] == [e["joint"] for e in ref.events]
    assert [e["t_s"] for e in fast.events] == pytest.approx([e["t_s"] for e in ref.events], abs=1e-9)
    assert fast.q.shape == ref.q.shape
    assert np.max(np.abs(fast.q - ref.q)) <= 1e-9 * np.max(np.abs(ref.q))


def test_numpy_loop_is_the_compiled_loop_code_interpreted():
    """``loop.advance_numpy`` is :func:`loop.advance`'s code object run by the interpreter:
    every function it reaches is the same code as a compiled one, the evaluation's names
    resolve to the numpy implementations, and no compiled function is left to call."""
    from types import FunctionType

    from numba.core.registry import CPUDispatcher

    from flexdeploy.compiled import evaluation, loop

    assert loop.advance_numpy.__code__ is loop.advance.py_func.__code__
    seen, todo = set(), [loop.advance_numpy]
    while todo:
        f = todo.pop()
        if f.__code__ in seen:
            continue
        seen.add(f.__code__)
        for name in f.__code__.co_names:
            g = f.__globals__.get(name)
            assert not isinstance(g, CPUDispatcher), (f.__name__, name)
            if name in evaluation.NUMPY_EVALUATION:
                assert g is evaluation.NUMPY_EVALUATION[name]
            elif isinstance(g, FunctionType) and g.__module__.startswith("flexdeploy."):
                todo.append(g)
    names = {c.co_name for c in seen}
    assert {"advance", "newton_step", "newmark_predictor", "state_from_free", "max_abs", "increment_tolerance",
            "crossing", "consistent_accelerations", "_accept"} <= names


@pytest.mark.parametrize("dt, max_solves", [(2.5e-4, 2.7), (1e-3, 3.3)])
def test_newton_starts_at_the_predictor_where_it_serves(dt, max_solves):
    """The default Newton start (``newton.newton_step``): at dt 2.5e-4 the
    predictor is good and the matrix is evaluated at it, so a step takes one factorization
    and fewer solves than the corrector start's three (2.4 over this second); at dt 1e-3
    it is poorer, a start at the predictor alone would take 3.8 solves and 1.2
    factorizations per step, and the pauses keep it at the corrector start's count."""
    from flexdeploy import load_model

    model = load_model(overrides=[f"solver.dt_s={dt}", "solver.t_end_s=1.0"])[0]
    s = simulate(model).summary
    assert s["newton_iterations_per_step"] < max_solves
    assert s["newton_matrix_factorizations"] < 1.02 * s["steps"]


def test_diagonal_products_are_the_matrix_products():
    """The products by diagonals (``Layout.D_off``, ``D_val``; elastic_products._band_products)
    are ``M_E x, G_E x, K x, C x`` of the chain's matrices, to round-off, with damping active;
    ``tangent`` and ``damped`` add exactly their products. For the smallest flexible models
    too (3 links x 2 elements), and a rigid chain has no diagonals."""
    from conftest import chain_model
    from flexdeploy.compiled import elastic_products

    kitchen = testkit.cases()["chain3_eb_kitchen_sink"]
    base = chain_model(4, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=1.0)
    damped = dataclasses.replace(base, rayleigh_mass_1_s=0.5, rayleigh_stiffness_s=1e-4)
    for model in (damped, kitchen):
        ch = Chain(model)
        lay, nq = ch._layout, ch.n_q
        assert lay.D_off.size > 0 and np.any(lay.D_val[3])
        # the matrices on the diagonals, back as dense ones
        X = np.zeros((4, nq, nq))
        for d, o in enumerate(lay.D_off):
            r = np.arange(max(0, -o), min(nq, nq - o))
            X[:, r, r + o] = lay.D_val[:, d, r]
        assert np.array_equal(X[2], ch.K) and np.array_equal(X[3], ch.C_damp)
        rng = np.random.default_rng(7)
        q, qd, qdd = (rng.normal(0, 0.3, nq) for _ in range(3))
        for tangent, is_damped in ((True, True), (False, False)):
            y = np.full((8, nq), np.nan)
            elastic_products._band_products(lay.D_off, lay.D_val, q, qd, qdd, *y, tangent, is_damped)
            want = [X[0] @ q, X[1] @ q, X[0] @ qd if tangent else 0.0, X[1] @ qd, X[0] @ qdd,
                    X[1] @ qdd if tangent else 0.0, X[2] @ q, X[3] @ qd if is_damped else 0.0]
            for got, w in zip(y, want):
                np.testing.assert_allclose(got, w, rtol=1e-13, atol=1e-13 * np.max(np.abs(X)))
    rigid = Chain(chain_model(3, "rigid", t_end=1.0))
    assert rigid._layout.D_off.size == 0


def test_gather_with_clear_leaves_the_newton_matrix_zero(monkeypatch):
    """Where the compiled step skips the assembly's reset (``evaluation.newton_matrix``):
    gathering with ``clear`` and zeroing ``arrow_leftover`` leaves ``A`` all zero, with every
    coordinate free and with a joint locked (whose pattern entries the gather does not
    read), and the next assembly into it (with ``a_zero``: no reset) is bit for
    bit a fresh one. (The dense-coupled arrowhead; the low-rank one:
    ``test_lowrank_arrowhead_is_the_newton_matrix``.)"""
    from conftest import chain_model
    from flexdeploy.compiled import (
        arrowhead,
        assembly,
        layout,
        ordering,
    )

    monkeypatch.setattr(ordering, "LOWRANK_MIN_BORDER", 10**9)
    ch = Chain(chain_model(8, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=0.03))
    assert not ordering.use_lowrank(ch._layout)
    lay, nq = ch._layout, ch.n_q
    rng = np.random.default_rng(11)
    for free in (np.arange(nq), np.array([k for k in range(nq) if k != 3])):
        perm, arrow = ch.arrow_order(free)
        left = ordering.arrow_leftover(lay, perm, arrow)
        assert (left.shape[0] > 0) == (free.size < nq)
        sc = layout.new_scratch(lay)
        A, R, Af = np.zeros((nq, nq)), np.empty(nq), np.zeros((perm.size, perm.size))
        for _ in range(2):
            q, qd, qdd = (rng.normal(0, 0.3, nq) for _ in range(3))
            # A is all zero: the assembly skips its reset
            assembly.assemble(lay, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, A, True, True, False, None)
            fresh = np.zeros((nq, nq))
            assembly.assemble(lay, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, fresh, True, False, False, None)
            assert np.array_equal(A, fresh)
            want = np.zeros_like(Af)
            arrowhead.gather_arrow(fresh, perm, arrow, want)
            arrowhead.gather_arrow(A, perm, arrow, Af, True)
            assert np.array_equal(Af, want)
            assert np.any(A) == (free.size < nq)  # what the gather leaves: the locked joint's entries
            A[left[:, 0], left[:, 1]] = 0.0
            assert not np.any(A)


def _lowrank_chain(n, theory="timoshenko", tip_J=2e-5, **kw):
    """``chain_model(n)`` with cubic elements and a tip rotary inertia on every link (the
    last link's tip rotation, in no frame, is then in a rotary-inertia group)."""
    import dataclasses

    from conftest import chain_model

    m = chain_model(n, theory=theory, n_el=4 if theory == "timoshenko" else 3, order=3, dt=1e-3, **kw)
    links = tuple(dataclasses.replace(lk, tip_rotary_inertia_kg_m2=tip_J) for lk in m.links)
    return dataclasses.replace(m, links=links)


def _lowrank_full(Af, arrow, lr):
    """The free Newton matrix that :func:`lowrank.gather_lowrank`'s output stands for."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    Xr, Xl, YrT, Yl, Ul = lr.Xr, lr.Xl, lr.YrT, lr.Yl, lr.Ul
    W = np.zeros_like(Af)
    W[n_int:, n_int:] = Af[n_int:, n_int:]
    for b, (lo, hi, hb, nb) in enumerate(zip(blk_lo, blk_hi, blk_hb, blk_nb)):
        for k in range(lo, hi):
            c = slice(max(lo, k - hb), min(hi, k + hb + 1))
            W[k, c] = Af[k, c]
        W[lo:hi, n_int:n_int + nb] = Xr[lo:hi] @ YrT[b][:, :nb]
        W[n_int:n_int + nb, lo:hi] = Yl[b][:nb] @ Xl[lo:hi].T
        W[n_int:n_int + nb, n_int:n_int + nb] += Ul[b][:nb] @ YrT[b][:3, :nb]  # the link's frame-frame block
    return W


@pytest.mark.parametrize("theory", ["timoshenko", "euler-bernoulli"])
def test_lowrank_arrowhead_is_the_newton_matrix(theory):
    """The low-rank arrowhead (``ordering.use_lowrank``: 8 links, a border of 22): assembled
    with ``lowrank`` (the interior DOFs' couplings with the frame columns not
    written, their rank-3 factors kept instead) and gathered by ``gather_lowrank``, the band
    blocks, the border block and the factors ``Xr YrT^T``, ``Yl Xl^T`` and (the links'
    frame-frame blocks) ``Ul YrT^T`` are the dense assembly's free matrix to round-off,
    with every coordinate free and with joints locked;
    with ``clear`` and ``arrow_leftover`` A is all zero after the gather; its factorization
    (``evaluation.newton_matrix``) solves the system as a dense solve does."""
    from flexdeploy.compiled import (
        assembly,
        evaluation,
        free_system,
        layout,
        loop,
        lowrank,
        ordering,
    )

    ch = Chain(_lowrank_chain(8, theory, t_end=0.03))
    lay, nq = ch._layout, ch.n_q
    assert ordering.use_lowrank(lay)
    # each rotary inertia (joint i, then tip i) turns with link i: its frame-frame part
    # goes into that link's Uc
    assert np.array_equal(layout.new_scratch(lay).rc_link, np.repeat(np.arange(8), 2))
    rng = np.random.default_rng(5)
    for free in (np.arange(nq), np.array([k for k in range(nq) if k not in (2, 5)])):
        perm, arrow = ch.arrow_order(free)
        last_tip_rotation = [k for k in lay.rc[-1] if k >= lay.sl_lo[-1]]
        assert last_tip_rotation and set(last_tip_rotation) <= set(perm[arrow.n_int:])  # in the border
        lr = ordering.lowrank_structure(lay, perm, arrow)
        left = ordering.arrow_leftover(lay, perm, arrow)
        q = ch.initial_state()[0] + rng.normal(0, 1e-2, nq)
        qd, qdd = rng.normal(0, 0.3, nq), rng.normal(0, 0.3, nq)
        R_ref, A_ref = np.empty(nq), np.zeros((nq, nq))
        assembly.assemble(lay, layout.new_scratch(lay), q, qd, qdd, 1.0, 2e3, 4e6, R_ref, A_ref, True, False, False,
                          None)
        want = A_ref[np.ix_(perm, perm)]
        sc = layout.new_scratch(lay)
        R, A, Af = np.empty(nq), np.zeros((nq, nq)), np.zeros((perm.size, perm.size))
        assembly.assemble(lay, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, A, True, False, True, None)
        assert np.array_equal(R, R_ref)
        lowrank.gather_lowrank(A, perm, arrow, Af, lr, lay, sc, True)
        A[left[:, 0], left[:, 1]] = 0.0
        assert not np.any(A)
        got = _lowrank_full(Af, arrow, lr)
        assert np.max(np.abs(got - want)) <= 1e-13 * np.max(np.abs(want))
        # every structural zero of the form is a zero of the dense matrix
        assert np.array_equal(got != 0, (want != 0) | (got != 0)) and np.all(want[got == 0] == 0)
        wk = loop.new_workspace(lay, perm, arrow)
        ws = wk.newton
        assert wk.lowrank is not None  # the low-rank factors
        kind = evaluation.newton_matrix(lay, perm, arrow, ws, wk.lowrank, q, qd, qdd, 1.0, 2e3, 4e6)
        assert kind == free_system.ARROW
        x = -ws.Rf.copy()
        free_system.apply_free_inplace(ws.Af, arrow, ws.factors, x, wk.lowrank, kind)
        sol = np.linalg.solve(want, -R_ref[perm])
        assert np.max(np.abs(x - sol)) <= 1e-9 * np.max(np.abs(sol))


def test_lowrank_run_is_the_dense_run(monkeypatch):
    """An 8-link chain through its latches, with the low-rank arrowhead and with the dense
    one: the same lock times and states to the Newton tolerance's round-off."""
    from flexdeploy.compiled import (
        ordering,
    )

    model = _lowrank_chain(8, "timoshenko", t_end=1.4)
    runs = []
    for thr in (ordering.LOWRANK_MIN_BORDER, 10**9):
        monkeypatch.setattr(ordering, "LOWRANK_MIN_BORDER", thr)
        assert ordering.use_lowrank(Chain(model)._layout) == (thr < 10**9)
        runs.append(SIM.simulate(model))
    a, b = runs
    la, lb = a.lock_events, b.lock_events
    assert len(la) == len(lb) >= 1 and la[0]["t_s"] < 1.2  # steps with a joint locked after it
    for ea, eb in zip(la, lb):
        assert ea["joint"] == eb["joint"] and abs(ea["t_s"] - eb["t_s"]) <= 1e-9
    assert np.asarray(a.q).shape == np.asarray(b.q).shape
    assert np.max(np.abs(np.asarray(a.q) - np.asarray(b.q))) <= 1e-7
    # a wrong Newton matrix still converges to the same states, only more slowly (a review
    # found 5478 and 10008 iterations against 5249 with two faults put into the form)
    na, nb = a.summary["newton_iterations"], b.summary["newton_iterations"]
    assert na <= 1.01 * nb


@pytest.mark.parametrize("kind", ["eb_mixed", "modes_mid_tip", "modes_no_tip", "timo_p2_no_joint_J"])
def test_lowrank_solve_on_mixed_models(kind):
    """The low-rank factorization solves the dense Newton system on models that mix its
    cases: tip and joint rotary inertias on some links only, mode-reduced links, friction
    torques, gravity and damping; with joints locked (one, the first, all but the first),
    and twice in the same workspace at different coefficients (nothing stale)."""
    from conftest import chain_model
    from flexdeploy.compiled import (
        assembly,
        evaluation,
        free_system,
        layout,
        loop,
        ordering,
    )

    n, timo = 5, kind == "timo_p2_no_joint_J"
    m = chain_model(n, theory="timoshenko" if timo else "euler-bernoulli", n_el=2 if timo else 4,
                    order=2 if timo else 3, dt=1e-3, t_end=0.03)
    tip_J = {"eb_mixed": [2e-5, 0, 3e-5, 0, 0], "modes_mid_tip": [0, 0, 2e-5, 0, 0],
             "modes_no_tip": [0] * n, "timo_p2_no_joint_J": [0, 1e-5, 0, 1e-5, 0]}[kind]
    joint_J = [0.0] * n if timo else [2e-4, 0, 2e-4, 0, 1e-4]
    links = tuple(dataclasses.replace(lk, tip_rotary_inertia_kg_m2=J) for lk, J in zip(m.links, tip_J))
    joints = tuple(dataclasses.replace(j, rotary_inertia_kg_m2=J, torque_model="friction", torque_nm=0.01)
                   for j, J in zip(m.joints, joint_J))
    m = dataclasses.replace(m, links=links, joints=joints, gravity_m_s2=(0.3, -9.81), rayleigh_mass_1_s=0.5,
                            rayleigh_stiffness_s=1e-4, reduction="modes" if kind.startswith("modes") else "none",
                            modes_per_link=4)
    ch = Chain(m)
    lay, nq = ch._layout, ch.n_q
    assert ordering.use_lowrank(lay)
    rng = np.random.default_rng(3)
    for locked in ([], [2], [0], list(range(1, n))):
        free = np.array([k for k in range(nq) if k not in locked])
        perm, arrow = ch.arrow_order(free)
        wk = loop.new_workspace(lay, perm, arrow)
        ws = wk.newton
        assert wk.lowrank is not None and wk.lowrank.link.size  # interior blocks: the low-rank form
        for c_v, c_qdd in ((2e3, 4e6), (1e2, 1e4)):
            q = ch.initial_state()[0] + rng.normal(0, 0.1, nq)
            qd, qdd = rng.normal(0, 1.0, nq), rng.normal(0, 1.0, nq)
            R, A = np.empty(nq), np.zeros((nq, nq))
            assembly.assemble(lay, layout.new_scratch(lay), q, qd, qdd, 1.0, c_v, c_qdd, R, A, True, False, False,
                              None)
            kind = evaluation.newton_matrix(lay, perm, arrow, ws, wk.lowrank, q, qd, qdd, 1.0, c_v, c_qdd)
            assert kind == free_system.ARROW and wk.lowrank is not None
            x = -ws.Rf.copy()
            free_system.apply_free_inplace(ws.Af, arrow, ws.factors, x, wk.lowrank, kind)
            sol = np.linalg.solve(A[np.ix_(perm, perm)], -R[perm])
            assert np.max(np.abs(x - sol)) <= 1e-9 * np.max(np.abs(sol))


def test_compiled_output_rows_are_the_numpy_rows():
    """The output rows by the compiled kernel (``outputs.output_rows``, what a run on the
    numba backend records) equal those of the numpy path (``Recorder.rows_of`` on the
    numpy reference chain) to round-off, column by column, for the same states: with
    gravity, damping work and latch losses in the energy balance, rigid links (root moment
    NaN), engaged compliant latches (their torques, springs and dampers), and the initial
    energy taken from the first row of the first batch."""
    from flexdeploy import load_model

    cases = [testkit.cases()["chain3_eb_kitchen_sink"], load_model()[0],
             load_model(overrides=['model.beam_theory="rigid"'])[0],
             load_model(overrides=['joints.2.latch="compliant"', "joints.2.latch_stiffness_nm_per_rad=50",
                                   "joints.2.latch_damping_nms_per_rad=0.5", "joints.2.latch_backlash_deg=0.5",
                                   "joints.*.damping_nms_per_rad=0.01"])[0]]
    for model in cases:
        ch_fast, ch_ref = Chain(model), Chain(model, backend="numpy")
        rng = np.random.default_rng(2)
        q0, _ = ch_fast.initial_state()
        Q = q0 + rng.normal(0, 1e-2, (5, ch_fast.n_q))
        QD = rng.normal(0, 0.5, (5, ch_fast.n_q))
        t = np.linspace(0, 1, 5)
        rows = []
        for ch in (ch_fast, ch_ref):
            rec = Recorder(ch)
            flows = np.random.default_rng(4).normal(size=(5, rec.flows.n_flows))
            ch.joint_state.engaged[:] = True  # the compliant latches' laws on
            ch.joint_state.friction[:] = 0.01
            rows.append((rec.rows_of(t, Q, QD, flows, 2, 0.125), rec.e0, rec.max_residual))
        (a, e0a, ma), (b, e0b, mb) = rows
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
        a, b = np.nan_to_num(a), np.nan_to_num(b)
        assert np.max(np.abs(a - b) / (np.max(np.abs(b), axis=0) + 1e-300)) < 1e-12
        assert abs(e0a - e0b) <= 1e-12 * abs(e0b) and abs(ma - mb) <= 1e-9 * mb


@pytest.mark.parametrize("name", ["chain3_eb_kitchen_sink", "paper", "chain8_lowrank"])
def test_newton_matrix_dense_fallback_factors_the_matrix_itself(name):
    """``evaluation.newton_matrix`` with a zero first interior pivot (``c_qdd`` found by
    bisection): the arrowhead elimination gives up and the dense fallback must factor the
    Newton matrix of the iterate, from the ``A`` the gather cleared (a small chain, the
    paper case, the low-rank arrowhead). The increment it gives is the dense solve's, and an
    assembly after it is a fresh one."""
    from flexdeploy import load_model
    from flexdeploy.compiled import (
        assembly,
        evaluation,
        free_system,
        layout,
        loop,
        ordering,
    )

    model = {"paper": lambda: load_model()[0], "chain8_lowrank": lambda: _lowrank_chain(8, t_end=0.03)}.get(
        name, lambda: testkit.cases()[name])()
    ch = Chain(model)
    # the low-rank arrowhead: its fallback assembles the couplings it does not keep in A
    assert ordering.use_lowrank(ch._layout) == (name == "chain8_lowrank")
    lay, nq = ch._layout, ch.n_q
    perm, arrow = ch.arrow_order(np.arange(nq))
    rng = np.random.default_rng(1)
    q = ch.initial_state()[0] + rng.normal(0, 1e-2, nq)
    qd, qdd = rng.normal(0, 0.3, nq), rng.normal(0, 0.3, nq)

    def fresh(c_qdd):
        R, A = np.empty(nq), np.zeros((nq, nq))
        assembly.assemble(lay, layout.new_scratch(lay), q, qd, qdd, 1.0, 2e3, c_qdd, R, A, True, False, False, None)
        return R, A

    p0 = perm[0]
    lo, hi = -1e11, 0.0
    assert fresh(lo)[1][p0, p0] * fresh(hi)[1][p0, p0] < 0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fresh(mid)[1][p0, p0] * fresh(lo)[1][p0, p0] > 0 else (lo, mid)
    c_qdd = lo if abs(fresh(lo)[1][p0, p0]) < abs(fresh(hi)[1][p0, p0]) else hi
    R_ref, A_ref = fresh(c_qdd)
    wk = loop.new_workspace(lay, perm, arrow)
    ws = wk.newton
    assert (wk.lowrank is not None) == (name == "chain8_lowrank")
    for _ in range(2):  # the second time from what the first left in A
        kind = evaluation.newton_matrix(lay, perm, arrow, ws, wk.lowrank, q, qd, qdd, 1.0, 2e3, c_qdd)
        fac = ws.factors
        assert kind == free_system.DENSE  # the dense fallback
        assert not np.any(ws.A)  # and A cleared after it, as after the arrowhead's gather
        x = -ws.Rf.copy()
        free_system.apply_free_inplace(ws.Af, arrow, fac, x, wk.lowrank, kind)
        want = np.linalg.solve(A_ref[np.ix_(perm, perm)], -R_ref[perm])
        assert np.max(np.abs(x - want)) <= 1e-8 * np.max(np.abs(want))
