"""Element level: stiffness against the exact energy, static cantilever, shear locking, frequencies."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import aluminium_link, cantilever
from flexdeploy import Chain, Mesh
from flexdeploy.elements import discretize
from reference import (
    euler_bernoulli_cantilever_frequencies,
    timoshenko_cantilever_frequencies,
)

P = 1.0  # tip load [N]


def _tip(fe):
    e = np.linalg.solve(fe.K, P * fe.Nw_tip)
    return fe.Nw_tip @ e


def _exact_energy(fe, link, e, theory, n_gauss=8):
    """Strain energy by an independent route: fields from ``fields_at``, their x-derivatives
    by central differences, integrated with a high-order Gauss rule per element."""
    h = fe.length / fe.n_elements
    xi, wi = np.polynomial.legendre.leggauss(n_gauss)
    U = 0.0
    dx = 1e-6 * h
    for k in range(fe.n_elements):
        x = k * h + 0.5 * h * (xi + 1)
        Nw_p, Npsi_p = fe.fields_at(x + dx)
        Nw_m, Npsi_m = fe.fields_at(x - dx)
        Nw, Npsi = fe.fields_at(x)
        w_x = (Nw_p - Nw_m) @ e / (2 * dx)
        psi_x = (Npsi_p - Npsi_m) @ e / (2 * dx)
        psi = Npsi @ e
        if theory == "euler-bernoulli":
            dens = link.EI * psi_x**2  # psi = w'
        else:
            dens = link.EI * psi_x**2 + link.kGA * (w_x - psi) ** 2
        U += 0.5 * np.sum(dens * wi) * 0.5 * h
    return U


@pytest.mark.parametrize("theory,order", [("euler-bernoulli", 3), ("timoshenko", 1), ("timoshenko", 2),
                                          ("timoshenko", 3)])
def test_stiffness_is_the_hessian_of_the_exact_strain_energy(theory, order):
    link = aluminium_link(thickness=0.05)  # thick: shear matters
    fe = discretize(link, theory, Mesh(3, order, "full"))
    rng = np.random.default_rng(3)
    for _ in range(3):
        e = rng.normal(size=fe.n_dof) * 1e-3
        assert 0.5 * e @ fe.K @ e == pytest.approx(_exact_energy(fe, link, e, theory), rel=1e-6)
    assert np.allclose(fe.K, fe.K.T, rtol=0, atol=1e-12 * np.abs(fe.K).max())


@pytest.mark.parametrize("order", [1, 2, 3])
def test_reduced_rule_changes_only_the_shear_energy(order):
    link = aluminium_link(thickness=0.05)
    full = discretize(link, "timoshenko", Mesh(3, order, "full"))
    red = discretize(link, "timoshenko", Mesh(3, order, "reduced"))
    rng = np.random.default_rng(4)
    e = rng.normal(size=full.n_dof) * 1e-3
    assert e @ red.K @ e <= e @ full.K @ e * (1 + 1e-12)
    if order >= 2:  # a shear-free constant-curvature field has the same energy in both rules
        x = full.node_x[1:]
        e_bend = np.empty_like(e)
        e_bend[0::2] = 0.5 * 1e-3 * x**2
        e_bend[1::2] = 1e-3 * x
        assert e_bend @ red.K @ e_bend == pytest.approx(e_bend @ full.K @ e_bend, rel=1e-10)


@pytest.mark.parametrize("n_el", [1, 2, 5])
def test_euler_bernoulli_static_tip_deflection_is_exact(n_el):
    link = aluminium_link()
    fe = discretize(link, "euler-bernoulli", Mesh(n_el))
    assert _tip(fe) == pytest.approx(P * link.length_m**3 / (3 * link.EI), rel=1e-12)


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("thickness", [5e-3, 0.1])
@pytest.mark.parametrize("n_el", [1, 3])
def test_timoshenko_static_tip_deflection_is_exact(n_el, thickness, order):
    # cubic: the exact solution lies in the space; quadratic with the reduced rule: nodally
    # exact (superconvergent). The tolerance is round-off times the condition of K.
    link = aluminium_link(thickness=thickness)
    fe = discretize(link, "timoshenko", Mesh(n_el, order))
    exact = P * link.length_m**3 / (3 * link.EI) + P * link.length_m / link.kGA
    assert _tip(fe) == pytest.approx(exact, rel=1e-8)


def test_linear_timoshenko_static_tip_converges_at_second_order():
    link = aluminium_link(thickness=0.05)
    exact = P * link.length_m**3 / (3 * link.EI) + P * link.length_m / link.kGA
    ns = np.array([2, 4, 8, 16, 32])
    err = np.array([abs(_tip(discretize(link, "timoshenko", Mesh(int(n), 1))) - exact) / exact
                    for n in ns])
    fit = np.polyfit(np.log(1.0 / ns), np.log(err), 1)[0]
    assert fit == pytest.approx(2.0, abs=0.05)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_no_shear_locking_at_slenderness_1000(order):
    link = aluminium_link(length=1.0, thickness=1e-3)
    exact = P / (3 * link.EI) + P / link.kGA
    red = _tip(discretize(link, "timoshenko", Mesh(4, order, "reduced")))
    assert red / exact > 0.98
    if order == 1:  # the full rule locks: the deliberately locking-prone option does lock
        full = _tip(discretize(link, "timoshenko", Mesh(4, order, "full")))
        assert full / exact < 1e-3


def _frequencies(model, n=3):
    from scipy.linalg import eigh

    ch = Chain(model)
    q0, _ = ch.initial_state()
    M = ch.mass_matrix(q0)
    flex = np.arange(ch.n_links, ch.n_q)
    w2 = eigh(ch.K[np.ix_(flex, flex)], M[np.ix_(flex, flex)], eigvals_only=True)
    return np.sqrt(w2[:n]) / (2 * np.pi)


@pytest.mark.parametrize("tip_mass", [0.0, 0.5])
def test_euler_bernoulli_clamped_free_frequencies(tip_mass):
    model = cantilever("euler-bernoulli", n_el=16, tip_mass=tip_mass)
    lk = model.links[0]
    # the FE model carries the section rotary inertia (volume integral); the classical
    # roots do not, so compare against the Timoshenko equation without shear flexibility
    ref_eb = euler_bernoulli_cantilever_frequencies(lk.length_m, lk.EI, lk.rhoA, m_tip=tip_mass)
    ref = timoshenko_cantilever_frequencies(lk.length_m, lk.EI, 1e6 * lk.kGA, lk.rhoA, lk.rhoI,
                                            m_tip=tip_mass)
    f = _frequencies(model)
    assert np.allclose(f, ref, rtol=1e-3)
    assert np.allclose(f, ref_eb, rtol=1e-3)  # rotary inertia is a 1e-5 effect at l/t = 200


@pytest.mark.parametrize("tip_mass,tip_J", [(0.0, 0.0), (0.5, 1e-3)])
def test_thick_timoshenko_clamped_free_frequencies(tip_mass, tip_J):
    model = cantilever("timoshenko", n_el=16, order=3, length=0.5, thickness=0.05, tip_mass=tip_mass,
                       tip_rotary_inertia_kg_m2=tip_J)
    lk = model.links[0]
    ref = timoshenko_cantilever_frequencies(lk.length_m, lk.EI, lk.kGA, lk.rhoA, lk.rhoI,
                                            m_tip=tip_mass, J_tip=tip_J)
    eb = euler_bernoulli_cantilever_frequencies(lk.length_m, lk.EI, lk.rhoA, m_tip=tip_mass)
    f = _frequencies(model)
    assert np.allclose(f, ref, rtol=1e-3)
    assert f[2] < 0.97 * eb[2]  # thick: shear and rotary inertia lower the third mode visibly
