"""Independent reference solutions for the ``flexdeploy`` test-suite.

This module is deliberately self-contained: it uses only numpy / scipy and
does **not** import anything from the ``flexdeploy`` package.  Everything is
derived from first principles (closed-form Lagrange equations, exact
transfer matrices of the Timoshenko beam, classical characteristic
equations).

Units: SI throughout (m, kg, s, N, N m, rad).  Frequencies returned by the
beam functions are in Hz; angular rates are in rad/s.

Contents
--------
1. Rigid planar two-link chain with torsion springs and joint torques
   (``rigid_two_link`` and helpers, paper data ``paper_params``).
2. Timoshenko / Euler-Bernoulli cantilever natural frequencies with tip
   mass (and tip rotary inertia for Timoshenko).
3. Static tip deflection of a cantilever under a tip load.

Derivation summary for the rigid two-link chain
-----------------------------------------------
Absolute link angles: beta_1 = s_1 theta_1, beta_2 = beta_1 + s_2 theta_2,
i.e. beta_dot = T theta_dot with T = [[s_1, 0], [s_1, s_2]].

Per link i define (about its root, joint i):

* mass             m_i  = rhoA_i l_i + m_tip_i                          [kg]
* first moment     S_i  = rhoA_i l_i^2 / 2 + m_tip_i l_i                [kg m]
* inertia          I_i  = rhoA_i l_i^3 / 3 + rhoI_i l_i + m_tip_i l_i^2 + J_i
                                                                      [kg m^2]

Link 1 rotates about the origin: KE_1 = 1/2 I_1 beta_1_dot^2.
Link 2's root moves with velocity l_1 beta_1_dot e_1perp, its material point
x has velocity l_1 beta_1_dot e_1perp + x beta_2_dot e_2perp, hence

    KE_2 = 1/2 m_2 l_1^2 beta_1_dot^2
         + S_2 l_1 cos(beta_2 - beta_1) beta_1_dot beta_2_dot
         + 1/2 I_2 beta_2_dot^2.

(The joint inertia J_2 is a pure rotary inertia riding on link 2, i.e. it is
included in I_2 and carries no translational mass.)

With a = S_2 l_1 and c = cos(beta_2 - beta_1) = cos(s_2 theta_2) = cos theta_2
the mass matrix in beta is  Mb = [[I_1 + m_2 l_1^2, a c], [a c, I_2]]  and in
theta it is  M = T^T Mb T:

    M11 = I_1 + m_2 l_1^2 + I_2 + 2 a cos theta_2
    M12 = s_1 s_2 (I_2 + a cos theta_2)
    M22 = I_2

The Lagrange equations (d/dt dKE/dq_dot - dKE/dq = Q) become

    M11 th1dd + M12 th2dd - a sin th2 (2 w1 w2 + s1 s2 w2^2) = Q1
    M12 th1dd + M22 th2dd + a sin th2 w1^2                   = Q2

with Q_i = k_s,i (theta0_i - theta_i) + torque_i, torque_i = +tau_i
("constant") or -tau_i tanh(w_i / omega_reg) ("friction").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import brentq

__all__ = [
    "paper_params",
    "PAPER_PARAMS",
    "rigid_two_link_mass_matrix",
    "rigid_two_link_energy",
    "rigid_two_link_potential",
    "rigid_two_link_total_energy",
    "rigid_two_link_rhs",
    "rigid_two_link_lock_rates",
    "rigid_two_link",
    "timoshenko_field_matrix",
    "timoshenko_cantilever_frequencies",
    "euler_bernoulli_cantilever_frequencies",
    "euler_bernoulli_tip_mass_characteristic",
    "timoshenko_cantilever_static_tip",
    "euler_bernoulli_cantilever_static_tip",
]


# ---------------------------------------------------------------------------
# 1. Rigid two-link chain
# ---------------------------------------------------------------------------

#: Paper section data (two aluminium strips).
_PAPER_B = 0.04  # strip width b [m]
_PAPER_T = (4.4519e-3, 4.4370e-3)  # strip thicknesses t_i [m]
_PAPER_RHO = 2700.0  # density [kg/m^3]
_PAPER_E = 0.7e11  # Young's modulus [Pa]


def paper_params(
    sense: Sequence[float] = (1, -1),
    torque_model: str = "friction",
    theta_init: Sequence[float] = (0.0, -np.pi),
    omega_init: Sequence[float] = (0.0, 0.0),
    omega_reg: float = 1e-3,
    tau: Sequence[float] | None = None,
) -> dict[str, Any]:
    """Parameter dictionary of the two-link experiment used in the paper.

    Units: lengths m, masses kg, mass/length kg/m, rhoI kg m (density x
    second moment of area, i.e. rotary inertia per unit length), inertias
    kg m^2, stiffnesses N m/rad, torques N m, angles rad, rates rad/s.

    Parameters
    ----------
    sense : joint senses s_i (each +1 or -1); (1, -1) is the Z-fold.
    torque_model : "constant" (Q_i += tau_i) or "friction"
        (Q_i -= tau_i tanh(omega_i / omega_reg)).
    theta_init, omega_init : initial joint angles [rad] and rates [rad/s].
    omega_reg : friction regularisation rate [rad/s].
    tau : optional override of the torque magnitudes [N m].
    """
    b = _PAPER_B
    t = np.asarray(_PAPER_T, dtype=float)
    area = b * t  # [m^2]
    inertia = b * t**3 / 12.0  # [m^4]
    return {
        "l": np.array([1.0064, 0.945]),
        "rhoA": _PAPER_RHO * area,
        "rhoI": _PAPER_RHO * inertia,
        "EI": _PAPER_E * inertia,  # not used by the rigid model
        "m_tip": np.array([1.2, 0.336]),
        "J": np.array([8.5948e-4, 9.2560e-4]),
        "k_s": np.array([0.0789, 0.0768]),
        "theta0": np.deg2rad([300.0, 60.0]),
        "tau": np.array([3.825e-2, 0.0225]) if tau is None else np.asarray(tau, float),
        "torque_model": torque_model,
        "omega_reg": float(omega_reg),
        "sense": np.asarray(sense, dtype=float),
        "theta_init": np.asarray(theta_init, dtype=float),
        "omega_init": np.asarray(omega_init, dtype=float),
    }


#: Default paper parameters (Z-fold, friction torque, folded start).
PAPER_PARAMS: dict[str, Any] = paper_params()


def _link_props(params: dict[str, Any]) -> tuple[float, float, float, float, float]:
    """Return (I_1, I_2, m_2, a = S_2 l_1, l_1) for the rigid chain.

    I_i [kg m^2] is the inertia of link i about its root (incl. section rotary
    inertia rhoI l, tip mass and joint inertia J_i); m_2 [kg] and S_2 [kg m]
    are the mass and first moment of link 2 about joint 2.
    """
    l = np.asarray(params["l"], float)
    rhoA = np.asarray(params["rhoA"], float)
    rhoI = np.asarray(params["rhoI"], float)
    mt = np.asarray(params["m_tip"], float)
    J = np.asarray(params["J"], float)
    I_o = rhoA * l**3 / 3.0 + rhoI * l + mt * l**2 + J
    m2 = rhoA[1] * l[1] + mt[1]
    S2 = rhoA[1] * l[1] ** 2 / 2.0 + mt[1] * l[1]
    return float(I_o[0]), float(I_o[1]), float(m2), float(S2 * l[0]), float(l[0])


def rigid_two_link_mass_matrix(params: dict[str, Any], theta: Sequence[float]) -> np.ndarray:
    """Mass matrix M(theta) [kg m^2] in joint coordinates theta [rad].

    KE = 1/2 theta_dot^T M theta_dot.  Only theta_2 enters (via cos theta_2).
    """
    I1, I2, m2, a, l1 = _link_props(params)
    s1, s2 = (float(v) for v in params["sense"])
    c = np.cos(theta[1])
    M11 = I1 + m2 * l1**2 + I2 + 2.0 * a * c
    M12 = s1 * s2 * (I2 + a * c)
    return np.array([[M11, M12], [M12, I2]])


def rigid_two_link_energy(
    params: dict[str, Any], theta: Sequence[float], omega: Sequence[float]
) -> float:
    """Kinetic energy [J] for joint angles theta [rad] and rates omega [rad/s]."""
    w = np.asarray(omega, float)
    return float(0.5 * w @ rigid_two_link_mass_matrix(params, theta) @ w)


def rigid_two_link_potential(params: dict[str, Any], theta: Sequence[float]) -> float:
    """Torsion-spring potential energy [J]: sum 1/2 k_s (theta0 - theta)^2."""
    k = np.asarray(params["k_s"], float)
    th0 = np.asarray(params["theta0"], float)
    th = np.asarray(theta, float)
    return float(0.5 * np.sum(k * (th0 - th) ** 2))


def rigid_two_link_total_energy(
    params: dict[str, Any], theta: Sequence[float], omega: Sequence[float]
) -> float:
    """Kinetic + spring energy [J] (conserved when tau = 0)."""
    return rigid_two_link_energy(params, theta, omega) + rigid_two_link_potential(params, theta)


def _generalized_forces(params: dict[str, Any], theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Generalized forces Q [N m] on theta: spring + joint torque."""
    k = np.asarray(params["k_s"], float)
    th0 = np.asarray(params["theta0"], float)
    tau = np.asarray(params["tau"], float)
    model = params.get("torque_model", "constant")
    if model == "constant":
        torque = tau
    elif model == "friction":
        torque = -tau * np.tanh(omega / float(params["omega_reg"]))
    else:
        raise ValueError(f"unknown torque_model {model!r}")
    return k * (th0 - theta) + torque


