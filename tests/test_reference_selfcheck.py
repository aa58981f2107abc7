"""Self-checks of the independent reference solutions in ``tests/reference.py``.

These tests check the reference implementations against (a) the paper's
reported lock times / angles, (b) conservation laws, (c) second,
structurally different formulations written here (point-mass quadrature of
the kinetic energy, a generic numerical Lagrangian, a Rayleigh-Ritz
Timoshenko model), and (d) classical closed-form / literature values.
Nothing from ``flexdeploy`` is imported.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from numpy.polynomial import Legendre
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import reference as ref  # noqa: E402

DEG = np.pi / 180.0


# ---------------------------------------------------------------------------
# Independent helpers for the rigid chain (quadrature-based kinematics)
# ---------------------------------------------------------------------------


def _mass_points(params: dict, theta: np.ndarray, omega: np.ndarray, n_gauss: int = 8):
    """Positions [m], velocities [m/s] and masses [kg] of quadrature points.

    Built directly from the kinematics r = r_i + x e_i (no closed form used).
    Also returns the absolute link rates beta_dot [rad/s].
    """
    s1, s2 = params["sense"]
    b1 = s1 * theta[0]
    b2 = b1 + s2 * theta[1]
    bd1 = s1 * omega[0]
    bd2 = bd1 + s2 * omega[1]
    betas, bdots = (b1, b2), (bd1, bd2)
    xg, wg = np.polynomial.legendre.leggauss(n_gauss)
    pos, vel, mass = [], [], []
    root = np.zeros(2)
    root_v = np.zeros(2)
    for i in range(2):
        l = params["l"][i]
        e = np.array([np.cos(betas[i]), np.sin(betas[i])])
        ep = np.array([-np.sin(betas[i]), np.cos(betas[i])])
        x = 0.5 * l * (xg + 1.0)
        w = 0.5 * l * wg * params["rhoA"][i]
        for xk, wk in zip(x, w):
            pos.append(root + xk * e)
            vel.append(root_v + xk * bdots[i] * ep)
            mass.append(wk)
        pos.append(root + l * e)
        vel.append(root_v + l * bdots[i] * ep)
        mass.append(params["m_tip"][i])
        root = root + l * e
        root_v = root_v + l * bdots[i] * ep
    return np.array(pos), np.array(vel), np.array(mass), np.array(bdots)


def _ke_quadrature(params: dict, theta, omega) -> float:
    """Kinetic energy [J] by summing point masses + rotary terms."""
    _, vel, mass, bd = _mass_points(params, np.asarray(theta, float), np.asarray(omega, float))
    ke = 0.5 * np.sum(mass * np.sum(vel**2, axis=1))
    rot = np.asarray(params["rhoI"]) * np.asarray(params["l"]) + np.asarray(params["J"])
    return float(ke + 0.5 * np.sum(rot * bd**2))


def _ang_mom_origin(params: dict, theta, omega) -> float:
    """Angular momentum about joint 1 (origin) [kg m^2/s], from point masses."""
    pos, vel, mass, bd = _mass_points(params, np.asarray(theta, float), np.asarray(omega, float))
    h = np.sum(mass * (pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]))
    rot = np.asarray(params["rhoI"]) * np.asarray(params["l"]) + np.asarray(params["J"])
    return float(h + np.sum(rot * bd))


def _mass_matrix_quadrature(params: dict, theta) -> np.ndarray:
    """Mass matrix [kg m^2] from point-mass kinematics (independent of the closed form).

    Velocities are linear in omega, v = V omega, so M = sum m V^T V + rotary terms.
    """
    theta = np.asarray(theta, float)
    _, v1, mass, bd1 = _mass_points(params, theta, np.array([1.0, 0.0]), n_gauss=4)
    _, v2, _, bd2 = _mass_points(params, theta, np.array([0.0, 1.0]), n_gauss=4)
    rot = np.asarray(params["rhoI"]) * np.asarray(params["l"]) + np.asarray(params["J"])
    V = (v1, v2)
    B = (bd1, bd2)
    M = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            M[i, j] = np.sum(mass * np.sum(V[i] * V[j], axis=1)) + np.sum(rot * B[i] * B[j])
    return M


def _generic_lagrange_lock(params: dict) -> tuple[float, np.ndarray]:
    """Lock time [s] and state via a generic numerical Lagrangian (DOP853).

    M(theta) from point-mass quadrature, dM/dtheta_2 by central differences;
    M qdd = Q - dM qd qd_2 + 1/2 [0, qd^T dM qd].
    """
    k = np.asarray(params["k_s"])
    th0 = np.asarray(params["theta0"])
    tau = np.asarray(params["tau"])

    def f(t, y):
        th, w = y[:2], y[2:]
        h = 1e-6
        M = _mass_matrix_quadrature(params, th)
        dM = (
            _mass_matrix_quadrature(params, th + [0, h]) - _mass_matrix_quadrature(params, th - [0, h])
        ) / (2 * h)
        Q = k * (th0 - th)
        if params["torque_model"] == "friction":
            Q = Q - tau * np.tanh(w / params["omega_reg"])
        else:
            Q = Q + tau
        rhs = Q - dM @ w * w[1] + 0.5 * np.array([0.0, w @ dM @ w])
        return np.concatenate([w, np.linalg.solve(M, rhs)])

    def ev(t, y):
        return y[1]

    ev.terminal = True
    ev.direction = 1.0
    y0 = np.concatenate([params["theta_init"], params["omega_init"]])
    method = "Radau" if params["torque_model"] == "friction" else "DOP853"
    sol = solve_ivp(f, (0, 10), y0, method=method, rtol=1e-10, atol=1e-12, events=[ev])
    return float(sol.t_events[0][0]), sol.y_events[0][0]


CASES = {
    "zfold_friction": dict(sense=(1, -1), torque_model="friction"),
    "pp_friction": dict(sense=(1, 1), torque_model="friction"),
    "zfold_constant": dict(sense=(1, -1), torque_model="constant"),
}


# ---------------------------------------------------------------------------
# Rigid two-link tests
# ---------------------------------------------------------------------------


def test_paper_params_sections():
    p = ref.paper_params()
    b, t = 0.04, np.array([4.4519e-3, 4.4370e-3])
    np.testing.assert_allclose(p["rhoA"], 2700 * b * t, rtol=1e-15)
    np.testing.assert_allclose(p["rhoI"], 2700 * b * t**3 / 12, rtol=1e-15)
    np.testing.assert_allclose(p["theta0"], [300 * DEG, 60 * DEG])
    assert ref.PAPER_PARAMS["torque_model"] == "friction"
    np.testing.assert_allclose(ref.PAPER_PARAMS["sense"], [1, -1])


@pytest.mark.parametrize("sense", [(1, -1), (1, 1), (-1, 1), (-1, -1)])
@pytest.mark.parametrize("th2", [-np.pi, -2.0, -0.3, 0.0, 1.1])
def test_mass_matrix_vs_quadrature(sense, th2):
    p = ref.paper_params(sense=sense)
    th = np.array([0.7, th2])
    np.testing.assert_allclose(
        ref.rigid_two_link_mass_matrix(p, th), _mass_matrix_quadrature(p, th), rtol=1e-12, atol=1e-14
    )
    w = np.array([0.3, -1.7])
    assert ref.rigid_two_link_energy(p, th, w) == pytest.approx(_ke_quadrature(p, th, w), rel=1e-12)


def _check_lock(name, t_exp, th1_exp_deg):
    p = ref.paper_params(**CASES[name])
    r = ref.rigid_two_link(p, 10.0)
    assert r["t_event"] is not None
    assert abs(r["theta_event"][1]) < 1e-9
    assert r["t_event"] == pytest.approx(t_exp, abs=3e-3)
    assert r["theta_event"][0] / DEG == pytest.approx(th1_exp_deg, abs=0.15)


def test_lock_zfold_friction_paper():
    # measured: t = 2.91618 s, theta_1 = 63.285 deg
    _check_lock("zfold_friction", 2.916, 63.3)


def test_lock_zfold_constant_paper():
    # measured: t = 2.68957 s, theta_1 = 64.568 deg
    _check_lock("zfold_constant", 2.690, 64.6)


@pytest.mark.parametrize("sense,t_lock,theta1", [((1, 1), 2.910, 13.3), ((1, -1), 2.916, 63.3)])
def test_lock_opposing_constant_torque_matches_spec_table(sense, t_lock, theta1):
    """The "opposing" column of the rigid table (docs/theory.md §The paper's benchmark) is
    Eq. (10) with a *constant* negative torque: the same sense case (where omega_1 changes
    sign) gives 2.910 s / 13.3 deg only that way; Coulomb
    friction (tanh model) gives 2.9176 s / 13.79 deg there (pinned below)."""
    p = ref.paper_params(sense=sense, torque_model="constant", tau=(-3.825e-2, -0.0225))
    r = ref.rigid_two_link(p, 4.0)
    assert r["t_event"] == pytest.approx(t_lock, abs=1e-3)
    assert np.degrees(r["theta_event"][0]) == pytest.approx(theta1, abs=0.06)


def test_lock_pp_friction_measured():
    """Friction (opposes the rate) differs from the constant opposing torque once omega_1 < 0."""
    _check_lock("pp_friction", 2.91759, 13.790)


@pytest.mark.parametrize("name", list(CASES))
def test_lock_matches_generic_lagrangian(name):
    p = ref.paper_params(**CASES[name])
    r = ref.rigid_two_link(p, 10.0)
    t_g, y_g = _generic_lagrange_lock(p)
    assert r["t_event"] == pytest.approx(t_g, abs=1e-7)
    np.testing.assert_allclose(r["theta_event"], y_g[:2], atol=1e-7)
    np.testing.assert_allclose(r["omega_event"], y_g[2:], atol=1e-6)


@pytest.mark.parametrize("sense", [(1, -1), (1, 1)])
def test_energy_conservation_tau_zero(sense):
    for model in ("friction", "constant"):
        p = ref.paper_params(sense=sense, torque_model=model, tau=(0.0, 0.0))
        r = ref.rigid_two_link(p, 10.0, event_theta2_zero=False)
        E = r["energy"]
        assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-8
        assert r["energy_rel_drift"] < 1e-8


def test_work_energy_constant_torque():
    """With constant torque, E - tau . theta is conserved."""
    p = ref.paper_params(sense=(1, -1), torque_model="constant")
    r = ref.rigid_two_link(p, 10.0, event_theta2_zero=False)
    H = r["energy"] - p["tau"] @ r["theta"]
    assert np.max(np.abs(H - H[0])) / abs(r["energy"][0]) < 1e-8


def test_friction_dissipates():
    p = ref.paper_params(sense=(1, -1))
    r = ref.rigid_two_link(p, 2.0, event_theta2_zero=False)
    assert np.all(np.diff(r["energy"]) <= 1e-12 * abs(r["energy"][0]))


@pytest.mark.parametrize("name", list(CASES))
def test_lock_rates_conserve_angular_momentum(name):
    p = ref.paper_params(**CASES[name])
    r = ref.rigid_two_link(p, 10.0)
    th, w = r["theta_event"], r["omega_event"]
    w_after = ref.rigid_two_link_lock_rates(p, th, w)
    assert w_after[1] == 0.0
    H0 = _ang_mom_origin(p, th, w)
    H1 = _ang_mom_origin(p, th, w_after)
    assert H1 == pytest.approx(H0, rel=1e-12)
    # generalized momentum p_theta1 = s1 * H
    M = ref.rigid_two_link_mass_matrix(p, th)
    assert (M @ w)[0] == pytest.approx(p["sense"][0] * H0, rel=1e-12)
    # latch is dissipative
    assert ref.rigid_two_link_energy(p, th, w_after) < ref.rigid_two_link_energy(p, th, w)


def test_lock_rates_generic_angle():
    p = ref.paper_params(sense=(1, 1))
    th, w = np.array([0.4, -1.3]), np.array([0.8, 2.1])
    w_after = ref.rigid_two_link_lock_rates(p, th, w)
    assert _ang_mom_origin(p, th, w_after) == pytest.approx(_ang_mom_origin(p, th, w), rel=1e-12)


# ---------------------------------------------------------------------------
# Beam frequency tests
# ---------------------------------------------------------------------------

EB_ROOTS = np.array([1.87510407, 4.69409113, 7.85475744])


def _lam_from_hz(f, L, EI, rhoA):
    return L * np.sqrt(2 * np.pi * np.asarray(f)) * (rhoA / EI) ** 0.25


def test_eb_roots_no_tip_mass():
    L, EI, rhoA = 1.3, 2.7, 0.9
    f = ref.euler_bernoulli_cantilever_frequencies(L, EI, rhoA)
    np.testing.assert_allclose(_lam_from_hz(f, L, EI, rhoA), EB_ROOTS, atol=5e-8)
    f10 = ref.euler_bernoulli_cantilever_frequencies(L, EI, rhoA, n_modes=10)
    np.testing.assert_allclose(_lam_from_hz(f10, L, EI, rhoA)[4:], (np.arange(5, 11) - 0.5) * np.pi, rtol=1e-6)


def test_eb_tip_mass_literature():
    # Blevins-type table: m_tip/(rhoA L) = 1 -> lambda_1 = 1.24792
    f = ref.euler_bernoulli_cantilever_frequencies(1.0, 1.0, 1.0, m_tip=1.0, n_modes=1)
    assert _lam_from_hz(f, 1, 1, 1)[0] == pytest.approx(1.24792, abs=1e-5)


def test_eb_huge_tip_mass_single_dof_limit():
    # m >> rhoA L: omega_1^2 -> 3 EI / (L^3 (m + 33/140 rhoA L))
    L, EI, rhoA, m = 1.0, 1.0, 1.0, 1e4
    f = ref.euler_bernoulli_cantilever_frequencies(L, EI, rhoA, m_tip=m, n_modes=1)[0]
    w2 = 3 * EI / (L**3 * (m + 33 / 140 * rhoA * L))
    assert (2 * np.pi * f) ** 2 == pytest.approx(w2, rel=1e-6)


@pytest.mark.parametrize("m_tip", [0.0, 0.05, 0.7, 5.0])
def test_timoshenko_to_eb_limit(m_tip):
    L, EI, rhoA = 0.945, 3.2, 0.48
    f_t = ref.timoshenko_cantilever_frequencies(L, EI, 1e12 * EI / L**2, rhoA, 0.0, m_tip=m_tip, n_modes=4)
    f_e = ref.euler_bernoulli_cantilever_frequencies(L, EI, rhoA, m_tip=m_tip, n_modes=4)
    np.testing.assert_allclose(f_t, f_e, rtol=1e-6)


def test_timoshenko_high_modes_eb_limit():
    L, EI, rhoA = 1.0, 1.0, 1.0
    f_t = ref.timoshenko_cantilever_frequencies(L, EI, 1e12, rhoA, 0.0, n_modes=12)
    f_e = ref.euler_bernoulli_cantilever_frequencies(L, EI, rhoA, n_modes=12)
    np.testing.assert_allclose(f_t, f_e, rtol=1e-6)


def test_timoshenko_simply_supported_closed_form():
    """Check the field matrix against the exact pinned-pinned Timoshenko result."""
    L, EI, kGA, rhoA, rhoI = 1.0, 2.0, 30.0, 1.5, 0.02
    sigma, r2 = EI / (kGA * L**2), rhoI / (rhoA * L**2)

    def char(lam):
        F = ref.timoshenko_field_matrix(lam, sigma, r2, 1.0)
        # unknowns at 0: psi, V (w = M = 0); conditions at L: w = M = 0
        C = F[np.ix_([0, 3], [1, 2])]
        return np.linalg.det(C / np.linalg.norm(C, axis=0))

    lams = ref._scan_roots(char, 3, 1e-3, 1e-3, 30.0)
    om = (np.array(lams) / L) ** 2 * np.sqrt(EI / rhoA)
    for n, w in enumerate(om, start=1):
        k = n * np.pi / L
        # det [[kGA k^2 - rhoA w^2, -kGA k], [-kGA k, EI k^2 + kGA - rhoI w^2]] = 0
        a = rhoA * rhoI
        b = -(rhoA * (EI * k**2 + kGA) + rhoI * kGA * k**2)
        c = kGA * k**2 * (EI * k**2 + kGA) - (kGA * k) ** 2
        w2 = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
        assert w**2 == pytest.approx(w2, rel=1e-9)


@pytest.mark.parametrize("mu", [0.0, 0.3, 2.0])
def test_timoshenko_shear_beam_limit(mu):
    """EI -> inf, rhoI = 0: pure shear beam, kappa L tan(kappa L) = 1/mu."""
    L, kGA, rhoA = 1.0, 1.0, 1.0
    EI = 1e7 * kGA * L**2
    m = mu * rhoA * L
    f = ref.timoshenko_cantilever_frequencies(L, EI, kGA, rhoA, 0.0, m_tip=m, n_modes=3, dlam=2e-4)
    kap = 2 * np.pi * f * np.sqrt(rhoA / kGA) * L
    if mu == 0.0:
        np.testing.assert_allclose(kap, (np.arange(1, 4) - 0.5) * np.pi, rtol=1e-6)
    else:
        np.testing.assert_allclose(kap * np.tan(kap) * mu, 1.0, rtol=1e-5)


def _timoshenko_ritz(L, EI, kGA, rhoA, rhoI, m_tip, J_tip, N=22, n_modes=3):
    """Rayleigh-Ritz Timoshenko cantilever (integrated-Legendre basis), Hz."""
    xg, wg = np.polynomial.legendre.leggauss(2 * N + 4)
    xi, wq = 0.5 * (xg + 1), 0.5 * wg
    phi = np.empty((N, xi.size))
    dphi = np.empty((N, xi.size))
    tip = np.empty(N)
    for k in range(N):
        Pk = Legendre.basis(k, domain=[0, 1])
        Ik = Pk.integ(lbnd=0)
        phi[k], dphi[k], tip[k] = Ik(xi), Pk(xi), Ik(1.0)
    W = np.diag(wq)
    G = lambda a, b: a @ W @ b.T  # noqa: E731
    # dofs: w = L sum a_k phi_k, psi = sum b_k phi_k
    K = np.zeros((2 * N, 2 * N))
    M = np.zeros((2 * N, 2 * N))
    a, b = slice(0, N), slice(N, 2 * N)
    K[a, a] = L * kGA * G(dphi, dphi)
    K[a, b] = -L * kGA * G(dphi, phi)
    K[b, a] = K[a, b].T
    K[b, b] = L * (EI / L**2 * G(dphi, dphi) + kGA * G(phi, phi))
    M[a, a] = L * rhoA * L**2 * G(phi, phi) + m_tip * L**2 * np.outer(tip, tip)
    M[b, b] = L * rhoI * G(phi, phi) + J_tip * np.outer(tip, tip)
    w2 = eigh(K, M, eigvals_only=True)
    return np.sqrt(w2[:n_modes]) / (2 * np.pi)


@pytest.mark.parametrize("m_tip,J_tip", [(0.0, 0.0), (60.0, 0.0), (60.0, 2.0), (0.0, 5.0)])
def test_timoshenko_thick_beam_vs_ritz(m_tip, J_tip):
    # steel, L = 1 m, h = 0.2 m, b = 0.1 m (slenderness L/h = 5), k = 5/6
    E, nu, rho, L, h, bw = 210e9, 0.3, 7850.0, 1.0, 0.2, 0.1
    A, I = bw * h, bw * h**3 / 12
    kGA = 5 / 6 * E / (2 * (1 + nu)) * A
    args = (L, E * I, kGA, rho * A, rho * I)
    f_ex = ref.timoshenko_cantilever_frequencies(*args, m_tip=m_tip, J_tip=J_tip)
    f_rz = _timoshenko_ritz(*args, m_tip, J_tip)
    np.testing.assert_allclose(f_ex, f_rz, rtol=1e-8)
    # shear and rotary inertia lower the frequencies w.r.t. EB
    f_eb = ref.euler_bernoulli_cantilever_frequencies(L, E * I, rho * A, m_tip=m_tip)
    if J_tip == 0.0:
        assert np.all(f_ex < f_eb)


def test_timoshenko_paper_link_close_to_eb():
    p = ref.paper_params()
    G = 0.7e11 / 2.66
    b, t = 0.04, 4.4519e-3
    kGA = 5 / 6 * G * b * t
    f_t = ref.timoshenko_cantilever_frequencies(p["l"][0], p["EI"][0], kGA, p["rhoA"][0], p["rhoI"][0], m_tip=1.2)
    f_e = ref.euler_bernoulli_cantilever_frequencies(p["l"][0], p["EI"][0], p["rhoA"][0], m_tip=1.2)
    np.testing.assert_allclose(f_t, f_e, rtol=1e-3)
    assert np.all(f_t <= f_e)


# ---------------------------------------------------------------------------
# Static tip deflection
# ---------------------------------------------------------------------------


def test_static_tip_formulas_and_field_matrix():
    L, EI, kGA, P = 1.2, 3.0, 40.0, 0.7
    d_t = ref.timoshenko_cantilever_static_tip(L, EI, kGA, P)
    d_e = ref.euler_bernoulli_cantilever_static_tip(L, EI, P)
    assert d_t == pytest.approx(P * L**3 / (3 * EI) + P * L / kGA, rel=1e-15)
    assert d_e == pytest.approx(P * L**3 / (3 * EI), rel=1e-15)
    # omega = 0 field matrix: solve for V0, M0 with V(L) = P, M(L) = 0
    sigma = EI / (kGA * L**2)
    F = ref.timoshenko_field_matrix(0.0, sigma, 0.0, 1.0)
    y0 = np.linalg.solve(F[np.ix_([2, 3], [2, 3])], [P * L**2 / EI, 0.0])
    wL = L * (F[0, 2:] @ y0)
    assert wL == pytest.approx(d_t, rel=1e-12)
