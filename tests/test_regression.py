"""Optimized code gives the results of the code before optimizing, to round-off.

``tests/data/reference_results.npz`` was written by ``benchmarks/testkit.py`` from
the numpy implementation before any performance work (its ``_origin`` entry says so); the
cases are defined in ``testkit.py``, with the Newton and lock tolerances tightened to round-off
so that the results do not depend on where an iteration happened to stop.

Each case is compared on its lock times, lock energy losses, final coordinates and rates
and energy-balance residual, to ``1e-10`` relative to the size of each quantity (a vector:
its largest entry; energies: the largest kinetic energy of the run) -- or, where larger,
to ``ROUNDOFF_FACTOR`` times the change the *reference* code itself shows when its initial
angles are moved by 1e-15 relative (stored in the file). That second bound matters only
for the flexible paper cases run through the latch: the latch turns a 1e-10 difference
in phase 1 into 1e-9 in q and 1e-6 in the elastic rates, in the reference code as much as
in any other order of the same floating-point sums.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import testkit

from flexdeploy.chain import Chain

ROOT = Path(__file__).resolve().parents[1]

RTOL = 1e-10
ROUNDOFF_FACTOR = 30.0
REF = np.load(ROOT / "tests" / "data" / "reference_results.npz")
CASES = testkit.cases()


def _close(name: str, key: str, got, ref, scale: float, roundoff: float) -> None:
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    assert got.shape == ref.shape, f"{name}/{key}: shape {got.shape} != {ref.shape}"
    err = float(np.max(np.abs(got - ref), initial=0.0))
    bound = max(RTOL * scale, ROUNDOFF_FACTOR * roundoff) + 1e-300
    assert err <= bound, f"{name}/{key}: |diff| {err:.3e} > {bound:.3e} (scale {scale:.3e}, round-off {roundoff:.3e})"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_same_results_as_before_optimizing(name):
    got = testkit.run(CASES[name])
    ref = {k.split("/", 1)[1]: REF[k] for k in REF.files if k.startswith(name + "/")}
    assert np.array_equal(got["lock_joint"], ref["lock_joint"])
    assert int(got["step_cuts"]) == int(ref["step_cuts"]) == 0
    e_scale = float(ref["energy_kinetic_max"])
    for key in testkit.COMPARED:
        scale = e_scale if key.startswith("energy") or key == "lock_energy_lost" else \
            float(np.max(np.abs(ref[key]), initial=0.0))
        _close(name, key, got[key], ref[key], scale, float(ref[key + "_roundoff"]))


@pytest.mark.parametrize("name", ["paper_timoshenko_p3", "paper_euler_bernoulli", "chain3_eb_kitchen_sink",
                                  "paper_rigid"])
def test_backends_agree_on_residual_and_newton_matrix(name):
    """The compiled default and the numpy reference path: same R, A, M at a random state."""
    model = CASES[name]
    fast, ref = Chain(model), Chain(model, backend="numpy")
    rng = np.random.default_rng(3)
    q, qd = fast.initial_state()
    n = fast.n_links
    q = q + np.concatenate([rng.normal(0, 0.5, n), rng.normal(0, 1e-2, fast.n_q - n)])
    qd = np.concatenate([rng.normal(0, 1.0, n), rng.normal(0, 1e-1, fast.n_q - n)])
    qdd = np.concatenate([rng.normal(0, 2.0, n), rng.normal(0, 1.0, fast.n_q - n)])
    for c in ((1.0, 2e3, 4e6), (0.0, 0.0, 1.0)):
        Rf, Af, Mf = fast.residual_and_tangent(q, qd, qdd, *c)
        Rr, Ar, Mr = ref.residual_and_tangent(q, qd, qdd, *c)
        assert np.max(np.abs(Rf - Rr)) <= 1e-12 * np.max(np.abs(Rr)) + 1e-14
        assert np.max(np.abs(Af - Ar)) <= 1e-12 * np.max(np.abs(Ar))
        assert np.max(np.abs(Mf - Mr)) <= 1e-12 * np.max(np.abs(Mr))
    out_f, out_r = fast.point_outputs(q, qd), ref.point_outputs(q, qd)
    for a, b in zip(out_f, out_r):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", ["paper_timoshenko_p3", "chain3_eb_kitchen_sink"])
def test_one_step_of_both_backends_is_the_same(name):
    """One grid step from a perturbed state, a joint locked, by the stepper of each backend
    (the same Newton step, compiled and interpreted with the numpy evaluation): the same
    state to the Newton tolerance's round-off; the locked joint keeps its angle at rest."""
    from flexdeploy.compiled.stepper import Stepper, event_targets
    from flexdeploy.integrate import StepState
    from flexdeploy.simulate import step_params

    model = CASES[name]
    q, qd = Chain(model).initial_state()
    n = len(model.links)
    rng = np.random.default_rng(5)
    q[n:] = rng.normal(0, 1e-6, q.size - n)
    qd[:n] = rng.normal(0, 1.0, n)
    qd[1] = 0.0
    free = np.array([k for k in range(q.size) if k != 1])
    s0 = StepState(0.0, q, qd, np.zeros_like(q), np.zeros_like(q))
    runs = []
    for backend in ("numba", "numpy"):
        ch = Chain(model, backend=backend)
        st = Stepper(ch, step_params(model))
        runs.append(st.run(s0, 1, 1, free, event_targets([], [], []), np.zeros(st.out_w.shape[1]), restart=True))
    f, r = runs
    assert f.code == r.code == Stepper.OK and f.counts.steps == r.counts.steps == 1
    assert abs(f.counts.iterations - r.counts.iterations) <= 1
    assert np.max(np.abs(f.state.q - r.state.q)) <= 1e-12 * np.max(np.abs(r.state.q))
    assert f.state.q[1] == q[1] and f.state.qd[1] == 0.0
    for a, b in ((f.state.qd, r.state.qd), (f.state.qdd, r.state.qdd), (f.state.aux, r.state.aux)):
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b))