def rigid_two_link_rhs(params: dict[str, Any]) -> Callable[[float, np.ndarray], np.ndarray]:
    """Return f(t, y) for y = [theta_1, theta_2, omega_1, omega_2] (rad, rad/s)."""
    I1, I2, m2, a, l1 = _link_props(params)
    s1, s2 = (float(v) for v in params["sense"])
    ss = s1 * s2
    A0 = I1 + m2 * l1**2 + I2

    def f(t: float, y: np.ndarray) -> np.ndarray:
        th = y[:2]
        w = y[2:]
        c = np.cos(th[1])
        sn = np.sin(th[1])
        M11 = A0 + 2.0 * a * c
        M12 = ss * (I2 + a * c)
        M22 = I2
        Q = _generalized_forces(params, th, w)
        r1 = Q[0] + a * sn * (2.0 * w[0] * w[1] + ss * w[1] ** 2)
        r2 = Q[1] - a * sn * w[0] ** 2
        det = M11 * M22 - M12 * M12
        acc1 = (M22 * r1 - M12 * r2) / det
        acc2 = (M11 * r2 - M12 * r1) / det
        return np.array([w[0], w[1], acc1, acc2])

    return f


def rigid_two_link_lock_rates(
    params: dict[str, Any], theta: Sequence[float], omega_before: Sequence[float]
) -> np.ndarray:
    """Joint rates [rad/s] just after a plastic latch of joint 2.

    Impulsive constraint theta_2_dot+ = 0; the momentum conjugate to theta_1
    (= s_1 x angular momentum of the chain about joint 1) is conserved:

        omega_1+ = omega_1 + s_1 s_2 (I_2 + a cos theta_2) omega_2
                             / (I_1 + m_2 l_1^2 + I_2 + 2 a cos theta_2)
    """
    I1, I2, m2, a, l1 = _link_props(params)
    s1, s2 = (float(v) for v in params["sense"])
    c = np.cos(theta[1])
    w1, w2 = (float(v) for v in omega_before)
    M11 = I1 + m2 * l1**2 + I2 + 2.0 * a * c
    M12 = s1 * s2 * (I2 + a * c)
    return np.array([w1 + M12 * w2 / M11, 0.0])


