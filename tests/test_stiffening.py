"""Geometric stiffening (flexdeploy.elements.stiffening, flexdeploy.chain_stiffening, the
compiled assembly's term): its matrices against closed forms and against each other, the
spinning beam's frequencies against an independent Ritz solution, the Newton matrix against
the residual's derivative, the spin-up against a stored converged run, the divergence and
verdict without it, and the two backends."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import eigh

from conftest import paper
from flexdeploy import load_model, simulate
from flexdeploy.chain import Chain
from flexdeploy.elements import discretize
from flexdeploy.elements.stiffening import foreshortening
from flexdeploy.model import Link, Mesh
from flexdeploy.modes import modes

ROOT = Path(__file__).resolve().parents[1]
SPIN_UP = ROOT / "examples" / "spin_up.toml"
REFERENCE = Path(__file__).parent / "data" / "spin_up_reference.csv"
L, EI, RHO_A = 10.0, 1.4e4, 1.2  # the spin-up beam


def spin_up(*overrides: str):
    return load_model(SPIN_UP, list(overrides))[0]


@pytest.mark.parametrize("theory, order", [("euler-bernoulli", 3), ("timoshenko", 2), ("timoshenko", 3)])
def test_foreshortening_of_a_parabola_is_the_closed_form(theory, order):
    """``w = a x^2`` (exact on these elements): ``e^T G(x) e = 4 a^2 x^3 / 3`` and the
    integrals of the outboard mass and moment (tip mass included) in closed form."""
    lk = Link(length_m=2.0, density_kg_m3=2700.0, youngs_modulus_pa=7e10, width_m=0.05, thickness_m=0.01,
              tip_mass_kg=0.3)
    fe = discretize(lk, theory, Mesh(elements_per_link=3, element_order=order))
    a, ell, rA, m = 0.01, lk.length_m, lk.rhoA, lk.tip_mass_kg
    Nw, Npsi = fe.fields_at(fe.node_x[1:])
    e = np.zeros(fe.n_dof)
    x = fe.node_x[1:]
    if theory == "euler-bernoulli":
        e[0::2], e[1::2] = a * x**2, 2 * a * x
    else:
        e[0::2], e[1::2] = a * x**2, 2 * a * x  # (psi = w' too; only w enters)
    np.testing.assert_allclose(Nw @ e, a * x**2, rtol=1e-12)
    stations = np.array([0.3, 1.0, 1.7, ell])
    G = foreshortening(theory, fe.order, fe.n_elements, ell, fe.n_dof, stations)
    np.testing.assert_allclose(np.einsum("i,kij,j->k", e, G, e), 4 * a**2 * stations**3 / 3, rtol=1e-12)
    g = fe.grams
    assert e @ g.one @ e == pytest.approx(4 * a**2 * ell**3 / 3, rel=1e-12)
    assert e @ g.mass @ e == pytest.approx(4 * a**2 * (rA * ell**4 / 12 + m * ell**3 / 3), rel=1e-12)
    assert e @ g.moment @ e == pytest.approx(4 * a**2 * (rA * ell**5 / 15 + m * ell**4 / 3), rel=1e-12)


@pytest.mark.parametrize("overrides", [(), ('model.beam_theory="euler-bernoulli"',),
                                       ('model.reduction="modes"', "model.modes_per_link=3")])
def test_point_sums_equal_the_outboard_integrals(overrides):
    """The numpy backend's ``sum m_p G(x_p)``, ``sum m_p x_p G(x_p)`` over the mass points
    and the compiled backend's integrals of the outboard mass and moment: the same matrices
    two ways (Timoshenko, Euler-Bernoulli, mode-reduced links)."""
    ch = Chain(paper("model.geometric_stiffening=true", "mesh.elements_per_link=4", *overrides), "numpy")
    for fe, pts in zip(ch.fe, ch._point_grams):
        for a, b in zip(pts, fe.grams):
            assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))


def _ritz_frequencies_hz(spin: float, n: int = 8) -> np.ndarray:
    """The rotating clamped-free beam in its plane of rotation by a polynomial Ritz basis
    ``(x/L)^2 .. (x/L)^(n+1)``: ``EI w'''' - (N w')' - rho A spin^2 w`` with the centrifugal
    tension ``N = rho A spin^2 (L^2 - x^2) / 2``."""
    xg, wg = np.polynomial.legendre.leggauss(30)
    x, w = 0.5 * L * (xg + 1.0), 0.5 * L * wg
    k = np.arange(2, n + 2)
    phi = (x[:, None] / L) ** k
    d1 = k * x[:, None] ** (k - 1) / L**k
    d2 = k * (k - 1) * x[:, None] ** (k - 2) / L**k
    tension = RHO_A * spin**2 * (L**2 - x**2) / 2
    K = (d2.T * w * EI) @ d2 + (d1.T * w * tension) @ d1 - spin**2 * (phi.T * w * RHO_A) @ phi
    M = (phi.T * w * RHO_A) @ phi
    w2 = eigh(K, M, eigvals_only=True)
    return np.sign(w2) * np.sqrt(np.abs(w2)) / (2 * np.pi)


@pytest.mark.parametrize("spin", [2.0, 4.0, 6.0])
def test_spinning_beam_frequencies_match_an_independent_ritz_solution(spin):
    """``modes`` about the hub spinning at ``spin``: with stiffening the first three bending
    frequencies of the Ritz solution; without it the first mode softens by ``spin^2`` and is
    unstable above the first bending frequency (3.80 rad/s)."""
    q = np.zeros(Chain(spin_up("mesh.elements_per_link=16"), "numpy").n_q)
    rates = q.copy()
    rates[0] = spin
    on = modes(spin_up("mesh.elements_per_link=16"), q, [1], 3, rates=rates).frequencies_hz
    np.testing.assert_allclose(on, _ritz_frequencies_hz(spin)[:3], rtol=3e-4)
    off = modes(spin_up("mesh.elements_per_link=16", "model.geometric_stiffening=false"), q, [1], 3,
                rates=rates).frequencies_hz
    rest = modes(spin_up("mesh.elements_per_link=16"), q, [1], 3).frequencies_hz
    w0 = 2 * np.pi * rest[0]
    expect = math.copysign(math.sqrt(abs(w0**2 - spin**2)), w0**2 - spin**2) / (2 * np.pi)
    assert off[0] == pytest.approx(expect, rel=1e-3)  # (the softening of the rest shape: first order)
    assert (off[0] < 0) == (spin > w0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_newton_matrix_holds_the_acceleration_coupling(backend):
    """The residual is linear in the accelerations: its derivative there (central
    differences, exact) is the mass matrix the chain assembles, with the stiffening's
    coupling of a link's DOFs to everything beyond it (the paper chain, mid-deflection)."""
    ch = Chain(paper("model.geometric_stiffening=true", "mesh.elements_per_link=3", "mesh.element_order=2"),
               backend)
    rng = np.random.default_rng(3)
    q, qd, qdd = (rng.normal(size=ch.n_q) * s for s in (0.02, 1.0, 50.0))
    q[:2] = (0.4, -2.0)
    _, _, M = ch.residual_and_tangent(q, qd, qdd, 1.0, 0.0, 0.0)
    J = np.empty_like(M)
    for c in range(ch.n_q):
        d = np.zeros(ch.n_q)
        d[c] = 1.0
        J[:, c] = (ch.residual(q, qd, qdd + d) - ch.residual(q, qd, qdd - d)) / 2.0
    assert np.max(np.abs(M - J)) <= 1e-9 * np.max(np.abs(J))
    off = Chain(paper("model.geometric_stiffening=false", "mesh.elements_per_link=3", "mesh.element_order=2"),
                backend).residual_and_tangent(q, qd, qdd, 1.0, 0.0, 0.0)[2]
    assert np.max(np.abs(M - off)) > 1e-3 * np.max(np.abs(off))  # (the coupling is there)


def _reference() -> dict:
    lines = [ln for ln in REFERENCE.read_text().splitlines() if ln and not ln.startswith("#")]
    names = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {name: data[:, k] for k, name in enumerate(names)}


def test_spin_up_with_stiffening_matches_the_stored_converged_run():
    """Omega = 4 rad/s on 8 elements at dt 1e-2 against the stored run on 32 elements at
    dt 2.5e-3 (benchmarks/spin_up_convergence.py --write-reference; that run agrees with
    the geometrically exact peer within 5 % of its peak): within 1 % of the peak over the
    whole 30 s, peak and drive torque within 0.5 %; the ledger closes."""
    ref = _reference()
    r = simulate(spin_up())
    assert r.summary["status"] == "ok"
    w = np.interp(ref["t_s"], r.t, r["tip_w_1_m"])
    peak = np.max(np.abs(ref["tip_w_1_m"]))
    assert np.max(np.abs(w - ref["tip_w_1_m"])) < 0.01 * peak
    assert np.max(np.abs(r["tip_w_1_m"])) == pytest.approx(peak, rel=5e-3)
    tau = np.interp(ref["t_s"], r.t, r["drive_torque_1_nm"])
    assert np.max(np.abs(tau - ref["drive_torque_1_nm"])) < 5e-3 * np.max(np.abs(ref["drive_torque_1_nm"]))
    assert np.max(np.abs(r["energy_residual_j"])) < 1e-5 * np.max(r["energy_kinetic_j"])
    assert r["work_stiffening_j"][-1] != 0.0


@pytest.mark.parametrize("overrides", [('model.reduction="modes"', "model.modes_per_link=4"),
                                       ('model.beam_theory="timoshenko"', "mesh.element_order=2")],
                         ids=["mode-reduced", "timoshenko"])
def test_spin_up_of_the_other_link_models_matches_the_stored_run(overrides):
    """The same spin-up on 4 clamped-free modes (the stiffening projected on them) and on
    quadratic Timoshenko elements (the slope of ``w``, not the section's rotation, in the
    foreshortening; this beam is slender, so shear changes little): within 1 % of the
    stored Euler-Bernoulli run's peak over the whole 30 s."""
    ref = _reference()
    r = simulate(spin_up(*overrides))
    assert r.summary["status"] == "ok"
    w = np.interp(ref["t_s"], r.t, r["tip_w_1_m"])
    assert np.max(np.abs(w - ref["tip_w_1_m"])) < 0.01 * np.max(np.abs(ref["tip_w_1_m"]))


def test_without_stiffening_the_6_rad_s_spin_up_diverges_and_fails_naming_it():
    r = simulate(spin_up("joints.1.drive_rate_deg_s=343.77467707849394", "model.geometric_stiffening=false"))
    assert r.summary["status"] == "failed"
    assert np.max(np.abs(r["tip_w_1_m"])) > 100 * L
    (reason,) = r.summary["status_reasons"]
    assert "tip deflection of link 1" in reason and "model.geometric_stiffening = true" in reason
    ok = simulate(spin_up("joints.1.drive_rate_deg_s=343.77467707849394"))
    assert ok.summary["status"] == "ok" and np.max(np.abs(ok["tip_w_1_m"])) < 0.07 * L


@pytest.mark.parametrize("model", [
    pytest.param(lambda: spin_up("mesh.elements_per_link=3", "solver.t_end_s=2", "solver.dt_s=2e-2",
                                 "joints.1.drive_ramp_s=1.5"), id="spin-up"),
    pytest.param(lambda: paper("model.geometric_stiffening=true", "mesh.elements_per_link=2",
                               "mesh.element_order=2", "solver.t_end_s=3.0", "solver.dt_s=2e-3"), id="paper")])
def test_numpy_backend_takes_the_same_steps_with_stiffening(model):
    m = model()
    a, b = simulate(m), simulate(m, backend="numpy")
    assert a.summary["steps"] == b.summary["steps"]
    # (round-off may move one iteration's convergence test across the tolerance)
    assert abs(a.summary["newton_iterations"] - b.summary["newton_iterations"]) <= 1
    for col in ("tip_w_1_m", "energy_residual_j", "work_stiffening_j", "theta_1_deg"):
        assert np.max(np.abs(a[col] - b[col])) <= 1e-7 * max(np.max(np.abs(b[col])), 1e-12), col


def test_paper_benchmark_with_stiffening():
    """The lock time moves by under 1e-4 s, the Newton iterations stay near those without
    (the acceleration coupling in the matrix), the ledger closes."""
    off = simulate(paper("solver.stop_at_lock=true"))
    on = simulate(paper("solver.stop_at_lock=true", "model.geometric_stiffening=true"))
    assert abs(on.events[0]["t_s"] - off.events[0]["t_s"]) < 1e-4
    assert on.summary["step_cuts"] == 0
    assert on.summary["newton_iterations_per_step"] < 1.6 * off.summary["newton_iterations_per_step"]
    assert np.max(np.abs(on["energy_residual_j"])) < 1e-3 * np.max(on["energy_kinetic_j"])
