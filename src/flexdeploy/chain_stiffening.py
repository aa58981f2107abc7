"""Geometric stiffening of a chain on the numpy backend (docs/theory.md §Geometric stiffening).

Each flexible link ``i`` adds ``K_G,i e_i`` to its own rows of the residual, with
``K_G = -U_x G_mass + omega^2 G_moment - N_out G_1`` (:mod:`flexdeploy.elements.stiffening`):
``U = T^T (a_root - g)`` the acceleration of its root in its frame, ``omega`` its frame's rate,
``N_out`` the axial component in its frame of ``sum m (a_p - g)`` over the links beyond it.
Here ``G_mass`` and ``G_moment`` are the point sums ``sum_p m_p G(x_p)`` and
``sum_p m_p x_p G(x_p)`` over the link's mass points; the compiled assembly
(:func:`flexdeploy.compiled.link_terms._stiffening`) takes the same matrices as integrals of
the outboard mass (:func:`flexdeploy.elements.stiffening.slope_grams`), which they equal to
round-off.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .elements.stiffening import SlopeGrams, foreshortening


def chain_grams(chain) -> SlopeGrams:
    """The links' :class:`SlopeGrams` as ``(n_q, n_q)`` matrices, block diagonal on the
    links' DOFs (the compiled layout's)."""
    nq = chain.n_q
    out = SlopeGrams(np.zeros((nq, nq)), np.zeros((nq, nq)), np.zeros((nq, nq)))
    for fe, sl in zip(chain.fe, chain.slices):
        if fe.n_dof:
            for dst, G in zip(out, fe.grams):
                dst[sl, sl] = G
    return out


def point_grams(chain) -> list[SlopeGrams | None]:
    """Each link's :class:`SlopeGrams` from its mass points (None for a rigid link)."""
    out = []
    for fe in chain.fe:
        if not fe.n_dof:
            out.append(None)
            continue
        base = fe.full if fe.full is not None else fe
        G = foreshortening(base.theory, base.order, base.n_elements, base.length, base.n_dof, fe.x_p)
        if fe.basis is not None:
            G = np.einsum("ki,pkl,lj->pij", fe.basis, G, fe.basis)
        # (the last mass point is the tip's, at x = l, massless or not: G_1 = G(l))
        out.append(SlopeGrams(one=G[-1], mass=np.einsum("p,pij->ij", fe.m_p, G),
                              moment=np.einsum("p,p,pij->ij", fe.m_p, fe.x_p, G)))
    return out


class StiffeningTerms(NamedTuple):
    """The geometric stiffening of a chain at a state (:func:`stiffening_terms`)."""

    force: np.ndarray  # (n_q,) K_G e of every link on its DOFs
    matrix: np.ndarray  # (n_q, n_q) K_G, block diagonal
    kg: np.ndarray  # (n, 3) each link's coefficients (-U_x, omega^2, -N_out)
    u: np.ndarray | None  # (n_q, 2n) with c_qdd: c_qdd d(K_G e)/dqdd = u v^T
    v: np.ndarray | None  # (n_q, 2n)


def stiffening_terms(chain, q, qd, ps, at, c_qdd: float | None = None) -> StiffeningTerms:
    """The :class:`StiffeningTerms` at ``(q, qd)`` from the points' kinematics ``ps``
    (:class:`flexdeploy.chain.PointState`, with accelerations) and their ``a - g`` ``at``;
    with ``c_qdd`` also the acceleration coupling's factors: per link
    ``-(G_mass e) (x) c_qdd dU_x/dqdd`` and ``-(G_1 e) (x) c_qdd dN_out/dqdd``, from the root's
    Jacobian and the points' ``sum m J_p`` beyond the link."""
    n, nq = chain.n_links, chain.n_q
    beta = chain.B @ q
    omega = chain.B @ qd
    f = np.zeros(nq)
    KG = np.zeros((nq, nq))
    kg = np.zeros((n, 3))
    coupled = c_qdd is not None
    u = np.zeros((nq, 2 * n)) if coupled else None
    v = np.zeros((nq, 2 * n)) if coupled else None
    F_out = np.zeros(2)
    P_out = np.zeros((2, nq))  # sum m J_p beyond the link
    for i in reversed(range(n)):
        c, s = np.cos(beta[i]), np.sin(beta[i])
        axis = np.array([c, s])  # the link's x axis
        U_x = axis @ (ps.root_a[i] - chain.gravity)
        kg[i] = (-U_x, omega[i] ** 2, -(axis @ F_out))
        grams = chain._point_grams[i]
        sl, rg = chain.slices[i], chain._ranges[i]
        if grams is not None:
            K = kg[i, 0] * grams.mass + kg[i, 1] * grams.moment + kg[i, 2] * grams.one
            KG[sl, sl] = K
            f[sl] = K @ q[sl]
            if coupled:
                u[sl, 2 * i] = grams.mass @ q[sl]
                u[sl, 2 * i + 1] = grams.one @ q[sl]
                v[:, 2 * i] = -c_qdd * (axis @ ps.root_J[i])
                v[:, 2 * i + 1] = -c_qdd * (axis @ P_out)
        F_out = F_out + chain.m_p[rg] @ at[rg]
        if coupled:
            P_out = P_out + np.einsum("p,pak->ak", chain.m_p[rg], ps.J[rg])
    return StiffeningTerms(f, KG, kg, u, v)


def stiffening_forms(chain, q) -> np.ndarray:
    """``phi[i] = 1/2 e_i^T (G_mass, G_moment, G_1) e_i`` of every link at ``q`` (n, 3)."""
    phi = np.zeros((chain.n_links, 3))
    for i, (grams, sl) in enumerate(zip(chain._point_grams, chain.slices)):
        if grams is not None:
            e = q[sl]
            phi[i] = [0.5 * e @ G @ e for G in (grams.mass, grams.moment, grams.one)]
    return phi