def rigid_two_link(
    params: dict[str, Any],
    t_end: float,
    event_theta2_zero: bool = True,
    rtol: float = 1e-11,
    atol: float = 1e-12,
    t_eval: np.ndarray | None = None,
    method: str = "Radau",
) -> dict[str, Any]:
    """Integrate the rigid two-link chain from t = 0 to t_end [s].

    Returns a dict with
      ``t`` [s] (nt,), ``theta`` [rad] (2, nt), ``omega`` [rad/s] (2, nt),
      ``t_event`` [s] (float or None: first theta_2 = 0 crossing from below),
      ``theta_event`` [rad] (2,), ``omega_event`` [rad/s] (2,) (NaN if none),
      ``energy`` [J] (nt,): kinetic + spring energy along the solution,
      ``energy_rel_drift``: max |E - E0| / max(|E0|, KE_max) (useful with tau = 0),
      ``sol``: the raw solve_ivp result.
    """
    f = rigid_two_link_rhs(params)
    y0 = np.concatenate([np.asarray(params["theta_init"], float), np.asarray(params["omega_init"], float)])

    events = None
    if event_theta2_zero:

        def ev(t: float, y: np.ndarray) -> float:
            return y[1]

        ev.terminal = True  # type: ignore[attr-defined]
        ev.direction = 1.0  # type: ignore[attr-defined]
        events = [ev]

    sol = solve_ivp(
        f,
        (0.0, float(t_end)),
        y0,
        method=method,
        rtol=rtol,
        atol=atol,
        events=events,
        t_eval=t_eval,
        dense_output=False,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")

    t_event = None
    theta_event = np.full(2, np.nan)
    omega_event = np.full(2, np.nan)
    if event_theta2_zero and sol.t_events is not None and len(sol.t_events[0]) > 0:
        t_event = float(sol.t_events[0][0])
        theta_event = np.array(sol.y_events[0][0][:2])
        omega_event = np.array(sol.y_events[0][0][2:])

    theta = sol.y[:2]
    omega = sol.y[2:]
    energy = np.array(
        [rigid_two_link_total_energy(params, theta[:, i], omega[:, i]) for i in range(sol.t.size)]
    )
    ke = np.array([rigid_two_link_energy(params, theta[:, i], omega[:, i]) for i in range(sol.t.size)])
    scale = max(abs(energy[0]), float(np.max(ke)) if ke.size else 0.0, np.finfo(float).tiny)
    drift = float(np.max(np.abs(energy - energy[0])) / scale)
    return {
        "t": sol.t,
        "theta": theta,
        "omega": omega,
        "t_event": t_event,
        "theta_event": theta_event,
        "omega_event": omega_event,
        "energy": energy,
        "energy_rel_drift": drift,
        "sol": sol,
    }


# ---------------------------------------------------------------------------
# 2. Cantilever natural frequencies
# ---------------------------------------------------------------------------
#
# Timoshenko beam (w: deflection [m], psi: section rotation [rad]):
#     rhoA w_tt   = d/dx [kGA (w' - psi)]                 = V'
#     rhoI psi_tt = d/dx [EI psi'] + kGA (w' - psi)       = M' + V
# with V = kGA (w' - psi) the internal shear force and M = EI psi' the internal
# moment.  For harmonic motion (factor cos(omega t)):
#     w'   = psi + V / kGA,   psi' = M / EI,
#     V'   = -rhoA omega^2 w, M'   = -V - rhoI omega^2 psi.
# Hamilton's principle gives the boundary term [V dw + M dpsi]_0^L; adding the
# tip kinetic energy 1/2 m w_t(L)^2 + 1/2 J psi_t(L)^2 yields at x = L
#     V(L) = m omega^2 w(L),   M(L) = J omega^2 psi(L).
#
# Non-dimensional form (xi = x/L, wb = w/L, Vb = V L^2/EI, Mb = M L/EI):
#     lam^4 = rhoA omega^2 L^4 / EI,  sigma = EI/(kGA L^2),  r2 = rhoI/(rhoA L^2)
#     wb' = psi + sigma Vb,  psi' = Mb,  Vb' = -lam^4 wb,  Mb' = -Vb - lam^4 r2 psi
#     tip: Vb = lam^4 mu wb,  Mb = lam^4 j psi,  mu = m/(rhoA L), j = J/(rhoA L^3)


def timoshenko_field_matrix(lam: float, sigma: float, r2: float, xi: float = 1.0) -> np.ndarray:
    """Non-dimensional Timoshenko field (transfer) matrix expm(A xi).

    State y = [w/L, psi, V L^2/EI, M L/EI]; lam = L (rhoA omega^2/EI)^(1/4),
    sigma = EI/(kGA L^2), r2 = rhoI/(rhoA L^2); xi = x/L (may be negative).
    """
    l4 = lam**4
    A = np.array(
        [
            [0.0, 1.0, sigma, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-l4, 0.0, 0.0, 0.0],
            [0.0, -l4 * r2, -1.0, 0.0],
        ]
    )
    return expm(A * xi)


def _timoshenko_cantilever_char(lam: float, sigma: float, r2: float, mu: float, j: float) -> float:
    """Scaled characteristic function of the clamped / tip-loaded Timoshenko beam.

    Mid-span matching: the 2 solutions satisfying the clamp (w = psi = 0 at
    xi = 0) are propagated to xi = 1/2; the 2 solutions satisfying the tip
    conditions at xi = 1 are propagated backwards to xi = 1/2.  The
    determinant of the 4 x 4 matrix of these (unit-normalised) columns
    vanishes exactly at the natural frequencies.  Column normalisation by a
    positive factor does not change the sign pattern, and splitting at
    mid-span halves the exponential growth (robust up to lam ~ 50).
    """
    l4 = lam**4
    F = timoshenko_field_matrix(lam, sigma, r2, 0.5)
    B = timoshenko_field_matrix(lam, sigma, r2, -0.5)
    left = F[:, 2:4]  # initial states e_V, e_M
    tip = np.array(
        [
            [1.0, 0.0],  # w/L
            [0.0, 1.0],  # psi
            [l4 * mu, 0.0],  # V = m omega^2 w
            [0.0, l4 * j],  # M = J omega^2 psi
        ]
    )
    right = B @ tip
    C = np.hstack([left, -right])
    C = C / np.linalg.norm(C, axis=0)
    return float(np.linalg.det(C))


def _scan_roots(
    fun: Callable[[float], float], n: int, x0: float, dx: float, x_max: float
) -> list[float]:
    """First n sign-change roots of fun on [x0, x_max], grid step dx, brentq-refined."""
    roots: list[float] = []
    xa = x0
    fa = fun(xa)
    while len(roots) < n and xa < x_max:
        xb = xa + dx
        fb = fun(xb)
        if fa == 0.0:
            roots.append(xa)
        elif fa * fb < 0.0:
            roots.append(brentq(fun, xa, xb, xtol=1e-15, rtol=1e-15, maxiter=500))
        xa, fa = xb, fb
    if len(roots) < n:
        raise RuntimeError(f"only {len(roots)} roots found below {x_max}")
    return roots[:n]


def timoshenko_cantilever_frequencies(
    L: float,
    EI: float,
    kGA: float,
    rhoA: float,
    rhoI: float,
    m_tip: float = 0.0,
    J_tip: float = 0.0,
    n_modes: int = 3,
    dlam: float = 2e-3,
) -> np.ndarray:
    """Exact natural frequencies [Hz] of a clamped-free Timoshenko beam.

    Parameters: L [m], EI [N m^2], kGA [N], rhoA [kg/m], rhoI [kg m]
    (rotary inertia per unit length), m_tip [kg], J_tip [kg m^2] (tip point
    mass and rotary inertia at x = L).  rhoI may be 0 (shear beam) and kGA
    may be very large (EB limit).  ``dlam`` is the scan step in
    lam = L (rhoA omega^2/EI)^(1/4).
    """
    sigma = EI / (kGA * L**2)
    r2 = rhoI / (rhoA * L**2)
    mu = m_tip / (rhoA * L)
    j = J_tip / (rhoA * L**3)
    fun = lambda lam: _timoshenko_cantilever_char(lam, sigma, r2, mu, j)  # noqa: E731
    lams = np.array(_scan_roots(fun, n_modes, 1e-3, dlam, 60.0))
    omega = (lams / L) ** 2 * np.sqrt(EI / rhoA)
    return omega / (2.0 * np.pi)


def euler_bernoulli_tip_mass_characteristic(lam: float, mu: float) -> float:
    """EB cantilever-with-tip-mass characteristic function divided by cosh(lam).

    f = 1 + cos(lam) cosh(lam) + mu lam (cos(lam) sinh(lam) - sin(lam) cosh(lam)),
    lam = beta L, mu = m_tip/(rhoA L).  Returned as f / cosh(lam) (no overflow).
    """
    sech = 1.0 / np.cosh(lam)
    return float(sech + np.cos(lam) + mu * lam * (np.cos(lam) * np.tanh(lam) - np.sin(lam)))


def euler_bernoulli_cantilever_frequencies(
    L: float, EI: float, rhoA: float, m_tip: float = 0.0, n_modes: int = 3
) -> np.ndarray:
    """Natural frequencies [Hz] of a clamped-free EB beam with a tip point mass.

    L [m], EI [N m^2], rhoA [kg/m], m_tip [kg].  omega = (lam/L)^2 sqrt(EI/rhoA).
    """
    mu = m_tip / (rhoA * L)
    fun = lambda lam: euler_bernoulli_tip_mass_characteristic(lam, mu)  # noqa: E731
    lams = np.array(_scan_roots(fun, n_modes, 1e-3, 1e-3, 400.0))
    omega = (lams / L) ** 2 * np.sqrt(EI / rhoA)
    return omega / (2.0 * np.pi)


# ---------------------------------------------------------------------------
# 3. Static tip deflection
# ---------------------------------------------------------------------------


def timoshenko_cantilever_static_tip(L: float, EI: float, kGA: float, P: float) -> float:
    """Tip deflection [m] of a Timoshenko cantilever under tip load P [N]: P L^3/(3 EI) + P L/kGA."""
    return P * L**3 / (3.0 * EI) + P * L / kGA


def euler_bernoulli_cantilever_static_tip(L: float, EI: float, P: float) -> float:
    """Tip deflection [m] of an EB cantilever under tip load P [N]: P L^3/(3 EI)."""
    return P * L**3 / (3.0 * EI)
