"""A second derivation of the rigid chain's equations of motion, by sympy.

Independent of the closed form of ``reference_mechanisms`` (its g_a, G_ab bookkeeping):
the position of every material point is written from the kinematics (base centre of
mass, attitude, joint offset, link angles), the kinetic energy is the integral of
1/2 rhoA |r'(x)|^2 along each link plus tip masses and rotary inertias, the gravity
potential -g . sum m r likewise, and Lagrange's equations are differentiated
symbolically: M = d^2 T / dq' dq', h = (d^2 T / dq' dq) q' - dT/dq - Q_g, Q_g = -dV/dq.
Same coordinates q as ``reference_mechanisms.ChainDynamics``. Nothing from
``flexdeploy`` is imported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy as sp


@dataclass(frozen=True)
class LagrangeEquations:
    """Lambdified M(q) and h(q, q') - Q_gravity(q) (the same split as ChainDynamics.bias)."""

    n_coordinates: int
    mass_fn: Callable
    bias_fn: Callable

    def mass_matrix(self, q) -> np.ndarray:
        return np.array(self.mass_fn(*q), float)

    def bias(self, q, u) -> np.ndarray:
        return np.array(self.bias_fn(*q, *u), float).ravel()


def lagrange_equations(mech) -> LagrangeEquations:
    """Derive and lambdify the equations of motion of `mech` (a reference_mechanisms.Mechanism).

    Every mass point p (position r_p(q), mass m_p) gives T = 1/2 q'^T M q' with
    M = sum m_p J_p^T J_p + sum J_rot b^T b (J_p = dr_p/dq, b = d beta / dq); the link
    integrals are polynomials of degree 2 in x, exact with 2-point Gauss-Legendre points.
    Lagrange's equations then give h_k = sum_ij (dM_ki/dq_j - 1/2 dM_ij/dq_k) q'_i q'_j."""
    n, base = len(mech.links), mech.base
    N = n + 3 if base else n
    q = sp.Matrix(sp.symbols(f"q0:{N}"))
    u = sp.Matrix(sp.symbols(f"u0:{N}"))
    thetas = q[3:, 0] if base else q
    e = lambda a: sp.Matrix([sp.cos(a), sp.sin(a)])  # noqa: E731
    masses: list[tuple[float, sp.Matrix]] = []  # (mass, position)
    rotors: list[tuple[float, sp.Expr]] = []  # (rotary inertia, angle)
    if base:
        phi, rb = q[2], q[:2, 0]
        dx, dy = (float(v) for v in base.joint_offset_m)
        root = rb + sp.Matrix([[sp.cos(phi), -sp.sin(phi)], [sp.sin(phi), sp.cos(phi)]]) @ sp.Matrix([dx, dy])
        masses.append((float(base.mass_kg), rb))
        rotors.append((float(base.inertia_kg_m2), phi))
        beta = phi
    else:
        root, beta = sp.zeros(2, 1), sp.Integer(0)
    nodes = ((1 - 1 / np.sqrt(3.0)) / 2, (1 + 1 / np.sqrt(3.0)) / 2)
    for lk, jt, th in zip(mech.links, mech.joints, thetas):
        beta = beta + int(jt.sense) * th
        L, rA = float(lk.length_m), float(lk.mass_per_length_kg_m)
        masses += [(rA * L / 2, root + xi * L * e(beta)) for xi in nodes]
        masses.append((float(lk.tip_mass_kg), root + L * e(beta)))
        rot = float(lk.rotary_inertia_per_length_kg_m) * L + float(lk.tip_rotary_inertia_kg_m2)
        rotors.append((rot + float(jt.rotary_inertia_kg_m2), beta))
        root = root + L * e(beta)
    M = sp.zeros(N, N)
    for m, r in masses:
        J = r.jacobian(q)
        M += m * J.T @ J
    for inertia, angle in rotors:
        b = sp.Matrix([angle]).jacobian(q)
        M += inertia * b.T @ b
    M = M.applyfunc(sp.expand)
    dM = [M.diff(qk) for qk in q]  # dM[k][i, j] = dM_ij / dq_k
    h = sp.Matrix([sum((dM[j][k, i] - dM[k][i, j] / 2) * u[i] * u[j] for i in range(N) for j in range(N))
                   for k in range(N)])
    V = -sum((m * sp.Matrix([float(g) for g in mech.gravity_m_s2]).dot(r) for m, r in masses), sp.Integer(0))
    h += sp.Matrix([V]).jacobian(q).T
    args = list(q) + list(u)
    return LagrangeEquations(N, sp.lambdify(list(q), M, "numpy", cse=True), sp.lambdify(args, h, "numpy", cse=True))