def test_arrowhead_solve_and_its_dense_fallback():
    """Two banded blocks (half-bandwidth 2) and a border of 3 of which the first block
    touches 2: the elimination matches a dense solve; a zero pivot in a block makes the
    arrowhead factorization give up and the free-matrix factorization go dense."""
    from flexdeploy.compiled import arrowhead, free_system, layout

    rng = np.random.default_rng(1)
    nb, n_int = 3, 10
    nf = n_int + nb
    A = np.zeros((nf, nf))
    lo, hi, hb, bnb = np.array([0, 5]), np.array([5, 10]), np.array([2, 2]), np.array([2, 3])
    for a, b, k in zip(lo, hi, bnb):
        for r in range(a, b):
            for c in range(max(a, r - 2), min(b, r + 3)):
                A[r, c] = rng.normal()
            A[r, r] += 10.0
        A[n_int:n_int + k, a:b] = rng.normal(size=(k, b - a))
        A[a:b, n_int:n_int + k] = rng.normal(size=(b - a, k))
    A[n_int:, n_int:] = rng.normal(size=(nb, nb)) + 10.0 * np.eye(nb)
    rhs = rng.normal(size=nf)
    x, ok = arrowhead.arrow_solve(A.copy(), rhs, lo, hi, hb, bnb, n_int)
    assert ok and np.allclose(x, np.linalg.solve(A, rhs), rtol=1e-12, atol=1e-12)
    A[0, 0] = 0.0
    assert not arrowhead.arrow_solve(A.copy(), rhs, lo, hi, hb, bnb, n_int)[1]
    perm = np.arange(nf)
    arrow = layout.Arrow(blk_lo=lo, blk_hi=hi, blk_hb=hb, blk_nb=bnb, n_int=n_int)
    fac = free_system.new_factors(nf, n_int)
    Af = A.copy()
    assert free_system.factor_free(Af, A, perm, arrow, fac, None) == free_system.DENSE
    x = free_system.apply_free(Af, arrow, fac, rhs, None, free_system.DENSE)
    assert np.allclose(x, np.linalg.solve(A, rhs), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("nb", [14, 20])
def test_arrowhead_solve_with_a_wide_border(nb):
    """Blocks touching 7, 9, 11 and all of the border match a dense solve. The border block
    is dominated by a permutation: the LU must swap rows."""
    from flexdeploy.compiled import arrowhead
    rng = np.random.default_rng(3)
    lo, hi, hb = np.array([0, 6, 13, 20]), np.array([6, 13, 20, 24]), np.array([1, 3, 2, 1])
    bnb = np.array([7, 9, 11, nb])
    n_int = 24
    nf = n_int + nb
    A = np.zeros((nf, nf))
    for a, b, w, k in zip(lo, hi, hb, bnb):
        for r in range(a, b):
            for c in range(max(a, r - w), min(b, r + w + 1)):
                A[r, c] = rng.normal()
            A[r, r] += 10.0
        A[n_int:n_int + k, a:b] = rng.normal(size=(k, b - a))
        A[a:b, n_int:n_int + k] = rng.normal(size=(b - a, k))
    A[n_int:, n_int:] = rng.normal(size=(nb, nb)) + 10.0 * np.eye(nb)[rng.permutation(nb)]
    rhs = rng.normal(size=nf)
    x, ok = arrowhead.arrow_solve(A.copy(), rhs, lo, hi, hb, bnb, n_int)
    assert ok and np.allclose(x, np.linalg.solve(A, rhs), rtol=1e-12, atol=1e-12)


def test_border_extents_cover_the_newton_matrix_pattern():
    """Every nonzero of the free Newton matrix (at a random state) coupling a link's
    interior block with the border lies within that block's border extent ``blk_nb``,
    and within the block the half-bandwidth holds: the structure the factorization
    relies on."""
    for name in ("paper_timoshenko_p3", "chain3_eb_kitchen_sink", "chain3_timoshenko"):
        ch = Chain(CASES[name])
        rng = np.random.default_rng(7)
        q, qd, qdd = (rng.normal(0, 0.3, ch.n_q) for _ in range(3))
        _, A, _ = ch.residual_and_tangent(q, qd, qdd, 1.0, 2e3, 4e6)
        for free in (np.arange(ch.n_q), np.array([k for k in range(ch.n_q) if k != 1])):
            perm, (lo, hi, hb, nb, n_int) = ch.arrow_order(free)
            W = A[np.ix_(perm, perm)]
            allowed = np.zeros(W.shape, dtype=bool)
            allowed[n_int:, n_int:] = True
            for a, b, h, k in zip(lo, hi, hb, nb):
                for r in range(a, b):
                    allowed[r, max(a, r - h):min(b, r + h + 1)] = True
                allowed[a:b, n_int:n_int + k] = True
                allowed[n_int:n_int + k, a:b] = True
            assert not np.any((W != 0) & ~allowed), name
