"""The residual and the Newton matrix of all coordinates, compiled.

:func:`assemble`, from Python (``Chain.residual_and_tangent`` with the compiled backend)
and from the compiled step alike, works from the per-link invariants of :mod:`.link_terms`
and the elastic products of :mod:`.elastic_products`: the
Jacobian row of a mass point of link ``i`` is nonzero only in the *frame columns* of link
``i`` (the joint angles ``theta_1..theta_i`` and the tip ``w, psi`` of links ``1..i-1``) and
in the DOFs of its own element, so nothing of size ``n_q x n_q`` is formed but the matrix's
pattern (``Layout.Z_ptr``, ``Layout.Z_idx``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .elastic_products import _band_products
from .link_terms import (
    _base_arm,
    _base_root,
    _geometric,
    _joints_and_internal,
    _link_sums_invariants,
    _link_sums_points,
    _stiffening,
    _stiffening_rows,
    _to_next_root,
)
from .numba_internals import NO_REFCOUNT, load_quickly


@njit(cache=True, inline="always")
def runtime(flag):
    """``flag`` as a run-time boolean. numba compiles a function once for each *literal*
    value of a flag argument (a constant ``True`` at the call); passed through here, the
    assembly is compiled once for every use, and for the booleans a call from Python passes
    (each literal version is a compilation of the assembly and its callees of its own)."""
    return bool(flag)


@njit(cache=True, inline="always")
def clear_pattern(lay, A):
    """Zero the entries of ``A`` the assembly adds to (``Layout.Z_ptr``, ``Z_idx``); the
    others are zero from its allocation and never written (a dense reset is n_q^2: 5 MB at
    32 links)."""
    Z_ptr, Z_idx = lay.Z_ptr, lay.Z_idx
    for r in range(Z_ptr.size - 1):
        for k in range(Z_ptr[r], Z_ptr[r + 1]):
            A[r, Z_idx[k]] = 0.0


@njit(cache=True, **NO_REFCOUNT)
def assemble(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, R, A, tangent, a_zero, lowrank, points):
    """``R`` and, with ``tangent``, ``A``, from per-link inertia invariants (``R`` and the
    pattern of ``A``, ``Layout.Z_ptr``, ``Z_idx``, are reset: ``A`` must be zero elsewhere, as from
    ``np.zeros``; without ``tangent`` ``A`` is not touched; ``a_zero``: the caller left ``A``
    all zero, the reset is skipped, as ``evaluation.newton_matrix`` does, which clears ``A``
    after each use). ``lowrank``: in the low-rank arrowhead form (below; only with
    ``tangent``). ``points``: None, or the mass points
    (:class:`.layout.Points`) to evaluate the same per-link sums point by point instead
    (:func:`_link_sums_points`), the direct form the invariants are checked against
    (tests/test_compiled_loop.py); with None, numba compiles none of that code.

    A point of link ``i`` has local coordinates ``c_p = d_p + C_p e`` (``d_p``: its
    undeformed place, ``e``: the link's elastic DOFs) and acceleration
    ``a_p = AR + T g_p`` with ``g_p = (al S - w^2 I) c_p + 2 w S C_p e' + C_p e''``. Every
    point sum (:func:`_link_sums_points`) is linear or quadratic in ``e, e', e''`` with
    constant coefficients: ``sum m``, ``sum m d`` (md), ``sum m |d|^2`` (Id), ``sum m C``
    (MCx, MCy), ``sum m C^T d`` (Cd), ``sum m C^T S d`` (CSd), ``M_E = sum m C^T C`` and
    ``G_E = sum m C^T S C`` (antisymmetric). With ``U = T^T (AR - g)``:

    * residual, own DOFs: ``MC^T U + al CSd - w^2 Cd + (al G_E - w^2 M_E) e + 2 w G_E e' + M_E e''``;
    * residual, frame columns: ``JR^T F + b s`` with ``F = m (AR - g) + T sum m g_p`` and
      ``s = (S sum m c) . U + al sum m |c|^2 + 2 w sum m c . c' + sum m (S c) . c''``;
      the quadratic sums expand to ``Id + 2 Cd.e + e.M_E e``, ``Cd.e' + e'.M_E e``,
      ``CSd.e'' + e''.G_E e`` (and ``sum m (S c).c' = CSd.e' + e'.G_E e``,
      ``sum m c.c'' = Cd.e'' + e''.M_E e``);
    * Newton matrix: ``z_p = -b_y c + a_y S c - 2 c_q w c' + 2 c_qd S c' + c_q S c''`` (the
      ``z`` of :func:`_link_sums_points`) and ``Y^T S c``, ``-S u_p``, ``c . u_p`` are linear in
      ``c, c', c''`` too, so ``sum m z``, ``sum m (S c).z``, ``sum m C^T z``,
      ``sum m C^T Y^T S c`` and the geometric term's ``sum m C^T (-S u)``, ``sum m c.u``
      follow from the same invariants and six sparse products ``M_E e, G_E e, M_E e',
      G_E e', M_E e'', G_E e''``.

    The same numbers as the point-by-point sums to round-off, at a cost independent of
    the number of mass points."""
    B, L, tc, tcy, fc, sl_lo, sl_hi = lay.B, lay.L, lay.tc, lay.tcy, lay.fc, lay.sl_lo, lay.sl_hi
    K_val, C_val, grav, mtot, MCx = lay.K_val, lay.C_val, lay.grav, lay.mtot, lay.MCx
    MCy, E_ptr, E_idx, E_M, E_G, E_link = lay.MCy, lay.E_ptr, lay.E_idx, lay.E_M, lay.E_G, lay.E_link
    D_off, D_val = lay.D_off, lay.D_val
    n, nq = B.shape
    nf = fc.shape[1]
    # M_E e, G_E e, M_E e', G_E e', M_E e'', G_E e'' (zero in the rows of the joint angles);
    # the root kinematics; per-link frame data; the own-DOF sums of the Newton matrix
    yM, yG, yMd, yGd, yMdd, yGdd, JR, ER = sc.yM, sc.yG, sc.yMd, sc.yGd, sc.yMdd, sc.yGdd, sc.JR, sc.ER
    DR, AR, cols, JRl, XRl, ya, yb, betas = sc.DR, sc.AR, sc.cols, sc.JRl, sc.XRl, sc.ya, sc.yb, sc.betas
    v_own, w_own, g_own, F_own, s2_own, v1v = sc.v_own, sc.w_own, sc.g_own, sc.F_own, sc.s2_own, sc.v1v
    f_int, fC, Pc, Qc, ownb = sc.f_int, sc.fC, sc.Pc, sc.Qc, sc.ownb
    has_int, Uc, rc_link, kg = sc.has_int, sc.Uc, sc.rc_link, sc.kg
    stiff = lay.stiffening  # geometric stiffening: the coefficients kg of each link (_stiffening)
    # the low-rank arrowhead (lowrank: a workspace with its arrays): the couplings of
    # the interior own DOFs with the frame columns are not written to A but kept as the
    # factors of their rank-3 form (Pc, Qc and the vectors MCx, MCy, w_own, v_own; see
    # gather_lowrank); the own DOFs in the border (ownb) are written as usual. For a link
    # with an interior block (has_int) the frame-frame block, rank 3 on the same Qc, is kept
    # as its other factor Uc too and added in that block's Schur update (lowrank_factor)
    lowrank = tangent and lowrank
    R[:] = 0.0
    JR[:, :] = 0.0
    AR[:] = 0.0
    if tangent and not a_zero:
        clear_pattern(lay, A)
    if tangent:
        ER[:, :] = 0.0
        DR[:, :] = 0.0
    if lay.base_cols[0] >= 0:
        _base_root(lay, q, qd, qdd, c_qdd, JR, ER, DR, AR, R, A, tangent)
    # (the residual alone needs four of the six: M_E e' and G_E e'' enter only the matrix);
    # in the same pass over the diagonals, the elastic and damping forces f_int = K q + C q'
    # (added to R by _joints_and_internal, in its place)
    damped = lay.rayleigh
    _band_products(D_off, D_val, q, qd, qdd, yM, yG, yMd, yGd, yMdd, yGdd, f_int, fC, tangent, damped)
    if damped:
        for r in range(nq):
            f_int[r] += fC[r]
    # ya, yb: Y = ya I + yb S of each link; v_own = sum m C^T z, w_own = sum m C^T Y^T S c,
    # g_own = sum m C^T (-S u); F_own = sum m (a_p - g), s2_own = sum m c . u of each link
    for i in range(n):
        beta = 0.0
        w = 0.0
        al = 0.0
        nfi = 0
        for k in range(nf):
            f = fc[i, k]
            if f < 0:
                continue
            cols[nfi] = f
            nfi += 1
            b = B[i, f]
            beta += b * q[f]
            w += b * qd[f]
            al += b * qdd[f]
        betas[i] = beta
        cb = np.cos(beta)
        sb = np.sin(beta)
        w2 = w * w
        a_y = c_qdd - c_q * w2
        b_y = c_q * al + 2.0 * c_qd * w
        ya[i] = a_y
        yb[i] = b_y
        if tangent:
            for a in range(nfi):
                f = cols[a]
                # root Jacobian and X of the root in the link frame: T^T JR, T^T XR
                x0 = c_q * DR[0, f] + c_qd * ER[0, f] + c_qdd * JR[0, f]
                x1 = c_q * DR[1, f] + c_qd * ER[1, f] + c_qdd * JR[1, f]
                JRl[0, a] = cb * JR[0, f] + sb * JR[1, f]
                JRl[1, a] = -sb * JR[0, f] + cb * JR[1, f]
                XRl[0, a] = cb * x0 + sb * x1
                XRl[1, a] = -sb * x0 + cb * x1
        r0 = AR[0] - grav[0]
        r1 = AR[1] - grav[1]
        U0 = cb * r0 + sb * r1
        U1 = -sb * r0 + cb * r1
        if points is not None:
            F0, F1, s_R, s2, Mz0, Mz1, Mc0, Mc1, s_zz = _link_sums_points(
                i, lay, points, q, qd, qdd, c_q, c_qd, c_qdd, cb, sb, w, al, a_y, b_y, AR, R, v_own, w_own, g_own)
        else:
            F0, F1, s_R, s2, Mz0, Mz1, Mc0, Mc1, s_zz = _link_sums_invariants(
                i, lay, yM, yG, yMd, yGd, yMdd, yGdd, q, qd, qdd, c_q, c_qd, cb, sb, w, al, a_y, b_y, U0, U1,
                r0, r1, R, v_own, w_own, g_own, tangent)
        mt = mtot[i]
        for a in range(nfi):
            f = cols[a]
            R[f] += JR[0, f] * F0 + JR[1, f] * F1 + B[i, f] * s_R
        F_own[i, 0] = F0
        F_own[i, 1] = F1
        if stiff:
            kg[i, 0] = -U0
            kg[i, 1] = w2
            if tangent:
                _stiffening_rows(i, lay, sc, cols[:nfi], JR, cb, sb, mt, Mc0, Mc1, c_qdd)
        if tangent:
            s2_own[i] = s2
            for a in range(nfi):
                fa = cols[a]
                ba = B[i, fa]
                ja0 = JRl[0, a]
                ja1 = JRl[1, a]
                jz = ja0 * Mz0 + ja1 * Mz1
                # JRl^T Y (row of the frame-own block)
                jy0 = ja0 * a_y + ja1 * b_y
                jy1 = -ja0 * b_y + ja1 * a_y
                # the frame-frame block is rank 3, u_a . (XRl_b, B_b): three products per
                # entry (this block grows as the square of the frame columns, N^3 in all)
                u0 = mt * ja0 + ba * Mc0
                u1 = mt * ja1 + ba * Mc1
                u2 = jz + s_zz * ba
                if lowrank and has_int[i]:
                    Uc[i, a, 0] = u0
                    Uc[i, a, 1] = u1
                    Uc[i, a, 2] = u2
                else:
                    for bb in range(nfi):
                        A[fa, cols[bb]] += u0 * XRl[0, bb] + u1 * XRl[1, bb] + u2 * B[i, cols[bb]]
                if lowrank:
                    # A[fa, k] = Pc[i, a] . (MCx, MCy, w_own)[k], A[k, fa] = (MCx, MCy, v_own)[k] . Qc[i, a]
                    Pc[i, a, 0] = jy0
                    Pc[i, a, 1] = jy1
                    Pc[i, a, 2] = ba
                    Qc[i, a, 0] = XRl[0, a]
                    Qc[i, a, 1] = XRl[1, a]
                    Qc[i, a, 2] = ba
                    for j in range(ownb.shape[1]):
                        k = ownb[i, j]
                        if k < 0:
                            continue
                        A[fa, k] += jy0 * MCx[i, k] + jy1 * MCy[i, k] + ba * w_own[k]
                        A[k, fa] += MCx[i, k] * XRl[0, a] + MCy[i, k] * XRl[1, a] + v_own[k] * ba
                    continue
                for k in range(sl_lo[i], sl_hi[i]):
                    A[fa, k] += jy0 * MCx[i, k] + jy1 * MCy[i, k] + ba * w_own[k]
                    A[k, fa] += MCx[i, k] * XRl[0, a] + MCy[i, k] * XRl[1, a] + v_own[k] * ba
        if i < n - 1:
            # (the columns as a slice, not a count: a count that starts at 0 made numba compile
            # this twice, once for the literal 0)
            _to_next_root(i, B, L, tc, tcy, q, qd, qdd, cb, sb, w, al, cols[:nfi], JR, ER, DR, AR, tangent)
    if tangent:
        # own-own blocks: sum m C^T Y C = a sum m C^T C + b sum m C^T S C (constant matrices),
        # with the stiffness and damping c_q K + c_qd C on the same pattern
        for r in range(nq):
            i = E_link[r]
            if i < 0:
                continue
            a = ya[i]
            b = yb[i]
            for k in range(E_ptr[r], E_ptr[r + 1]):
                A[r, E_idx[k]] += a * E_M[k] + b * E_G[k] + c_q * K_val[k] + c_qd * C_val[k]
        if c_q != 0.0:
            _geometric(B, L, tc, tcy, fc, sl_lo, sl_hi, q, c_q, betas, g_own, F_own, s2_own, v1v, A,
                       lowrank, ownb, has_int, Uc)
            if lay.base_cols[0] >= 0:
                _base_arm(lay, q, c_q, F_own, A)
            if lowrank:
                # the geometric stiffness's own-frame part c_q B[i, f] v1v[k] (both ways) has
                # the direction of the third factor: fold it into the vectors
                for k in range(nq):
                    if E_link[k] >= 0:
                        w_own[k] += c_q * v1v[k]
                        v_own[k] += c_q * v1v[k]
    if stiff:
        _stiffening(lay, sc, q, c_q, c_qdd, betas, F_own, R, A, tangent)
    _joints_and_internal(lay, q, qd, qdd, c_q, c_qd, c_qdd, f_int, R, A, tangent, lowrank, has_int, Uc, rc_link)


load_quickly(assemble)  # (Python calls it: flexdeploy.chain)
