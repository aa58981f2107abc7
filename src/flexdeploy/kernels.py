"""Compiled (numba) kernels: the residual, the Newton matrix and a whole Newton step.

The same equations as the numpy reference path of :class:`flexdeploy.chain.Chain`
(``backend="numpy"``), written point by point so that the sparsity of the kinematics is
used instead of dense products:

* the Jacobian row of a mass point of link ``i`` is nonzero only in the *frame columns*
  of link ``i`` (the joint angles ``theta_1..theta_i`` and the tip ``w, psi`` of links
  ``1..i-1``, which move its floating frame) and in the DOFs of its own element
  (``own columns``). For the paper case a point has at most 12 of the 98 entries, so
  ``sum_p m_p J_p^T X_p`` costs ``12 x 12`` per point instead of ``98 x 98``;
* the Newton matrix is an *arrowhead*: the interior DOFs of each link (all but the tip
  DOFs that later links hang on) couple only with the DOFs of the same link, within the
  element band, and with the few *border* coordinates (free joint angles and the tip DOFs
  of links 1..n-1). :func:`arrow_solve` eliminates each link's banded interior block and
  then solves the small dense Schur complement on the border, ``O(n_dof b^2)`` instead of
  ``O(n_dof^3)``. It does not pivot inside the banded blocks (they are dominated by the
  symmetric positive definite ``c_qdd M + K``); a pivot that is small against its row
  makes it give up, and the caller falls back to a dense LU with partial pivoting;
* those couplings are of low rank: a link's interior DOFs meet its frame columns only
  through the frame's motion, three vectors each way (``MCx, MCy`` and ``v_own`` or
  ``w_own``), and the link's frame-frame block is rank 3 on the same frame factors. From a
  border of ``LOWRANK_MIN_BORDER`` coordinates on the compiled step keeps them so
  (:func:`gather_lowrank`, :func:`lowrank_factor`): nothing of size interior x border is
  assembled, gathered or eliminated, and each block's Schur update is rank 3 plus its own
  border DOFs instead of a product over its rows.

Everything the kernels need is a tuple of constant arrays, the *layout*, built once per
chain by :func:`build_layout`; see there for the meaning of each entry.

Padded index rows (``-1`` = unused, always at the end of a row) are skipped with
``continue``, never left with ``break``: a ``break`` in a loop of a numba-inlined helper
keeps an NRT incref/decref pair per array argument in every call (35 ns against 1 ns per
call, ``python benchmarks/profile_step.py --refcount``), which was most of the fixed cost
of an evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit
from numba.core import cgutils, types
from numba.core.cpu import CPUTargetOptions
from numba.core.errors import TypingError
from numba.extending import intrinsic
from numba.np.linalg import F_INT_nbtype, F_INT_nptype

# Kernels that allocate nothing are compiled without numba's reference counting (its
# private but long-standing ``_nrt`` option): every array they touch belongs to a caller
# that holds it, and the incref/decref pairs numba's pruner leaves cost about 0.9 us per
# call of the assembly and half of a rigid step (perf: 51 % of the rigid case's samples).
# The whole compiled step runs so (compiled_loop.advance and everything it calls; BLAS and
# LAPACK through numba's entry points on pointers, _schur_gemm and _getrf_transposed). A
# kernel compiled so cannot allocate (numba refuses to compile it). Without the option,
# plain njit.
NO_REFCOUNT = {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {}

class Arrow(NamedTuple):
    """The block structure of the free coordinates in arrowhead order (:func:`arrow_order`):
    interior block ``b`` is rows ``blk_lo[b] .. blk_hi[b]`` with half-bandwidth
    ``blk_hb[b]``, coupled with the first ``blk_nb[b]`` border coordinates; the border
    starts at ``n_int``."""

    blk_lo: np.ndarray
    blk_hi: np.ndarray
    blk_hb: np.ndarray
    blk_nb: np.ndarray
    n_int: int


class Layout(NamedTuple):
    """The constant arrays the kernels need, built once per chain by :func:`build_layout`
    (``n`` links, ``nq`` coordinates, ``P`` mass points; int arrays pad with -1)."""

    B: np.ndarray  # (n, nq) frame-angle rows: beta = B q
    L: np.ndarray  # (n,) link lengths
    pt_lo: np.ndarray  # (n,) int: first mass point of each link
    pt_hi: np.ndarray  # (n,) int: one past its last
    x_p: np.ndarray  # (P,) undeformed place of each mass point, x
    y_p: np.ndarray  # (P,) y
    m_p: np.ndarray  # (P,) mass
    pc: np.ndarray  # (P, nc) int: own columns of each point (global index)
    pcx: np.ndarray  # (P, nc) C_p rows: c_p = [x_p, y_p] + [pcx, pcy] . q[pc]
    pcy: np.ndarray  # (P, nc)
    tc: np.ndarray  # (n, nt) int: tip columns of each link
    tcy: np.ndarray  # (n, nt): w_i(l_i) = tcy . q[tc]
    fc: np.ndarray  # (n, nf) int: frame columns of each link
    sl_lo: np.ndarray  # (n,) int: elastic DOF range of each link, start
    sl_hi: np.ndarray  # (n,) int: stop
    rc: np.ndarray  # (nr, nrc) int: rotary inertias: angle = rv . q[rc]
    rv: np.ndarray  # (nr, nrc)
    rJ: np.ndarray  # (nr,) their inertias
    K_ptr: np.ndarray  # CSR of the stiffness K and the Rayleigh damping C (the pattern is
    K_idx: np.ndarray  # shared with E_ptr, E_idx: the union of the four matrices)
    K_val: np.ndarray
    C_val: np.ndarray
    joint: np.ndarray  # (6, n): k_s, theta0, tau, is_friction, omega_reg, [0, 0]: 1 if there is damping
    grav: np.ndarray  # (2,) gravity
    mtot: np.ndarray  # (n,) sum m of each link
    MCx: np.ndarray  # (n, nq) sum m C of each link, x
    MCy: np.ndarray  # (n, nq) y
    E_ptr: np.ndarray  # CSR of M_E = sum m C^T C and G_E = sum m C^T S C
    E_idx: np.ndarray
    E_M: np.ndarray
    E_G: np.ndarray
    E_link: np.ndarray
    Cd: np.ndarray  # (n, nq) sum m C^T d of each link (d_p = [x_p, y_p])
    CSd: np.ndarray  # (n, nq) sum m C^T S d
    md: np.ndarray  # (n, 2) sum m d
    Id: np.ndarray  # (n,) sum m |d|^2
    Z_ptr: np.ndarray  # CSR pattern of the Newton matrix: every entry the assembly adds to
    Z_idx: np.ndarray  # (the rest of A stays zero; A must start zeroed, see _assemble_inv)
    D_off: np.ndarray  # (nd,) int: M_E, G_E, K, C by diagonals (DIA):
    D_val: np.ndarray  # (4, nd, nq): D_val[s, d, r] = X_s[r, r + D_off[d]]; empty where it does not pay


@njit(cache=True)
def assemble(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, want_M, R, A, M):
    """Fill ``R`` (nq), ``A = c_q dR/dq + c_qd dR/dqd + c_qdd dR/dqdd`` (nq, nq) and, with
    ``want_M``, the mass matrix ``M`` (= ``A`` at ``c = (0, 0, 1)``). The terms of
    ``Chain.residual_and_tangent``, by :func:`_assemble_inv` in the work arrays ``sc``
    (:func:`new_scratch`, reused from call to call)."""
    if want_M:
        _assemble_inv(lay, sc, q, qd, qdd, 0.0, 0.0, 1.0, R, M, runtime(True), runtime(False))
    _assemble_inv(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, R, A, runtime(True), runtime(False))


@njit(cache=True, inline="always")
def runtime(flag):
    """``flag`` as a run-time boolean. numba compiles a function once for each *literal*
    value of a flag argument (a constant ``True`` at the call); passed through here, the
    assembly is compiled once for every use (measured: 15.9 s of compilation for the two
    literal versions of ``_assemble_inv`` and their callees)."""
    return bool(flag)


class Scratch(NamedTuple):
    """Work arrays of :func:`_assemble_inv` and the compiled Newton step (allocated once
    per chain or workspace by :func:`new_scratch`, not per evaluation). ``n``: links,
    ``nq``: coordinates, ``nf``: the widest set of frame columns of a link."""

    yM: np.ndarray  # (nq,) M_E e
    yG: np.ndarray  # (nq,) G_E e
    yMd: np.ndarray  # (nq,) M_E e'
    yGd: np.ndarray  # (nq,) G_E e'
    yMdd: np.ndarray  # (nq,) M_E e''
    yGdd: np.ndarray  # (nq,) G_E e''
    JR: np.ndarray  # (2, nq) Jacobian of the current link's root position
    ER: np.ndarray  # (2, nq) its c_q / c_qd derivative terms
    DR: np.ndarray  # (2, nq)
    AR: np.ndarray  # (2,) the root's acceleration
    cols: np.ndarray  # (nf,) int: the current link's frame columns
    JRl: np.ndarray  # (2, nf) JR on those columns
    XRl: np.ndarray  # (2, nf)
    ya: np.ndarray  # (n,)
    yb: np.ndarray  # (n,)
    betas: np.ndarray  # (n,) frame angles
    v_own: np.ndarray  # (nq,) own-DOF factor vectors of the low-rank couplings
    w_own: np.ndarray  # (nq,)
    g_own: np.ndarray  # (nq,)
    F_own: np.ndarray  # (n, 2) per-link force sums
    s2_own: np.ndarray  # (n,)
    v1v: np.ndarray  # (nq,)
    f_int: np.ndarray  # (nq,) internal (elastic and damping) forces
    fC: np.ndarray  # (nq,)
    a_zero: np.ndarray  # (1,) bool: the caller left A all zero (the assembly skips its reset)
    Pc: np.ndarray  # (n, nf, 3) low-rank factors of the frame couplings
    Qc: np.ndarray  # (n, nf, 3)
    lr_on: np.ndarray  # (1,) bool: assemble in the low-rank arrowhead form
    ownb: np.ndarray  # (n, w) int: own border DOFs of each link (_own_border)
    has_int: np.ndarray  # (n,) bool: the link has interior DOFs
    Uc: np.ndarray  # (n, nf, 3) the frame-frame factor of each link
    rc_link: np.ndarray  # (nr,) int: the link each rotary inertia turns with (_rotary_links)


def new_scratch(lay) -> Scratch:
    """A :class:`Scratch` for the chain of layout ``lay``, zeroed."""
    n, nq = lay.B.shape
    nf = lay.fc.shape[1]
    nf1 = max(nf, 1)
    ownb, has_int = _own_border(lay)
    z = np.zeros
    return Scratch(yM=z(nq), yG=z(nq), yMd=z(nq), yGd=z(nq), yMdd=z(nq), yGdd=z(nq), JR=z((2, nq)),
                   ER=z((2, nq)), DR=z((2, nq)), AR=z(2), cols=z(nf, dtype=np.int64), JRl=z((2, nf)),
                   XRl=z((2, nf)), ya=z(n), yb=z(n), betas=z(n), v_own=z(nq), w_own=z(nq), g_own=z(nq),
                   F_own=z((n, 2)), s2_own=z(n), v1v=z(nq), f_int=z(nq), fC=z(nq), a_zero=z(1, dtype=np.bool_),
                   Pc=z((n, nf1, 3)), Qc=z((n, nf1, 3)), lr_on=z(1, dtype=np.bool_), ownb=ownb, has_int=has_int,
                   Uc=z((n, nf1, 3)), rc_link=_rotary_links(lay))


def _rotary_links(lay) -> np.ndarray:
    """``(nr,)`` int: for each rotary inertia (layout 15-17) the link ``i`` it turns with,
    if its angle is ``B_i q`` on link ``i``'s frame columns (a joint's, a tip's besides its
    own DOFs), else -1 (see :func:`_joints_and_internal`)."""
    B, fc, sl_lo, sl_hi, rc, rv = lay.B, lay.fc, lay.sl_lo, lay.sl_hi, lay.rc, lay.rv
    n = B.shape[0]
    out = np.full(rc.shape[0], -1, dtype=np.int64)
    for r in range(rc.shape[0]):
        cols = [(int(c), float(v)) for c, v in zip(rc[r], rv[r]) if c >= 0]
        i = max((c for c, v in cols if c < n and v != 0.0), default=-1)
        if i < 0:
            continue
        frame = {int(f) for f in fc[i] if f >= 0}
        # every column outside link i's own DOFs is a frame column of it, with B_i's weight
        ok = all(c in frame and v == B[i, c] for c, v in cols if not sl_lo[i] <= c < sl_hi[i])
        # and every nonzero of B_i is in the row
        ok = ok and all(f in {c for c, _ in cols} for f in frame if B[i, f] != 0.0)
        if ok:
            out[r] = i
    return out


def _own_border(lay) -> tuple[np.ndarray, np.ndarray]:
    """``(ownb, has_interior)``: ``(n, w)`` int, -1 padded, the own DOFs of each link that
    the low-rank arrowhead keeps in the border (:func:`arrow_order` with ``lowrank``):
    those that are frame columns of a later link (its tip) or in a rotary-inertia group
    (layout 15); and ``(n,)`` bool, whether the link has others (an interior block)."""
    B, fc, sl_lo, sl_hi, rc = lay.B, lay.fc, lay.sl_lo, lay.sl_hi, lay.rc
    n, nq = B.shape
    mask = np.zeros(nq, dtype=np.bool_)
    mask[fc[fc >= 0]] = True
    mask[rc[rc >= 0]] = True
    own = [np.arange(sl_lo[i], sl_hi[i])[mask[sl_lo[i]:sl_hi[i]]] for i in range(n)]
    w = max([1] + [k.size for k in own])
    out = np.full((n, w), -1, dtype=np.int64)
    for i, k in enumerate(own):
        out[i, :k.size] = k
    has_int = np.array([sl_hi[i] - sl_lo[i] > own[i].size for i in range(n)], dtype=np.bool_)
    return out, has_int


@njit(cache=True, **NO_REFCOUNT)
def _assemble_inv(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, R, A, tangent, point_sums):
    """``R`` and, with ``tangent``, ``A``, from per-link inertia invariants (``R`` and the
    pattern of ``A``, layout 36-37, are reset: ``A`` must be zero elsewhere, as from
    ``np.zeros``; without ``tangent`` ``A`` is not touched; the reset is skipped when the
    scratch's flag ``a_zero[0]`` says the caller left ``A`` all zero, as
    ``compiled_loop._refactor`` does after :func:`gather_arrow` with ``clear``; the
    assembly sets it back to 0). ``point_sums``: the same per-link
    sums evaluated point by point instead (:func:`_link_sums_points`), the direct form the
    invariants are checked against (tests/test_compiled_loop.py).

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
    (B, L, pt_lo, pt_hi, x_p, y_p, m_p, pc, pcx, pcy, tc, tcy, fc, sl_lo, sl_hi,
     rc, rv, rJ, K_ptr, K_idx, K_val, C_val, joint, grav,
     mtot, MCx, MCy, E_ptr, E_idx, E_M, E_G, E_link, Cd, CSd, md, Id, Z_ptr, Z_idx, D_off, D_val) = lay
    n, nq = B.shape
    nf = fc.shape[1]
    # M_E e, G_E e, M_E e', G_E e', M_E e'', G_E e'' (zero in the rows of the joint angles);
    # the root kinematics; per-link frame data; the own-DOF sums of the Newton matrix
    (yM, yG, yMd, yGd, yMdd, yGdd, JR, ER, DR, AR, cols, JRl, XRl, ya, yb, betas,
     v_own, w_own, g_own, F_own, s2_own, v1v, f_int, fC, a_zero, Pc, Qc, lr_on, ownb, has_int, Uc, rc_link) = sc
    # the low-rank arrowhead (lr_on, set by compiled_loop.new_workspace): the couplings of
    # the interior own DOFs with the frame columns are not written to A but kept as the
    # factors of their rank-3 form (Pc, Qc and the vectors MCx, MCy, w_own, v_own; see
    # gather_lowrank); the own DOFs in the border (ownb) are written as usual. For a link
    # with an interior block (has_int) the frame-frame block, rank 3 on the same Qc, is kept
    # as its other factor Uc too and added in that block's Schur update (lowrank_factor)
    lowrank = tangent and lr_on[0]
    R[:] = 0.0
    JR[:, :] = 0.0
    AR[:] = 0.0
    if tangent and not a_zero[0]:
        # reset only the entries the assembly adds to (layout 36, 37); the others of A are
        # zero from its allocation and never written (a dense reset is n_q^2: 5 MB at 32 links)
        if pattern_is_sparse(lay):
            for r in range(nq):
                for k in range(Z_ptr[r], Z_ptr[r + 1]):
                    A[r, Z_idx[k]] = 0.0
        else:  # a small chain: the pattern is most of A, a dense pass (a memset) is cheaper
            A[:, :] = 0.0
    if tangent:
        a_zero[0] = False  # A holds this assembly now
        ER[:, :] = 0.0
        DR[:, :] = 0.0
    # (the residual alone needs four of the six: M_E e' and G_E e'' enter only the matrix);
    # in the same pass over the shared pattern (layout 27-28 = 18-19), the elastic and
    # damping forces f_int = K q + C q' (added to R by _joints_and_internal, in its place)
    damped = joint[5, 0] != 0.0
    if D_off.size:
        _band_products(D_off, D_val, q, qd, qdd, yM, yG, yMd, yGd, yMdd, yGdd, f_int, fC, tangent, damped)
    else:
        for r in range(nq):
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            a4 = 0.0
            a5 = 0.0
            fk = 0.0
            fcd = 0.0
            for k in range(E_ptr[r], E_ptr[r + 1]):
                c = E_idx[k]
                em = E_M[k]
                eg = E_G[k]
                qc = q[c]
                qdc = qd[c]
                a0 += em * qc
                a1 += eg * qc
                a3 += eg * qdc
                a4 += em * qdd[c]
                fk += K_val[k] * qc
                if damped:
                    fcd += C_val[k] * qdc
                if tangent:
                    a2 += em * qdc
                    a5 += eg * qdd[c]
            f_int[r] = fk
            fC[r] = fcd
            yM[r] = a0
            yG[r] = a1
            yMd[r] = a2
            yGd[r] = a3
            yMdd[r] = a4
            yGdd[r] = a5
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
        if point_sums:
            F0, F1, s_R, s2, Mz0, Mz1, Mc0, Mc1, s_zz = _link_sums_points(
                i, lay, q, qd, qdd, c_q, c_qd, c_qdd, cb, sb, w, al, a_y, b_y, AR, R, v_own, w_own, g_own)
        else:
            F0, F1, s_R, s2, Mz0, Mz1, Mc0, Mc1, s_zz = _link_sums_invariants(
                i, lay, yM, yG, yMd, yGd, yMdd, yGdd, q, qd, qdd, c_q, c_qd, cb, sb, w, al, a_y, b_y, U0, U1,
                r0, r1, R, v_own, w_own, g_own, tangent)
        mt = mtot[i]
        for a in range(nfi):
            f = cols[a]
            R[f] += JR[0, f] * F0 + JR[1, f] * F1 + B[i, f] * s_R
        if tangent:
            F_own[i, 0] = F0
            F_own[i, 1] = F1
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
            _to_next_root(i, B, L, tc, tcy, q, qd, qdd, cb, sb, w, al, cols, nfi, JR, ER, DR, AR, tangent)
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
            if lowrank:
                # the geometric stiffness's own-frame part c_q B[i, f] v1v[k] (both ways) has
                # the direction of the third factor: fold it into the vectors
                for k in range(nq):
                    if E_link[k] >= 0:
                        w_own[k] += c_q * v1v[k]
                        v_own[k] += c_q * v1v[k]
    _joints_and_internal(lay, q, qd, qdd, c_q, c_qd, c_qdd, f_int, R, A, tangent, lowrank, has_int, Uc, rc_link)


# the diagonal (DIA) products from this many coordinates on (layout 38-39). Measured
# (one-off timing of both forms), us per residual / residual and Newton matrix, CSR
# against DIA: 18 DOFs (6 modes per link) 0.91 / 2.15 against 1.07 / 2.52; 34 (the paper
# case, Euler-Bernoulli) 1.15 / 2.30 against 0.97 / 2.31; 98 (Timoshenko) 3.75 / 8.79
# against 2.60 / 8.45
DIA_MIN_ROWS = 32


@njit(cache=True, inline="always")
def _diag_axpy(y, v, x, o):
    """``y[r] += v[r] x[r + o]`` for the rows ``r`` of diagonal ``o`` (``0 <= r, r + o <
    n``): written on slices, so that the loop has no index arithmetic that may be negative
    (which numba wraps around, and which keeps LLVM from vectorizing it)."""
    n = y.size
    r0 = max(0, -o)
    r1 = max(r0, min(n, n - o))  # (an empty range, not an early return: in a numba-inlined
    # helper that keeps reference counts on its arrays, 0.7 us per output row)
    yv = y[r0:r1]
    vv = v[r0:r1]
    xv = x[r0 + o:r1 + o]
    for j in range(r1 - r0):
        yv[j] += vv[j] * xv[j]


@njit(cache=True, **NO_REFCOUNT)
def _band_products(D_off, D_val, q, qd, qdd, yM, yG, yMd, yGd, yMdd, yGdd, yK, yC, tangent, damped):
    """``M_E q, G_E q, G_E q', M_E q'', K q`` (and with ``tangent`` ``M_E q', G_E q''``, with
    ``damped`` ``C q'``) from the diagonal storage (layout 38-39), each a loop over one
    diagonal at a time that LLVM vectorizes: 1.5 us for the five of the paper case against
    2.5 us row by row on the CSR (whose accumulators chain one addition per entry). Each
    ``y[r]`` sums its terms in ascending column order, as the CSR rows do, and the padding
    adds exact zeros: the same numbers to the last bit for finite states (a non-finite
    entry of ``q`` spreads over its whole diagonal band here, 0 inf = NaN; the step
    rejects a non-finite residual either way)."""
    nq = q.size
    for r in range(nq):
        yM[r] = 0.0
        yG[r] = 0.0
        yMd[r] = 0.0
        yGd[r] = 0.0
        yMdd[r] = 0.0
        yGdd[r] = 0.0
        yK[r] = 0.0
        yC[r] = 0.0
    for d in range(D_off.size):
        o = D_off[d]
        M = D_val[0, d]
        G = D_val[1, d]
        _diag_axpy(yM, M, q, o)
        _diag_axpy(yG, G, q, o)
        _diag_axpy(yGd, G, qd, o)
        _diag_axpy(yMdd, M, qdd, o)
        _diag_axpy(yK, D_val[2, d], q, o)
        if tangent:
            _diag_axpy(yMd, M, qd, o)
            _diag_axpy(yGdd, G, qdd, o)
        if damped:
            _diag_axpy(yC, D_val[3, d], qd, o)


@njit(cache=True, inline="always")
def pattern_is_sparse(lay):
    """Whether the Newton matrix's pattern (layout 36-37) is at most half of ``A``: then
    resetting it (``_assemble_inv``) or clearing it (``compiled_loop._refactor``) entry by
    entry is cheaper than one dense pass over ``A``."""
    nq = lay.B.shape[1]
    return 2 * lay.Z_idx.size <= nq * nq


@njit(cache=True, **NO_REFCOUNT)
def _link_sums_invariants(i, lay, yM, yG, yMd, yGd, yMdd, yGdd, q, qd, qdd, c_q, c_qd, cb, sb, w, al, a_y, b_y,
                          U0, U1, r0, r1, R, v_own, w_own, g_own, tangent):
    """Link ``i``'s sums from the invariants (see :func:`_assemble_inv`): adds the own-DOF
    residual to ``R``, sets (with ``tangent``) ``v_own = sum m C^T z``, ``w_own = sum m C^T
    Y^T S c``, ``g_own = sum m C^T (-S u)`` on its DOFs, and returns ``(F0, F1, s_R, s2,
    Mz0, Mz1, Mc0, Mc1, s_zz)``: ``sum m (a_p - g)``, ``sum m (S c) . u``, ``sum m c . u``,
    ``sum m z``, ``sum m S c``, ``sum m (S c) . z`` (the last five 0 without ``tangent``)."""
    sl_lo, sl_hi, mtot, MCx, MCy = lay.sl_lo, lay.sl_hi, lay.mtot, lay.MCx, lay.MCy
    Cd, CSd, md, Id = lay.Cd, lay.CSd, lay.md, lay.Id
    w2 = w * w
    Ic = Id[i]  # sum m |c|^2
    s_cd = 0.0  # sum m c . c'
    s_sc = 0.0  # sum m (S c) . c''
    s_scd = 0.0  # sum m (S c) . c'
    s_ccdd = 0.0  # sum m c . c''
    mc0 = md[i, 0]
    mc1 = md[i, 1]
    mv0 = 0.0
    mv1 = 0.0
    ma0 = 0.0
    ma1 = 0.0
    for k in range(sl_lo[i], sl_hi[i]):
        e = q[k]
        ed = qd[k]
        edd = qdd[k]
        Ic += 2.0 * Cd[i, k] * e + e * yM[k]
        s_cd += Cd[i, k] * ed + ed * yM[k]
        s_sc += CSd[i, k] * edd + edd * yG[k]
        s_scd += CSd[i, k] * ed + ed * yG[k]
        s_ccdd += Cd[i, k] * edd + edd * yM[k]
        mc0 += MCx[i, k] * e
        mc1 += MCy[i, k] * e
        mv0 += MCx[i, k] * ed
        mv1 += MCy[i, k] * ed
        ma0 += MCx[i, k] * edd
        ma1 += MCy[i, k] * edd
        R[k] += (MCx[i, k] * U0 + MCy[i, k] * U1 + al * CSd[i, k] - w2 * Cd[i, k] + al * yG[k] - w2 * yM[k]
                 + 2.0 * w * yGd[k] + yMdd[k])
    # sum m g_p = (al S - w^2 I) sum m c + 2 w S sum m c' + sum m c''
    sg0 = -al * mc1 - w2 * mc0 - 2.0 * w * mv1 + ma0
    sg1 = al * mc0 - w2 * mc1 + 2.0 * w * mv0 + ma1
    mt = mtot[i]
    F0 = mt * r0 + cb * sg0 - sb * sg1
    F1 = mt * r1 + sb * sg0 + cb * sg1
    s_R = -mc1 * U0 + mc0 * U1 + al * Ic + 2.0 * w * s_cd + s_sc
    if not tangent:
        return F0, F1, s_R, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    s2 = mc0 * U0 + mc1 * U1 - w2 * Ic - 2.0 * w * s_scd + s_ccdd
    # z = al1 c + al2 S c + al3 c' + al4 S c' + al5 S c''
    al1 = -b_y
    al2 = a_y
    al3 = -2.0 * c_q * w
    al4 = 2.0 * c_qd
    al5 = c_q
    Mz0 = al1 * mc0 - al2 * mc1 + al3 * mv0 - al4 * mv1 - al5 * ma1
    Mz1 = al1 * mc1 + al2 * mc0 + al3 * mv1 + al4 * mv0 + al5 * ma0
    s_zz = al2 * Ic + al3 * s_scd + al4 * s_cd + al5 * s_ccdd
    for k in range(sl_lo[i], sl_hi[i]):
        Cc = Cd[i, k] + yM[k]  # sum m C^T c
        CSc = CSd[i, k] + yG[k]  # sum m C^T S c
        v_own[k] = al1 * Cc + al2 * CSc + al3 * yMd[k] + al4 * yGd[k] + al5 * yGdd[k]
        w_own[k] = a_y * CSc + b_y * Cc
        g_own[k] = MCx[i, k] * U1 - MCy[i, k] * U0 + al * Cc + w2 * CSc + 2.0 * w * yMd[k] - yGdd[k]
    return F0, F1, s_R, s2, Mz0, Mz1, -mc1, mc0, s_zz


@njit(cache=True, inline="always")
def _link_sums_points(i, lay, q, qd, qdd, c_q, c_qd, c_qdd, cb, sb, w, al, a_y, b_y, AR, R, v_own, w_own, g_own):
    """The sums of :func:`_link_sums_invariants` (with ``tangent``), summed point by point:
    for a point with local coordinates ``c_p = d_p + C_p e``, local acceleration
    ``g_p = (al S - w^2 I) c_p + 2 w S c_p' + c_p''`` and ``u_p = T^T (AR + T g_p - g)``,
    ``z_p = c_q S g_p + c_qd (-2 w c_p + 2 S c_p') + c_qdd S c_p`` and
    ``Y^T S c_p = a_y S c_p + b_y c_p``."""
    pt_lo, pt_hi, x_p, y_p, m_p = lay.pt_lo, lay.pt_hi, lay.x_p, lay.y_p, lay.m_p
    pc, pcx, pcy = lay.pc, lay.pcx, lay.pcy
    sl_lo, sl_hi, grav = lay.sl_lo, lay.sl_hi, lay.grav
    nc = pc.shape[1]
    for k in range(sl_lo[i], sl_hi[i]):
        v_own[k] = 0.0
        w_own[k] = 0.0
        g_own[k] = 0.0
    F0 = F1 = s_R = s2 = Mz0 = Mz1 = Mc0 = Mc1 = s_zz = 0.0
    for p in range(pt_lo[i], pt_hi[i]):
        m = m_p[p]
        if m == 0.0:
            continue
        c0 = x_p[p]
        c1 = y_p[p]
        d0 = d1 = dd0 = dd1 = 0.0
        for k in range(nc):
            col = pc[p, k]
            if col < 0:
                continue
            c0 += pcx[p, k] * q[col]
            c1 += pcy[p, k] * q[col]
            d0 += pcx[p, k] * qd[col]
            d1 += pcy[p, k] * qd[col]
            dd0 += pcx[p, k] * qdd[col]
            dd1 += pcy[p, k] * qdd[col]
        g0 = -c1 * al - c0 * w * w - 2.0 * w * d1 + dd0
        g1 = c0 * al - c1 * w * w + 2.0 * w * d0 + dd1
        at0 = AR[0] + cb * g0 - sb * g1 - grav[0]
        at1 = AR[1] + sb * g0 + cb * g1 - grav[1]
        u0 = cb * at0 + sb * at1  # T^T at
        u1 = -sb * at0 + cb * at1
        sc0 = -c1  # S c
        sc1 = c0
        z0 = c_q * (-g1) + c_qd * (-2.0 * w * c0 - 2.0 * d1) + c_qdd * sc0
        z1 = c_q * g0 + c_qd * (-2.0 * w * c1 + 2.0 * d0) + c_qdd * sc1
        yy0 = a_y * sc0 + b_y * c0
        yy1 = a_y * sc1 + b_y * c1
        F0 += m * at0
        F1 += m * at1
        s_R += m * (sc0 * u0 + sc1 * u1)
        s2 += m * (c0 * u0 + c1 * u1)
        Mz0 += m * z0
        Mz1 += m * z1
        Mc0 += m * sc0
        Mc1 += m * sc1
        s_zz += m * (sc0 * z0 + sc1 * z1)
        for k in range(nc):
            col = pc[p, k]
            if col < 0:
                continue
            cx = pcx[p, k]
            cy = pcy[p, k]
            R[col] += m * (cx * u0 + cy * u1)
            v_own[col] += m * (cx * z0 + cy * z1)
            w_own[col] += m * (cx * yy0 + cy * yy1)
            g_own[col] += m * (u1 * cx - u0 * cy)
    return F0, F1, s_R, s2, Mz0, Mz1, Mc0, Mc1, s_zz


@njit(cache=True, inline="always")
def _geometric(B, L, tc, tcy, fc, sl_lo, sl_hi, q, c_q, betas, g_own, F_own, s2_own, v1v, A, lowrank, ownb,
               has_int, Uc):
    """Add ``c_q`` times the geometric stiffness ``d(sum_p m_p J_p^T at_p)/dq`` at fixed
    point accelerations to ``A`` (symmetric), from each link's own sums ``g_own``
    (``sum m C^T (-S u)``), ``F_own`` (``sum m at``), ``s2_own`` (``sum m c . u``) and the
    force its tip carries (everything beyond it), links taken from the free end.
    ``lowrank``: the own-frame entries only for the own DOFs ``ownb`` in the border (the
    others are ``c_q B[i, f] v1v[k]``, folded into the factors by the caller), and for a
    link with an interior block (``has_int``) the frame-frame part ``-s2 c_q B_f B_g`` into
    the third factor ``Uc`` of its frame-frame block instead of ``A``."""
    n, nq = B.shape
    nf = fc.shape[1]
    F0 = 0.0
    F1 = 0.0
    for i in range(n - 1, -1, -1):
        cb = np.cos(betas[i])
        sb = np.sin(betas[i])
        s2 = s2_own[i]
        for k in range(sl_lo[i], sl_hi[i]):
            v1v[k] = g_own[k]
        if i < n - 1:
            U0 = cb * F0 + sb * F1
            U1 = -sb * F0 + cb * F1
            ct1 = 0.0
            for k in range(tc.shape[1]):
                col = tc[i, k]
                if col < 0:
                    continue
                ct1 += tcy[i, k] * q[col]
                v1v[col] += -U0 * tcy[i, k]
            s2 += L[i] * U0 + ct1 * U1
        F0 += F_own[i, 0]
        F1 += F_own[i, 1]
        for a in range(nf):
            f = fc[i, a]
            if f < 0:
                continue
            bf = c_q * B[i, f]
            if bf == 0.0:
                continue
            if lowrank:
                for j in range(ownb.shape[1]):
                    k = ownb[i, j]
                    if k < 0:
                        continue
                    A[f, k] += bf * v1v[k]
                    A[k, f] += bf * v1v[k]
            else:
                for k in range(sl_lo[i], sl_hi[i]):
                    A[f, k] += bf * v1v[k]
                    A[k, f] += bf * v1v[k]
            if lowrank and has_int[i]:
                Uc[i, a, 2] -= s2 * bf
                continue
            for b2 in range(nf):
                g2 = fc[i, b2]
                if g2 < 0:
                    continue
                A[f, g2] -= s2 * bf * B[i, g2]


@njit(cache=True, inline="always")
def _joints_and_internal(lay, q, qd, qdd, c_q, c_qd, c_qdd, f_int, R, A, tangent, lowrank, has_int, Uc, rc_link):
    """Add the joint and tip rotary inertias, the elastic and damping forces ``f_int = K q
    + C q'`` (their derivatives are in the own-own blocks of :func:`_assemble_inv`), the
    springs and the joint torques to ``R`` (and with ``tangent`` their derivatives to ``A``).
    ``lowrank``: a rotary inertia that turns with link ``i = rc_link[r]`` (its angle is
    ``B_i q`` on link ``i``'s frame columns) adds ``c_qdd J B_f B_g`` to their block, which
    for a link with an interior block (``has_int``) goes into the third factor ``Uc`` of
    its frame-frame block; only its entries with the link's own DOFs go into ``A``."""
    B, rc, rv, rJ, joint, fc, sl_lo, sl_hi = lay.B, lay.rc, lay.rv, lay.rJ, lay.joint, lay.fc, lay.sl_lo, lay.sl_hi
    n, nq = B.shape
    # rotary inertias of joints and tips (angles linear in q)
    for r in range(rJ.size):
        ang = 0.0
        for k in range(rc.shape[1]):
            if rc[r, k] < 0:
                continue
            ang += rv[r, k] * qdd[rc[r, k]]
        for a in range(rc.shape[1]):
            ca = rc[r, a]
            if ca < 0:
                continue
            ja = rJ[r] * rv[r, a]
            R[ca] += ja * ang
        if not tangent:
            continue
        i = rc_link[r]
        folded = lowrank and i >= 0 and has_int[i]
        if folded:
            for a in range(fc.shape[1]):
                f = fc[i, a]
                if f < 0:
                    continue
                Uc[i, a, 2] += c_qdd * rJ[r] * B[i, f]
            # the rest: the rows of the link's own DOFs, and their columns in the frame rows
            for a in range(rc.shape[1]):
                ca = rc[r, a]
                if ca < 0 or not sl_lo[i] <= ca < sl_hi[i]:
                    continue
                ja = rJ[r] * rv[r, a]
                for b in range(rc.shape[1]):
                    cb2 = rc[r, b]
                    if cb2 < 0:
                        continue
                    A[ca, cb2] += c_qdd * ja * rv[r, b]
                    if not sl_lo[i] <= cb2 < sl_hi[i]:
                        A[cb2, ca] += c_qdd * rJ[r] * rv[r, b] * rv[r, a]
            continue
        for a in range(rc.shape[1]):
            ca = rc[r, a]
            if ca < 0:
                continue
            ja = rJ[r] * rv[r, a]
            for b in range(rc.shape[1]):
                cb2 = rc[r, b]
                if cb2 < 0:
                    continue
                A[ca, cb2] += c_qdd * ja * rv[r, b]

    # elastic and damping forces, springs and joint torques
    for r in range(nq):
        R[r] += f_int[r]
    for j in range(n):
        k_s = joint[0, j]
        tau = joint[2, j]
        if joint[3, j] != 0.0:
            om = joint[4, j]
            th = np.tanh(qd[j] / om)
            tq = -tau * th
            dtq = -tau / om * (1.0 - th * th)
        else:
            tq = tau
            dtq = 0.0
        R[j] -= k_s * (joint[1, j] - q[j]) + tq
        if tangent:
            A[j, j] += c_q * k_s - c_qd * dtq



@njit(cache=True, inline="always")
def tip_w(tc, tcy, i, x):
    """``w_i(l_i)`` of link ``i`` from ``x = q`` (with ``x = qd``, ``qdd``: its rates), in
    link ``i``'s frame (layout entries 10, 11)."""
    w = 0.0
    for k in range(tc.shape[1]):
        col = tc[i, k]
        if col < 0:
            continue
        w += tcy[i, k] * x[col]
    return w


@njit(cache=True, **NO_REFCOUNT)
def _to_next_root(i, B, L, tc, tcy, q, qd, qdd, cb, sb, w, al, cols, nfi, JR, ER, DR, AR, tangent):
    """Move the root kinematics from link ``i``'s root to its tip (the root of link
    ``i + 1``): acceleration ``AR`` and Jacobian ``JR``, and with ``tangent`` the
    derivatives ``ER = d a/d qd`` and ``DR = d a/d q`` (``cols[:nfi]``: link ``i``'s frame
    columns; ``cb, sb, w, al``: its frame angle's cos, sin, rate and acceleration)."""
    c0 = L[i]
    c1 = tip_w(tc, tcy, i, q)
    d1 = tip_w(tc, tcy, i, qd)
    dd1 = tip_w(tc, tcy, i, qdd)
    g0 = -c1 * al - c0 * w * w - 2.0 * w * d1
    g1 = c0 * al - c1 * w * w + dd1
    tsc0 = -sb * c0 - cb * c1
    tsc1 = cb * c0 - sb * c1
    uu0 = -2.0 * w * c0 - 2.0 * d1
    uu1 = -2.0 * w * c1
    w10 = cb * uu0 - sb * uu1
    w11 = sb * uu0 + cb * uu1
    tsg0 = -sb * g0 - cb * g1
    tsg1 = cb * g0 - sb * g1
    AR[0] += cb * g0 - sb * g1
    AR[1] += sb * g0 + cb * g1
    for k in range(nfi):
        f = cols[k]
        b = B[i, f]
        JR[0, f] += tsc0 * b
        JR[1, f] += tsc1 * b
        if not tangent:
            continue
        ER[0, f] += w10 * b
        ER[1, f] += w11 * b
        DR[0, f] += tsg0 * b
        DR[1, f] += tsg1 * b
    for k in range(tc.shape[1]):
        col = tc[i, k]
        if col < 0:
            continue
        cy = tcy[i, k]
        JR[0, col] = -sb * cy
        JR[1, col] = cb * cy
        if not tangent:
            continue
        ER[0, col] = -2.0 * w * cb * cy
        ER[1, col] = -2.0 * w * sb * cy
        v0 = -al * cy
        v1 = -w * w * cy
        DR[0, col] = cb * v0 - sb * v1
        DR[1, col] = sb * v0 + cb * v1


@njit(cache=True, **NO_REFCOUNT)
def lu_factor(S, piv):
    """In place LU with partial pivoting of the square ``S`` (LAPACK's getrf convention:
    at column ``k`` rows ``k`` and ``piv[k]`` were swapped). False if a pivot is zero or
    non-finite."""
    n = S.shape[0]
    for k in range(n):
        p = k
        vmax = abs(S[k, k])
        for r in range(k + 1, n):
            if abs(S[r, k]) > vmax:
                vmax = abs(S[r, k])
                p = r
        piv[k] = p
        if not (vmax > 0.0) or not np.isfinite(vmax):
            return False
        if p != k:
            for c in range(n):
                S[k, c], S[p, c] = S[p, c], S[k, c]
        inv = 1.0 / S[k, k]
        for r in range(k + 1, n):
            lr = S[r, k] * inv
            S[r, k] = lr
            if lr != 0.0:
                for c in range(k + 1, n):
                    S[r, c] -= lr * S[k, c]
    return True


@njit(cache=True, inline="always")
def lu_solve(S, piv, x):
    """Overwrite ``x`` with ``S^-1 x`` from the factors of :func:`lu_factor`."""
    n = S.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for r in range(n):
        s = x[r]
        for c in range(r):
            s -= S[r, c] * x[c]
        x[r] = s
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= S[r, c] * x[c]
        x[r] = s / S[r, r]


SCHUR_GEMM_MIN_BORDER = 8  # border prefixes at least this wide get the deferred (BLAS) Schur update
LAPACK_LU_MIN_BORDER = 16  # a border at least this wide is LU-factored by LAPACK (getrf)


def _require_c_matrix(ty, name: str) -> None:
    """Typing check of the BLAS/LAPACK intrinsics: they work on raw pointers into the
    storage of a C-contiguous 2-D float64 array."""
    if not (isinstance(ty, types.Array) and ty.ndim == 2 and ty.layout == "C" and ty.dtype == types.float64):
        raise TypingError(f"{name} needs a C-contiguous 2-D float64 array, not {ty}")


@intrinsic
def _getrf_transposed(typingctx, S, ipiv):
    """LAPACK ``getrf`` (numba's ``numba_xxgetrf`` entry point) of the square C-contiguous
    float64 ``S`` read as the column-major matrix ``S^T``: ``S^T = P L U`` in place, pivots
    1-based into ``ipiv`` (Fortran integers). Returns LAPACK's ``info`` (0: factored; k > 0:
    ``U[k-1, k-1]`` is exactly zero)."""
    _require_c_matrix(S, "_getrf_transposed")
    if not (isinstance(ipiv, types.Array) and ipiv.ndim == 1 and ipiv.dtype == F_INT_nbtype):
        raise TypingError(f"_getrf_transposed needs a 1-D {F_INT_nbtype} pivot array")
    sig = types.int32(S, ipiv)

    def codegen(context, builder, signature, args):
        from numba.np.linalg import ensure_lapack

        ensure_lapack()
        a = context.make_array(signature.args[0])(context, builder, args[0])
        p = context.make_array(signature.args[1])(context, builder, args[1])
        n, ld = cgutils.unpack_tuple(builder, a.shape, 2)
        intp_t = context.get_value_type(types.intp)
        vp = cgutils.voidptr_t
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(8), intp_t, intp_t, vp, intp_t, vp])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "numba_xxgetrf")
        return builder.call(fn, (ir.Constant(ir.IntType(8), ord("d")), n, n, builder.bitcast(a.data, vp), ld,
                                 builder.bitcast(p.data, vp)))

    return sig, codegen


@njit(cache=True, **NO_REFCOUNT)
def lu_factor_lapack(S, piv):
    """:func:`lu_factor` by LAPACK, for wide borders: ``S^T = P L U`` (``getrf`` on the
    row-major storage), pivots 0-based into the int64 ``piv`` (their Fortran integers are
    written into its own storage first: no work array). Solve with :func:`lu_solve_lapack`.
    False if a pivot is zero or non-finite."""
    n = S.shape[0]
    if n == 0:
        return True  # getrf rejects lda = 0 (and would leave a Python error set)
    ip = piv.view(F_INT_nptype)
    if _getrf_transposed(S, ip) != 0:
        return False
    # descending: writing piv[k] overwrites Fortran slots >= k, all read already
    for k in range(n - 1, -1, -1):
        piv[k] = ip[k] - 1
    for k in range(n):
        if not np.isfinite(S[k, k]) or S[k, k] == 0.0:
            return False
    return True


@njit(cache=True, inline="always")
def lu_solve_lapack(S, piv, x):
    """Overwrite ``x`` with ``S^-1 x`` from :func:`lu_factor_lapack`: ``S = U^T L^T P^T``
    with ``U^T`` the lower triangle of the row-major storage (diagonal included) and
    ``L^T`` its strict upper triangle (unit diagonal)."""
    n = S.shape[0]
    for r in range(n):
        s = x[r]
        for c in range(r):
            s -= S[r, c] * x[c]
        x[r] = s / S[r, r]
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= S[r, c] * x[c]
        x[r] = s
    for k in range(n - 1, -1, -1):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]


@njit(cache=True, **NO_REFCOUNT)
def border_lu_factor(S, piv):
    """LU of the border's Schur complement ``S``: :func:`lu_factor_lapack` from
    ``LAPACK_LU_MIN_BORDER`` coordinates on, :func:`lu_factor` below (solve with
    :func:`border_lu_solve`, which makes the same choice)."""
    if S.shape[0] >= LAPACK_LU_MIN_BORDER:
        return lu_factor_lapack(S, piv)
    return lu_factor(S, piv)


@njit(cache=True, inline="always")
def border_lu_solve(S, piv, x):
    """Overwrite ``x`` with ``S^-1 x`` from :func:`border_lu_factor`."""
    if S.shape[0] >= LAPACK_LU_MIN_BORDER:
        lu_solve_lapack(S, piv, x)
    else:
        lu_solve(S, piv, x)


@intrinsic
def _schur_gemm(typingctx, W, lo, hi, r0, r1):
    """``W[r0:r1, r0:r1] -= W[r0:r1, lo:hi] @ W[lo:hi, r0:r1]`` in place, by BLAS ``dgemm``
    on the storage of the C-contiguous float64 matrix ``W`` (the blocks must not overlap;
    ``hi > lo`` and ``r1 > r0``). Returns dgemm's status (0).

    numba's own ``np.dot`` allocates (its result, and copies of non-contiguous operands),
    which a kernel compiled without reference counting cannot; this calls the same BLAS
    entry point ``numba_xxgemm`` of numba's helper library directly, on pointers into ``W``.
    In column-major terms the row-major block ``W[a:b, c:d]`` at ``&W[a, c]`` with leading
    dimension ``ld`` is its transpose, so ``C^T -= U^T L^T`` is ``dgemm("n", "n")`` with
    ``A = &W[lo, r0]`` and ``B = &W[r0, lo]``."""
    _require_c_matrix(W, "_schur_gemm")
    sig = types.int32(W, lo, hi, r0, r1)

    def codegen(context, builder, signature, args):
        from numba.np.linalg import ensure_blas

        ensure_blas()
        w_val, lo_v, hi_v, r0_v, r1_v = (
            context.cast(builder, a, t, types.intp) if i else a
            for i, (a, t) in enumerate(zip(args, signature.args)))
        arr = context.make_array(signature.args[0])(context, builder, w_val)
        ld = cgutils.unpack_tuple(builder, arr.shape, 2)[1]
        data = arr.data

        def at(r, c):
            return builder.bitcast(builder.gep(data, [builder.add(builder.mul(r, ld), c)]), cgutils.voidptr_t)

        nb = builder.sub(r1_v, r0_v)
        kk = builder.sub(hi_v, lo_v)
        dbl = context.get_value_type(types.float64)
        alpha = cgutils.alloca_once_value(builder, ir.Constant(dbl, -1.0))
        beta = cgutils.alloca_once_value(builder, ir.Constant(dbl, 1.0))
        intp_t = context.get_value_type(types.intp)
        char = ir.IntType(8)
        vp = cgutils.voidptr_t
        fnty = ir.FunctionType(ir.IntType(32), [char, char, char, intp_t, intp_t, intp_t, vp, vp, intp_t,
                                                vp, intp_t, vp, vp, intp_t])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "numba_xxgemm")
        notrans = ir.Constant(char, ord("n"))
        return builder.call(fn, (ir.Constant(char, ord("d")), notrans, notrans, nb, nb, kk,
                                 builder.bitcast(alpha, vp), at(lo_v, r0_v), ld, at(r0_v, lo_v), ld,
                                 builder.bitcast(beta, vp), at(r0_v, r0_v), ld))

    return sig, codegen


@njit(cache=True, inline="always")
def _band_pivot_inverse(W, k, kend, c0, c1):
    """``1 / W[k, k]``, or 0 if that pivot is zero, non-finite or small against its row
    (``W[k, k:kend]`` and ``W[k, c0:c1]``): the arrowhead eliminations do not pivot."""
    pk = W[k, k]
    rmax = 0.0
    for c in range(k, kend):
        rmax = max(rmax, abs(W[k, c]))
    for c in range(c0, c1):
        rmax = max(rmax, abs(W[k, c]))
    if not (abs(pk) > 1e-12 * rmax) or not np.isfinite(pk):
        return 0.0
    return 1.0 / pk


@njit(cache=True, **NO_REFCOUNT)
def arrow_factor(W, S, piv, blk_lo, blk_hi, blk_hb, blk_nb, n_int):
    """Factor the arrowhead matrix ``W`` (already in arrowhead order) in place: banded
    diagonal blocks ``[blk_lo[b], blk_hi[b])`` of half-bandwidth ``blk_hb[b]`` covering
    ``[0, n_int)``, each coupled only with the first ``blk_nb[b]`` border coordinates,
    then a dense border. The interior is eliminated without pivoting (multipliers kept in
    ``W``); the Schur complement on the border is copied to ``S`` and LU-factored with
    partial pivoting (``piv``; :func:`border_lu_factor`: by LAPACK from
    ``LAPACK_LU_MIN_BORDER`` coordinates on). Returns 0 on success, 1 if a pivot of the banded part is
    zero, non-finite or small against its row (no pivoting is done there), 2 if the
    Schur complement is singular."""
    nf = W.shape[0]
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        bend = n_int + blk_nb[b]
        # a wide border prefix: its Schur update as one matrix product after the block
        # (BLAS) instead of a rank-1 update per pivot (same sums, another order)
        deferred = blk_nb[b] >= SCHUR_GEMM_MIN_BORDER
        for k in range(lo, hi):
            kend = min(k + hb + 1, hi)
            inv = _band_pivot_inverse(W, k, kend, n_int, bend)
            if inv == 0.0:
                return 1
            # rows below in the band, then the border rows this block touches
            for r in range(k + 1, kend):
                lr = W[r, k] * inv
                W[r, k] = lr
                if lr != 0.0:
                    for c in range(k + 1, kend):
                        W[r, c] -= lr * W[k, c]
                    for c in range(n_int, bend):
                        W[r, c] -= lr * W[k, c]
            for r in range(n_int, bend):
                lr = W[r, k] * inv
                W[r, k] = lr
                if lr != 0.0:
                    for c in range(k + 1, kend):
                        W[r, c] -= lr * W[k, c]
                    if not deferred:
                        for c in range(n_int, bend):
                            W[r, c] -= lr * W[k, c]
        if deferred:
            # border block -= (multipliers L_bi) (rows U_ib of the eliminated block)
            if hi > lo:
                _schur_gemm(W, lo, hi, n_int, bend)
    nb = nf - n_int
    for r in range(nb):
        for c in range(nb):
            S[r, c] = W[n_int + r, n_int + c]
    return 0 if border_lu_factor(S, piv) else 2


class LowRank(NamedTuple):
    """The low-rank arrowhead's arrays (:func:`lowrank_structure`; all empty for a
    dense-coupled arrowhead): per interior block ``b`` its link, ``bslot[b, a]`` the frame
    slot (index in ``Layout.fc``) of border coordinate ``a`` of its prefix (-1: not a frame
    column of the link), ``tpos[b, j]`` the prefix positions of the link's own border DOFs
    (-1 padded); and the factor arrays of :func:`gather_lowrank` and :func:`lowrank_factor`."""

    link: np.ndarray  # (nblk,) int
    bslot: np.ndarray  # (nblk, nbm) int
    tpos: np.ndarray  # (nblk, nt) int
    Xr: np.ndarray  # (n_int, nr) right factors of the couplings; overwritten by Z = A_II^-1 Xr
    Xl: np.ndarray  # (n_int, nr) left factors
    YrT: np.ndarray  # (nblk, nr, nbm)
    Yl: np.ndarray  # (nblk, nbm, nr)
    T: np.ndarray  # (nbm, nr)
    core: np.ndarray  # (nr, nr)
    u: np.ndarray  # (nr,)
    Ul: np.ndarray  # (nblk, nbm, 3) the frame-frame factor of each block's link


def empty_lowrank() -> LowRank:
    """The low-rank structure of a dense-coupled arrowhead (:func:`lowrank_structure`): none."""
    i1 = np.zeros(0, dtype=np.int64)
    i2 = np.zeros((0, 0), dtype=np.int64)
    f2 = np.zeros((0, 0))
    f3 = np.zeros((0, 0, 0))
    return LowRank(i1, i2, i2.copy(), f2, f2.copy(), f3, f3.copy(), f2.copy(), f2.copy(), np.zeros(0), f3.copy())


@njit(cache=True, **NO_REFCOUNT)
def gather_lowrank(A, perm, arrow, Af, lr, lay, sc, clear):
    """(Not inlined, as ``lowrank_apply_inplace``: compiled once rather than into each
    caller.) The free Newton matrix in the *low-rank arrowhead* form (assembled with the
    scratch's ``lr_on``, see :func:`_assemble_inv`): each interior block ``b`` (of link
    ``i``) within its band into ``Af``, the border block into ``Af``, and the block's
    couplings with its border prefix ``P`` as

    ``Af[I, P] = Xr YrT^T``, ``Af[P, I] = Yl Xl^T`` (``lr``, :func:`lowrank_structure`)

    with the first three columns the frame coupling (``Xr = (MCx, MCy, v_own)`` on the
    block's DOFs, ``YrT = Qc`` on the frame columns among ``P``; ``Xl = (MCx, MCy, w_own)``,
    ``Yl = Pc``) and one column per own DOF of link ``i`` in the border (``tpos``: the
    element band's entries against it, and a unit vector). The link's frame-frame block,
    rank 3 on the same ``Qc`` (``Uc``, from the assembly), is ``Ul YrT[:3]`` on ``P x P``
    (``Ul = Uc`` on the frame columns among ``P``), added in the block's Schur update.
    ``clear`` as in :func:`gather_arrow` (each entry of ``A`` is read once)."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    lr_link, bslot, tpos, Xr, Xl, YrT, Yl = lr.link, lr.bslot, lr.tpos, lr.Xr, lr.Xl, lr.YrT, lr.Yl
    MCx, MCy = lay.MCx, lay.MCy
    v_own, w_own, Pc, Qc, Uc = sc.v_own, sc.w_own, sc.Pc, sc.Qc, sc.Uc
    Ul = lr.Ul
    nt = tpos.shape[1]
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        nbb = blk_nb[b]
        i = lr_link[b]
        for k in range(lo, hi):
            pk = perm[k]
            for c in range(max(lo, k - hb), min(hi, k + hb + 1)):
                Af[k, c] = _take(A, pk, perm[c], clear)
            Xr[k, 0] = MCx[i, pk]
            Xr[k, 1] = MCy[i, pk]
            Xr[k, 2] = v_own[pk]
            Xl[k, 0] = MCx[i, pk]
            Xl[k, 1] = MCy[i, pk]
            Xl[k, 2] = w_own[pk]
            for j in range(nt):
                t = tpos[b, j]
                if t < 0:
                    Xr[k, 3 + j] = 0.0
                    Xl[k, 3 + j] = 0.0
                    continue
                pt = perm[n_int + t]
                Xr[k, 3 + j] = _take(A, pk, pt, clear)
                Xl[k, 3 + j] = _take(A, pt, pk, clear)
        for a in range(nbb):
            sl = bslot[b, a]
            for c in range(3):
                YrT[b, c, a] = Qc[i, sl, c] if sl >= 0 else 0.0
                Yl[b, a, c] = Pc[i, sl, c] if sl >= 0 else 0.0
                Ul[b, a, c] = Uc[i, sl, c] if sl >= 0 else 0.0
            for j in range(nt):
                one = 1.0 if tpos[b, j] == a else 0.0
                YrT[b, 3 + j, a] = one
                Yl[b, a, 3 + j] = one
    _gather_border(A, perm, n_int, Af, clear)


@njit(cache=True, **NO_REFCOUNT)
def lowrank_factor(W, S, piv, arrow, lr):
    """Factor the low-rank arrowhead of :func:`gather_lowrank` (``W``: the band blocks and
    the border block; ``lr``: the couplings), the counterpart of :func:`arrow_factor`:
    each band block ``A_II`` by LU without pivoting in place, ``Xr`` overwritten by
    ``Z = A_II^-1 Xr``, and the border block updated by the block's Schur term
    ``Yl (Xl^T Z) YrT`` (rank ``3 +`` own border DOFs, instead of a product over the
    block's rows) and, in the same pass, by the link's frame-frame block ``Ul YrT[:3]``,
    then the border's LU into ``S`` with partial pivoting. The work per
    block is ``O(n_I (hb^2 + hb r) + p^2 r)`` for a border prefix of ``p``, where the
    dense coupling costs ``O(n_I p (hb + p))``. Returns 0, 1 (a small band pivot: the
    caller falls back to a dense LU) or 2 (singular border)."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    tpos, Z, Xl, YrT, Yl, T, core = lr.tpos, lr.Xr, lr.Xl, lr.YrT, lr.Yl, lr.T, lr.core
    Ul = lr.Ul
    nf = W.shape[0]
    nr = Z.shape[1]
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        nbb = blk_nb[b]
        for k in range(lo, hi):
            kend = min(k + hb + 1, hi)
            inv = _band_pivot_inverse(W, k, kend, 0, 0)
            if inv == 0.0:
                return 1
            for r in range(k + 1, kend):
                lr_ = W[r, k] * inv
                W[r, k] = lr_
                if lr_ != 0.0:
                    for c in range(k + 1, kend):
                        W[r, c] -= lr_ * W[k, c]
                    for c in range(nr):
                        Z[r, c] -= lr_ * Z[k, c]
        for k in range(hi - 1, lo - 1, -1):
            for c2 in range(k + 1, min(k + hb + 1, hi)):
                u = W[k, c2]
                if u != 0.0:
                    for c in range(nr):
                        Z[k, c] -= u * Z[c2, c]
            inv = 1.0 / W[k, k]
            for c in range(nr):
                Z[k, c] *= inv
        for c1 in range(nr):
            for c2 in range(nr):
                core[c1, c2] = 0.0
        for k in range(lo, hi):
            for c1 in range(nr):
                xl = Xl[k, c1]
                if xl != 0.0:
                    for c2 in range(nr):
                        core[c1, c2] += xl * Z[k, c2]
        for a in range(nbb):
            for c2 in range(nr):
                s = 0.0
                for c1 in range(nr):
                    s += Yl[b, a, c1] * core[c1, c2]
                T[a, c2] = s
            # the link's frame-frame block Ul YrT[:3] (the assembly kept it as Uc)
            for c2 in range(3):
                T[a, c2] -= Ul[b, a, c2]
        # W[P, P] -= T YrT: on row slices (an index n_int + bb, which numba would wrap if
        # negative, keeps LLVM from vectorizing); the own border DOFs' rows of YrT are unit
        # vectors, one entry each
        for a in range(nbb):
            wr = W[n_int + a, n_int:n_int + nbb]
            for c2 in range(3):
                t = T[a, c2]
                yr = YrT[b, c2, 0:nbb]
                for bb in range(nbb):
                    wr[bb] -= t * yr[bb]
            for j in range(nr - 3):
                tj = tpos[b, j]
                if tj >= 0:
                    wr[tj] -= T[a, 3 + j]
    nb = nf - n_int
    for r in range(nb):
        for c in range(nb):
            S[r, c] = W[n_int + r, n_int + c]
    return 0 if border_lu_factor(S, piv) else 2


@njit(cache=True, **NO_REFCOUNT)
def lowrank_apply_inplace(W, S, piv, x, arrow, lr):
    """Overwrite ``x`` with ``W^-1 x`` from the factors of :func:`lowrank_factor`."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    Z, Xl, YrT, Yl = lr.Xr, lr.Xl, lr.YrT, lr.Yl
    u = lr.u
    nf = W.shape[0]
    nr = Z.shape[1]
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        for k in range(lo, hi):
            xk = x[k]
            if xk == 0.0:
                continue
            for r in range(k + 1, min(k + hb + 1, hi)):
                x[r] -= W[r, k] * xk
        for k in range(hi - 1, lo - 1, -1):
            s = x[k]
            for c in range(k + 1, min(k + hb + 1, hi)):
                s -= W[k, c] * x[c]
            x[k] = s / W[k, k]
        for c in range(nr):
            u[c] = 0.0
        for k in range(lo, hi):
            xk = x[k]
            for c in range(nr):
                u[c] += Xl[k, c] * xk
        for a in range(blk_nb[b]):
            s = 0.0
            for c in range(nr):
                s += Yl[b, a, c] * u[c]
            x[n_int + a] -= s
    if nf > n_int:
        border_lu_solve(S, piv, x[n_int:])
    for b in range(blk_lo.size):
        nbb = blk_nb[b]
        for c in range(nr):
            s = 0.0
            for a in range(nbb):
                s += YrT[b, c, a] * x[n_int + a]
            u[c] = s
        for k in range(blk_lo[b], blk_hi[b]):
            s = x[k]
            for c in range(nr):
                s -= Z[k, c] * u[c]
            x[k] = s


@njit(cache=True)
def arrow_apply(W, S, piv, rhs, blk_lo, blk_hi, blk_hb, blk_nb, n_int):
    """``W^-1 rhs`` from the factors of :func:`arrow_factor` (a new array)."""
    x = rhs.copy()
    arrow_apply_inplace(W, S, piv, x, blk_lo, blk_hi, blk_hb, blk_nb, n_int)
    return x


@njit(cache=True, inline="always")
def arrow_apply_inplace(W, S, piv, x, blk_lo, blk_hi, blk_hb, blk_nb, n_int):
    """Overwrite ``x`` with ``W^-1 x`` (:func:`arrow_apply`)."""
    nf = W.shape[0]
    for b in range(blk_lo.size):
        hi = blk_hi[b]
        hb = blk_hb[b]
        bend = n_int + blk_nb[b]
        for k in range(blk_lo[b], hi):
            xk = x[k]
            if xk == 0.0:
                continue
            for r in range(k + 1, min(k + hb + 1, hi)):
                x[r] -= W[r, k] * xk
            for r in range(n_int, bend):
                x[r] -= W[r, k] * xk
    if nf > n_int:
        border_lu_solve(S, piv, x[n_int:])
    for b in range(blk_lo.size - 1, -1, -1):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        bend = n_int + blk_nb[b]
        for k in range(hi - 1, lo - 1, -1):
            s = x[k]
            for c in range(k + 1, min(k + hb + 1, hi)):
                s -= W[k, c] * x[c]
            for c in range(n_int, bend):
                s -= W[k, c] * x[c]
            x[k] = s / W[k, k]


@njit(cache=True)
def arrow_solve(W, rhs, blk_lo, blk_hi, blk_hb, blk_nb, n_int):
    """``(W^-1 rhs, ok)`` by :func:`arrow_factor` and :func:`arrow_apply` (``W`` is
    overwritten with the factors)."""
    nb = W.shape[0] - n_int
    S = np.empty((nb, nb))
    piv = np.empty(nb, dtype=np.int64)
    if arrow_factor(W, S, piv, blk_lo, blk_hi, blk_hb, blk_nb, n_int) != 0:
        return rhs.copy(), False
    return arrow_apply(W, S, piv, rhs, blk_lo, blk_hi, blk_hb, blk_nb, n_int), True


@njit(cache=True, **NO_REFCOUNT)
def _free_system(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, R, A, perm, arrow, Rf, Af, tangent):
    """The residual (and with ``tangent`` the Newton matrix) of the free coordinates
    ``perm``, gathered in that order into ``Rf`` (``Af``: only the arrowhead pattern of
    ``arrow``, see :func:`gather_arrow`); ``sc``: :func:`new_scratch`."""
    _assemble_inv(lay, sc, q, qd, qdd, c_q, c_qd, c_qdd, R, A, runtime(tangent), runtime(False))
    nf = perm.size
    for a in range(nf):
        Rf[a] = R[perm[a]]
    if tangent:
        gather_arrow(A, perm, arrow, Af)


@njit(cache=True, inline="always")
def _take(A, i, j, clear):
    v = A[i, j]
    if clear:
        A[i, j] = 0.0
    return v


@njit(cache=True, inline="always")
def _gather_border(A, perm, n_int, Af, clear):
    """The border block: ``Af[r, c] = A[perm[r], perm[c]]`` for ``r, c >= n_int``."""
    nf = perm.size
    for r in range(n_int, nf):
        pr = perm[r]
        for c in range(n_int, nf):
            Af[r, c] = _take(A, pr, perm[c], clear)


@njit(cache=True, inline="always")
def gather_arrow(A, perm, arrow, Af, clear=False):
    """``Af[a, b] = A[perm[a], perm[b]]`` on the arrowhead pattern only: each interior block
    within its band and against its border prefix (both ways), and the border block.
    :func:`arrow_factor` and :func:`arrow_apply` read nothing else; the other entries of
    ``Af`` are left as they are (the dense fallback of :func:`factor_free` gathers from
    ``A`` itself). Costs ``O(n_int (b + p))`` instead of the ``O(n_f^2)`` of a full gather.

    ``clear``: zero each entry of ``A`` as it is read. The pattern holds every entry the
    assembly writes (layout 36-37), so with those of :func:`arrow_leftover` zeroed as well
    ``A`` is all zero after it, and the next assembly can skip its reset: the
    reset costs a pass over ``A`` (1.4 us at 98 DOFs, 120 us at 800), clearing what is
    read anyway next to nothing."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        bend = n_int + blk_nb[b]
        for k in range(lo, hi):
            pk = perm[k]
            for c in range(max(lo, k - hb), min(hi, k + hb + 1)):
                Af[k, c] = _take(A, pk, perm[c], clear)
            for c in range(n_int, bend):
                Af[k, c] = _take(A, pk, perm[c], clear)
        for r in range(n_int, bend):
            pr = perm[r]
            for c in range(lo, hi):
                Af[r, c] = _take(A, pr, perm[c], clear)
    _gather_border(A, perm, n_int, Af, clear)


@njit(cache=True, **NO_REFCOUNT)
def factor_free(Af, A, perm, arrow, fac):
    """Factor the free Newton matrix ``Af`` (gathered from ``A``) in place: by the
    arrowhead elimination, or when that meets a small pivot, by a dense LU with partial
    pivoting of ``Af`` gathered again. ``fac = (S, piv, mode)`` receives the factors;
    ``mode[0]`` 0 = arrowhead, 1 = dense. Returns False if the matrix is singular."""
    st = factor_arrow(Af, arrow, fac)
    if st == 1:
        return factor_dense(A, perm, fac)
    return st == 0


@njit(cache=True, inline="always")
def factor_arrow(Af, arrow, fac):
    """The arrowhead part of :func:`factor_free`: :func:`arrow_factor`'s status (0 done,
    1 a small pivot: the dense fallback :func:`factor_dense` is needed, 2 singular)."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    S, piv, Sd, pivd, mode, lr = fac
    if lr.link.size:
        st = lowrank_factor(Af, S, piv, arrow, lr)
        if st == 0:
            mode[0] = 2
        return st
    st = arrow_factor(Af, S, piv, blk_lo, blk_hi, blk_hb, blk_nb, n_int)
    if st == 0:
        mode[0] = 0
    return st


@njit(cache=True, inline="always")
def factor_dense(A, perm, fac):
    """The fallback of :func:`factor_free`: ``A[perm, perm]`` by a dense LU with partial
    pivoting into ``fac``; False if singular."""
    S, piv, Sd, pivd, mode, lr = fac
    nf = perm.size
    for a in range(nf):
        for b in range(nf):
            Sd[a, b] = A[perm[a], perm[b]]
    mode[0] = 1
    return lu_factor(Sd, pivd)


@njit(cache=True)
def apply_free(Af, arrow, fac, rhs):
    """``Af^-1 rhs`` from the factors of :func:`factor_free` (a new array)."""
    x = rhs.copy()
    apply_free_inplace(Af, arrow, fac, x)
    return x


@njit(cache=True, inline="always")
def apply_free_inplace(Af, arrow, fac, x):
    """Overwrite ``x`` with ``Af^-1 x`` (:func:`apply_free`)."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    S, piv, Sd, pivd, mode, lr = fac
    if mode[0] == 0:
        arrow_apply_inplace(Af, S, piv, x, blk_lo, blk_hi, blk_hb, blk_nb, n_int)
    elif mode[0] == 2:
        lowrank_apply_inplace(Af, S, piv, x, arrow, lr)
    else:
        lu_solve(Sd, pivd, x)


class Factors(NamedTuple):
    """The factors of the free Newton matrix (:func:`factor_free`, :func:`factor_arrow`,
    :func:`factor_dense`), for ``nf`` free coordinates of which ``n_int`` interior."""

    S: np.ndarray  # (nb, nb) the border's Schur complement, LU-factored (nb = nf - n_int)
    piv: np.ndarray  # (nb,) int: its pivots
    Sd: np.ndarray  # (nf, nf) the dense LU of the fallback
    pivd: np.ndarray  # (nf,) int: its pivots
    mode: np.ndarray  # (1,) int: which factors hold: 0 the arrowhead, 1 the dense LU, 2 the low-rank arrowhead
    lowrank: LowRank


def new_factors(nf: int, n_int: int, lowrank: LowRank | None = None) -> Factors:
    """Work arrays for :func:`factor_free` (``lowrank``: those of :func:`lowrank_structure`)."""
    nb = nf - n_int
    return Factors(np.empty((nb, nb)), np.empty(nb, dtype=np.int64), np.empty((nf, nf)), np.empty(nf, dtype=np.int64),
                   np.zeros(1, dtype=np.int64), empty_lowrank() if lowrank is None else lowrank)


@njit(cache=True, inline="always")
def _x_tol(sq, sqd, h, x_rtol, x_atol):
    """Newton's increment tolerance: ``x_rtol (max|q| + h max|qd|) + x_atol``."""
    if sq.size == 0:
        return x_rtol + x_atol
    return x_rtol * (max_abs(sq) + h * max_abs(sqd)) + x_atol


@njit(cache=True, inline="always")
def max_abs(x):
    """``max |x|`` of a non-empty vector, without the temporary of ``np.max(np.abs(x))``
    (the compiled step allocates nothing); NaN if ``x`` holds a NaN, as ``np.max``."""
    m = 0.0
    for a in range(x.size):
        v = abs(x[a])
        if v > m:
            m = v
        elif v != v:
            return np.nan
    return m


@njit(cache=True, inline="always")
def _newton_coefficients(h, beta, gamma, alpha_m, alpha_f):
    """``(c_v, c_qdd)``: d qd / d q and d qdd / d q of the step (see integrate.newmark)."""
    return gamma / (beta * h), (1.0 - alpha_m) / ((1.0 - alpha_f) * beta * h * h)


@njit(cache=True, inline="always")
def _predictor(sq, sqd, sqdd, saux, h, beta, gamma, alpha_m, perm, x, q_base, v_base):
    """Fill ``x`` (free coordinates) with the predictor (keep the acceleration) and
    ``q_base``, ``v_base`` (all coordinates) with the known parts of ``q_{n+1}``,
    ``qd_{n+1}``; returns them."""
    c_q = h * h * (0.5 - beta)
    c_v = h * (1.0 - gamma)
    for k in range(sq.size):
        q_base[k] = sq[k] + h * sqd[k] + c_q * saux[k]
        v_base[k] = sqd[k] + c_v * saux[k]
    for a in range(perm.size):
        k = perm[a]
        aux_pred = (sqdd[k] - alpha_m * saux[k]) / (1.0 - alpha_m)
        x[a] = q_base[k] + h * h * beta * aux_pred
    return x, q_base, v_base


@njit(cache=True, **NO_REFCOUNT)
def _unpack(xf, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux):
    """The state at ``t + h`` from the free coordinates ``xf`` (locked ones keep ``q``,
    zero rate)."""
    c_a = 1.0 / (beta * h * h)
    for a in range(perm.size):
        k = perm[a]
        q[k] = xf[a]
        aux[k] = c_a * (xf[a] - q_base[k])
        qd[k] = v_base[k] + h * gamma * aux[k]
        qdd[k] = ((1.0 - alpha_m) * aux[k] + alpha_m * saux[k] - alpha_f * sqdd[k]) / (1.0 - alpha_f)


@njit(cache=True)
def point_outputs(lay, q, qd):
    """``(kinetic energy, gravity potential, angular momentum about the origin, tips, strain
    energy)`` of the state ``(q, qd)``: :func:`_point_outputs_into` with a new ``tips``."""
    tips = np.empty((lay.B.shape[0], 2))
    ke, pot, hm, strain = _point_outputs_into(lay, q, qd, tips, np.empty((4, q.size)))
    return ke, pot, hm, tips, strain


@njit(cache=True, inline="always")
def _point_outputs_into(lay, q, qd, tips, y):
    """``(kinetic energy, gravity potential, angular momentum about the origin, tips, strain
    energy)`` (the output row of every step), from the inertia invariants of
    :func:`_assemble_inv`: with ``R, V`` the root position and velocity of link ``i``,
    ``T`` its frame, ``w`` its rate, ``mc = sum m c``, ``mv = sum m c'``,
    ``Ic = sum m |c|^2`` and ``s = sum m (S c) . c' = sum m c x c'``,

    * ``sum m |v|^2 / 2 = (m |V|^2 + 2 V . T (w S mc + mv) + w^2 Ic + 2 w s + e'.M_E e') / 2``,
    * ``-sum m r . g = -(m R + T mc) . g``,
    * ``sum m r x v = m R x V + R x T (w S mc + mv) + (T mc) x V + w Ic + s``;

    plus the joint and tip rotary inertias, and ``q^T K q / 2`` from ``K``; the tip positions
    go to ``tips`` (n, 2), the rest is returned as ``(ke, pot, hm, strain)``. ``y`` (4, nq):
    work array for the products ``M_E e, G_E e, M_E e', K q`` (by diagonals where the layout
    has them, as in :func:`_band_products`)."""
    (B, L, pt_lo, pt_hi, x_p, y_p, m_p, pc, pcx, pcy, tc, tcy, fc, sl_lo, sl_hi,
     rc, rv, rJ, K_ptr, K_idx, K_val, C_val, joint, grav,
     mtot, MCx, MCy, E_ptr, E_idx, E_M, E_G, E_link, Cd, CSd, md, Id, _, _, _, _) = lay
    n, nq = B.shape
    nf = fc.shape[1]
    R0 = 0.0
    R1 = 0.0
    V0 = 0.0
    V1 = 0.0
    ke = 0.0
    pot = 0.0
    hm = 0.0
    strain = 0.0  # 0.5 q^T K q, on the pattern K shares with M_E, G_E (joint rows: none)
    D_off, D_val = lay.D_off, lay.D_val
    dia = D_off.size > 0
    if dia:
        for r in range(nq):
            y[0, r] = 0.0
            y[1, r] = 0.0
            y[2, r] = 0.0
            y[3, r] = 0.0
        for d in range(D_off.size):
            o = D_off[d]
            _diag_axpy(y[0], D_val[0, d], q, o)
            _diag_axpy(y[1], D_val[1, d], q, o)
            _diag_axpy(y[2], D_val[0, d], qd, o)
            _diag_axpy(y[3], D_val[2, d], q, o)
    for i in range(n):
        beta = 0.0
        w = 0.0
        for k in range(nf):
            f = fc[i, k]
            if f < 0:
                continue
            beta += B[i, f] * q[f]
            w += B[i, f] * qd[f]
        cb = np.cos(beta)
        sb = np.sin(beta)
        Ic = Id[i]
        s_scd = 0.0
        s_vv = 0.0
        mc0 = md[i, 0]
        mc1 = md[i, 1]
        mv0 = 0.0
        mv1 = 0.0
        for r in range(sl_lo[i], sl_hi[i]):
            yM = 0.0  # (M_E e)_r
            yG = 0.0  # (G_E e)_r
            yMd = 0.0  # (M_E e')_r
            kq = 0.0  # (K q)_r
            if dia:
                yM = y[0, r]
                yG = y[1, r]
                yMd = y[2, r]
                kq = y[3, r]
            else:
                for k in range(E_ptr[r], E_ptr[r + 1]):
                    c = E_idx[k]
                    qc = q[c]
                    yM += E_M[k] * qc
                    yG += E_G[k] * qc
                    yMd += E_M[k] * qd[c]
                    kq += K_val[k] * qc
            strain += q[r] * kq
            e = q[r]
            ed = qd[r]
            Ic += 2.0 * Cd[i, r] * e + e * yM
            s_scd += CSd[i, r] * ed + ed * yG
            s_vv += ed * yMd
            mc0 += MCx[i, r] * e
            mc1 += MCy[i, r] * e
            mv0 += MCx[i, r] * ed
            mv1 += MCy[i, r] * ed
        mt = mtot[i]
        # u = w S mc + mv in the link frame, then T u
        u0 = -w * mc1 + mv0
        u1 = w * mc0 + mv1
        tu0 = cb * u0 - sb * u1
        tu1 = sb * u0 + cb * u1
        tm0 = cb * mc0 - sb * mc1  # T mc
        tm1 = sb * mc0 + cb * mc1
        ke += 0.5 * (mt * (V0 * V0 + V1 * V1) + 2.0 * (V0 * tu0 + V1 * tu1) + w * w * Ic + 2.0 * w * s_scd + s_vv)
        pot -= (mt * R0 + tm0) * grav[0] + (mt * R1 + tm1) * grav[1]
        hm += mt * (R0 * V1 - R1 * V0) + (R0 * tu1 - R1 * tu0) + (tm0 * V1 - tm1 * V0) + w * Ic + s_scd
        c0 = L[i]
        c1 = tip_w(tc, tcy, i, q)
        d1 = tip_w(tc, tcy, i, qd)
        l0 = -c1 * w
        l1 = c0 * w + d1
        R0, R1 = R0 + cb * c0 - sb * c1, R1 + sb * c0 + cb * c1
        V0, V1 = V0 + cb * l0 - sb * l1, V1 + sb * l0 + cb * l1
        tips[i, 0] = R0
        tips[i, 1] = R1
    for r in range(rJ.size):
        om = 0.0
        for k in range(rc.shape[1]):
            if rc[r, k] < 0:
                continue
            om += rv[r, k] * qd[rc[r, k]]
        ke += 0.5 * rJ[r] * om * om
        hm += rJ[r] * om
    return ke, pot, hm, 0.5 * strain


@njit(cache=True)
def point_outputs_many(lay, Q, QD):
    """:func:`point_outputs` of each row of ``Q``, ``QD``: arrays ``(ke, pot, hm, tips, strain)``."""
    m = Q.shape[0]
    n = lay.B.shape[0]
    ke = np.empty(m)
    pot = np.empty(m)
    hm = np.empty(m)
    strain = np.empty(m)
    tips = np.empty((m, n, 2))
    y = np.empty((4, Q.shape[1]))
    for r in range(m):
        ke[r], pot[r], hm[r], strain[r] = _point_outputs_into(lay, Q[r], QD[r], tips[r], y)
    return ke, pot, hm, tips, strain


@njit(cache=True)
def output_rows(lay, Q, QD, t, work, damped, phase, lost, has_gravity, kappa_EI, rigid, out):
    """The output rows (``results.column_names``) of the states ``Q[k], QD[k]`` at ``t[k]``
    with the joint-torque work and damping dissipation ``work[k]``, ``damped[k]``, written
    into ``out`` (m, columns), with the energy balance column holding the *total* energy
    (the caller subtracts its initial value): the numbers of ``simulate._Recorder.rows_of``
    on the numpy path (``kappa_EI``: the root-moment rows of the chain, ``rigid``: links
    without elastic DOFs; the tip deflections from the layout's tip columns, as
    :func:`tip_w`), in one pass instead of some twenty array operations per batch."""
    m, nq = Q.shape
    n = lay.B.shape[0]
    tc, tcy, joint = lay.tc, lay.tcy, lay.joint
    tips = np.empty((n, 2))
    y = np.empty((4, nq))
    to_deg = 180.0 / np.pi
    for r in range(m):
        q = Q[r]
        qd = QD[r]
        ke, pot, hm, strain = _point_outputs_into(lay, q, qd, tips, y)
        if not has_gravity:
            pot = 0.0
        row = out[r]
        row[0] = t[r]
        row[1] = phase
        spring = 0.0
        for i in range(n):
            d = joint[1, i] - q[i]
            spring += d * d * (0.5 * joint[0, i])
            mom = 0.0
            for c in range(nq):
                mom += kappa_EI[i, c] * q[c]
            row[2 + i] = q[i] * to_deg
            row[2 + n + i] = qd[i] * to_deg
            row[2 + 2 * n + i] = tip_w(tc, tcy, i, q)
            row[2 + 3 * n + i] = tip_w(tc, tcy, i, qd)
            row[2 + 4 * n + i] = tips[i, 0]
            row[2 + 5 * n + i] = tips[i, 1]
            row[2 + 6 * n + i] = np.nan if rigid[i] else mom
        c0 = 2 + 7 * n
        row[c0] = ke
        row[c0 + 1] = strain
        row[c0 + 2] = spring
        row[c0 + 3] = work[r]
        row[c0 + 4] = lost
        row[c0 + 5] = pot
        row[c0 + 6] = damped[r]
        row[c0 + 7] = ke + strain + spring + pot - work[r] + damped[r] + lost
        row[c0 + 8] = hm


# ----------------------------------------------------------------- layout (python)
def _pad(rows: list[list], fill, dtype) -> np.ndarray:
    width = max([len(r) for r in rows] + [1])
    out = np.full((len(rows), width), fill, dtype=dtype)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def build_layout(chain) -> tuple:
    """The constant arrays of ``chain`` that the kernels read (see the list at the top)."""
    n, nq = chain.n_links, chain.n_q
    B = np.ascontiguousarray(chain.B, dtype=float)
    L = np.array([fe.length for fe in chain.fe], dtype=float)
    pt_lo = np.array([rg.start for rg in chain._ranges], dtype=np.int64)
    pt_hi = np.array([rg.stop for rg in chain._ranges], dtype=np.int64)
    pc, pcx, pcy = _point_columns(chain)
    tcols, tcy = [], []
    for i, fe in enumerate(chain.fe):
        nz = np.flatnonzero(fe.Nw_tip) if fe.n_dof else np.zeros(0, int)
        tcols.append(list(nz + chain.slices[i].start))
        tcy.append(list(fe.Nw_tip[nz]))
    # frame columns: where B_i or the root Jacobian of link i can be nonzero
    fcols = []
    root = np.zeros(nq, dtype=bool)
    for i in range(n):
        fcols.append(list(np.flatnonzero(root | (B[i] != 0))))
        root = root | (B[i] != 0)
        root[tcols[i]] = True
        root[i] = True
    rc, rv = [], []
    for row in chain.rot_rows:
        nz = np.flatnonzero(row)
        rc.append(list(nz))
        rv.append(list(row[nz]))
    mtot, MCx, MCy, EM, EG, E_link, Cd, CSd, md, Id = _own_blocks(chain)
    # one CSR pattern for K, C, M_E and G_E (the union; each is zero where it has no entry):
    # one pass over it gives all their products (the assembly, the output rows)
    pat = (chain.K != 0) | (chain.C_damp != 0) | (EM != 0) | (EG != 0)
    if pat[:n].any() or pat[:, :n].any():
        raise AssertionError("internal: K, C or the link inertia couple a joint angle")
    ptr = np.concatenate([[0], np.cumsum(pat.sum(axis=1))]).astype(np.int64)
    rows, idx = np.nonzero(pat)  # row by row, columns ascending
    idx = idx.astype(np.int64)

    def values(X):
        return np.ascontiguousarray(X[rows, idx], dtype=float)

    joint = np.zeros((6, n))
    joint[0] = chain.k_s
    joint[1] = chain.theta0
    joint[2] = chain.tau
    joint[3] = chain.is_friction
    joint[4] = chain.omega_reg
    joint[5, 0] = 1.0 if chain.has_damping else 0.0
    return Layout(B, L, pt_lo, pt_hi,
            np.concatenate([fe.x_p for fe in chain.fe]), np.concatenate([fe.y_p for fe in chain.fe]),
            np.ascontiguousarray(chain.m_p),
            pc, pcx, pcy,
            _pad(tcols, -1, np.int64), _pad(tcy, 0.0, float), _pad(fcols, -1, np.int64),
            np.array([sl.start for sl in chain.slices], dtype=np.int64),
            np.array([sl.stop for sl in chain.slices], dtype=np.int64),
            _pad(rc, -1, np.int64), _pad(rv, 0.0, float), np.ascontiguousarray(chain.rot_J, dtype=float),
            ptr, idx, values(chain.K), values(chain.C_damp), joint, np.ascontiguousarray(chain.gravity, dtype=float),
            mtot, MCx, MCy, ptr, idx, values(EM), values(EG), E_link, Cd, CSd, md, Id,
            *_matrix_pattern(chain, fcols, rc, pat), *_diagonals(pat, (EM, EG, chain.K, chain.C_damp)))


def _diagonals(pat: np.ndarray, mats: tuple) -> tuple:
    """``(D_off, D_val)``: the diagonals ``c - r`` the pattern ``pat`` occupies and the values
    of ``mats`` on them (layout 38-39); empty below ``DIA_MIN_ROWS`` coordinates, where the
    loops are too short for their vectorization to pay and the CSR rows are used."""
    nq = pat.shape[0]
    r, c = np.nonzero(pat)
    off = np.unique(c - r).astype(np.int64)
    if nq < DIA_MIN_ROWS:
        off = off[:0]
    val = np.zeros((len(mats), off.size, nq))
    rows = np.arange(nq)
    for d, o in enumerate(off):
        ok = (rows + o >= 0) & (rows + o < nq)
        for s_, X in enumerate(mats):
            val[s_, d, rows[ok]] = X[rows[ok], rows[ok] + o]
    return off, val


def _point_columns(chain) -> tuple:
    """Layout 7-9: the own columns of each mass point (global, -1 padded at the end of a
    row) and its ``C_p`` rows on them, for all points of all links."""
    cols, cx, cy = [], [], []
    for i, fe in enumerate(chain.fe):
        P = fe.m_p.size
        if not fe.n_dof:
            cols.append(np.full((P, 0), -1, dtype=np.int64))
            cx.append(np.zeros((P, 0)))
            cy.append(np.zeros((P, 0)))
            continue
        Cl = chain._Cloc[i]
        nz = (Cl[:, 0] != 0) | (Cl[:, 1] != 0)
        count = nz.sum(axis=1)
        order = np.argsort(~nz, axis=1, kind="stable")[:, :max(int(count.max(initial=0)), 0)]  # nonzeros first
        used = np.arange(order.shape[1])[None, :] < count[:, None]
        cols.append(np.where(used, order + chain.slices[i].start, -1).astype(np.int64))
        cx.append(np.where(used, np.take_along_axis(Cl[:, 0], order, axis=1), 0.0))
        cy.append(np.where(used, np.take_along_axis(Cl[:, 1], order, axis=1), 0.0))
    width = max([c.shape[1] for c in cols] + [1])

    def padded(blocks, fill, dtype):
        return np.concatenate([np.pad(b, ((0, 0), (0, width - b.shape[1])), constant_values=fill).astype(dtype)
                               for b in blocks])

    return padded(cols, -1, np.int64), padded(cx, 0.0, float), padded(cy, 0.0, float)


def _matrix_pattern(chain, fcols: list[list], rc: list[list], own: np.ndarray) -> tuple:
    """``(Z_ptr, Z_idx)``: CSR of the entries of the Newton matrix the assembly can add to.
    Every term couples coordinates that move one link: its frame columns (``fcols``) and
    its own DOFs; among its own DOFs only within the pattern ``own`` of ``M_E, G_E, K, C``
    (the element band). So the pattern is the union over links of the frame columns times
    both sets (both ways) and ``own``, with the rotary-inertia groups ``rc`` and the
    diagonal (joint springs and torques). ``tests/test_compiled_loop.py`` checks that
    nothing is written outside it."""
    nq = chain.n_q
    mask = np.eye(nq, dtype=bool) | own
    for i, sl in enumerate(chain.slices):
        f = np.array(fcols[i], dtype=np.int64)
        cols = np.array(sorted(set(fcols[i]) | set(range(sl.start, sl.stop))), dtype=np.int64)
        mask[np.ix_(f, cols)] = True
        mask[np.ix_(cols, f)] = True
    for cols in rc:
        cols = np.array(cols, dtype=np.int64)
        mask[np.ix_(cols, cols)] = True
    Z_ptr = np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int64)
    Z_idx = np.flatnonzero(mask.ravel()) % nq
    return Z_ptr, Z_idx.astype(np.int64)


def _own_blocks(chain) -> tuple:
    """Per link the constants ``sum m`` (mtot), ``sum m C`` (MCx, MCy rows over all of q),
    ``sum m C^T C``, ``sum m C^T S C`` (dense (nq, nq), block diagonal over the links; the
    layout keeps them as CSR), the link of each coordinate (-1 for the joint angles) and
    the invariants of :func:`_assemble_inv`."""
    n, nq = chain.n_links, chain.n_q
    mtot = np.array([float(np.sum(fe.m_p)) for fe in chain.fe])
    MCx = np.zeros((n, nq))
    MCy = np.zeros((n, nq))
    EM = np.zeros((nq, nq))
    EG = np.zeros((nq, nq))
    link = np.full(nq, -1, dtype=np.int64)
    for i, (fe, sl) in enumerate(zip(chain.fe, chain.slices)):
        if not fe.n_dof:
            continue
        C = chain._Cloc[i]
        m = fe.m_p
        Cx, Cy = C[:, 0, :], C[:, 1, :]
        MCx[i, sl] = m @ Cx
        MCy[i, sl] = m @ Cy
        EM[sl, sl] = (Cx.T * m) @ Cx + (Cy.T * m) @ Cy
        EG[sl, sl] = (Cy.T * m) @ Cx - (Cx.T * m) @ Cy
        link[sl] = i
    Cd = np.zeros((n, nq))
    CSd = np.zeros((n, nq))
    md = np.zeros((n, 2))
    Id = np.zeros(n)
    for i, (fe, sl) in enumerate(zip(chain.fe, chain.slices)):
        m = fe.m_p
        d = np.stack([fe.x_p, fe.y_p], axis=1)
        md[i] = m @ d
        Id[i] = float(m @ np.sum(d * d, axis=1))
        if fe.n_dof:
            C = chain._Cloc[i]
            Cd[i, sl] = np.einsum("p,pak,pa->k", m, C, d)
            Sd = np.stack([-d[:, 1], d[:, 0]], axis=1)
            CSd[i, sl] = np.einsum("p,pak,pa->k", m, C, Sd)
    return mtot, MCx, MCy, EM, EG, link, Cd, CSd, md, Id


def arrow_order(chain, lay, free: np.ndarray) -> tuple:
    """``(perm, (blk_lo, blk_hi, blk_hb, blk_nb, n_int))``: the free coordinates in
    arrowhead order and the structure of the interior blocks.

    Each link's interior DOFs come first (one banded block per link, half-bandwidth
    ``blk_hb``), then the border: the free joint angles and the tip DOFs that later links
    hang on, *link by link* (``theta_1``, tip of link 1, ``theta_2``, tip of link 2, ...).
    A point of link ``i`` moves with the frame columns of link ``i`` (joint angles
    ``1..i``, tips of links ``1..i-1``) and its own DOFs, so link ``i``'s interior block
    couples only with the border up to and including link ``i``'s entries: the first
    ``blk_nb`` border coordinates. Eliminating it costs ``O(n_int_i (hb + blk_nb)^2)``
    instead of ``O(n_int_i n_border^2)``, which is what keeps long chains cheap."""
    is_free = np.zeros(chain.n_q, dtype=bool)
    is_free[free] = True
    border = _border_mask(lay)
    # structural pattern of the Newton matrix within a link: elements and stiffness
    pc = lay.pc
    pat = (chain.K != 0) | (chain.C_damp != 0)
    a = np.repeat(pc, pc.shape[1], axis=1).ravel()  # every (column, column) pair of a point
    b = np.tile(pc, (1, pc.shape[1])).ravel()
    ok = (a >= 0) & (b >= 0)
    pat[a[ok], b[ok]] = True
    perm, lo, hi, hb, owner = [], [], [], [], []
    for i, sl in enumerate(chain.slices):
        inner = [k for k in range(sl.start, sl.stop) if is_free[k] and not border[k]]
        if not inner:
            continue
        lo.append(len(perm))
        perm += inner
        hi.append(len(perm))
        owner.append(i)
        sub = pat[np.ix_(inner, inner)]
        r, c = np.nonzero(sub)
        hb.append(int(np.max(np.abs(r - c))) if r.size else 0)
    n_int = len(perm)
    border_end = []  # border size after link i's entries
    n_border = 0
    for i, sl in enumerate(chain.slices):
        own = [i] + list(range(sl.start, sl.stop))
        add = [k for k in own if is_free[k] and border[k]]
        perm += add
        n_border += len(add)
        border_end.append(n_border)
    nb = [border_end[i] for i in owner]
    arrow = Arrow(np.array(lo, dtype=np.int64), np.array(hi, dtype=np.int64), np.array(hb, dtype=np.int64),
                  np.array(nb, dtype=np.int64), n_int)
    return np.array(perm, dtype=np.int64), arrow


# the low-rank arrowhead (gather_lowrank) from a border of this many coordinates on.
# Measured (simulate, 0.3 s, medians of 9, the two forms alternating),
# us per step dense-coupled against low-rank: 2 links (border 4) 36.8 against 37.9,
# 4 links (border 10) 76.2 against 71.1
LOWRANK_MIN_BORDER = 8


def _frame_border(lay) -> np.ndarray:
    """The joint angles and every link's frame columns (the dense arrowhead's border)."""
    n, nq = lay.B.shape
    fc = lay.fc
    border = np.zeros(nq, dtype=bool)
    border[fc[fc >= 0]] = True
    border[:n] = True
    return border


def use_lowrank(lay) -> bool:
    """Whether the compiled step factors the Newton matrix as the low-rank arrowhead
    (:func:`gather_lowrank`): from ``LOWRANK_MIN_BORDER`` border coordinates on, where
    the dense couplings of the interior blocks with their border prefixes (``O(n_int
    n_border)`` entries to assemble, gather and eliminate, and a Schur product over each
    block's rows) cost more than their rank-3 form."""
    return int(_frame_border(lay).sum()) >= LOWRANK_MIN_BORDER


def _border_mask(lay) -> np.ndarray:
    """The border of :func:`arrow_order`: the frame border, and with :func:`use_lowrank`
    also the own DOFs of a rotary-inertia group (the last link's tip rotation), whose
    coupling with the frame columns is not of the rank-3 form (``kernels._own_border``)."""
    border = _frame_border(lay)
    if use_lowrank(lay):
        rc = lay.rc
        border[rc[rc >= 0]] = True
    return border


def lowrank_structure(lay, perm: np.ndarray, arrow: tuple) -> tuple:
    """The arrays of :func:`gather_lowrank` for the free coordinates ``perm`` in arrowhead
    order (:func:`empty_lowrank` unless :func:`use_lowrank`): per interior block its link,
    ``bslot[b, a]`` the frame slot (index in layout 12) of border coordinate ``a`` of its
    prefix (-1: not a frame column of the link), ``tpos[b, j]`` the prefix positions of the
    link's own DOFs in the border (-1 padded), and the factor arrays."""
    if not use_lowrank(lay):
        return empty_lowrank()
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    fc, E_link = lay.fc, lay.E_link
    nblk = blk_lo.size
    nbm = int(blk_nb.max(initial=0))
    link = E_link[perm[blk_lo]].astype(np.int64) if nblk else np.zeros(0, dtype=np.int64)
    bslot = np.full((nblk, max(nbm, 1)), -1, dtype=np.int64)
    tp: list[list[int]] = []
    for b in range(nblk):
        i = link[b]
        slot = {int(f): a for a, f in enumerate(fc[i]) if f >= 0}
        pref = perm[n_int:n_int + blk_nb[b]]
        bslot[b, :pref.size] = [slot.get(int(f), -1) for f in pref]
        tp.append([a for a, f in enumerate(pref) if E_link[f] == i])
    nt = max([len(t) for t in tp] + [1])
    tpos = _pad(tp, -1, np.int64) if nblk else np.zeros((0, nt), dtype=np.int64)
    if tpos.shape[1] < nt:
        tpos = np.pad(tpos, ((0, 0), (0, nt - tpos.shape[1])), constant_values=-1)
    nr = 3 + nt
    return LowRank(np.ascontiguousarray(link), bslot, np.ascontiguousarray(tpos), np.zeros((max(n_int, 1), nr)),
                   np.zeros((max(n_int, 1), nr)), np.zeros((nblk, nr, max(nbm, 1))),
                   np.zeros((nblk, max(nbm, 1), nr)), np.zeros((max(nbm, 1), nr)), np.zeros((nr, nr)), np.zeros(nr),
                   np.zeros((nblk, max(nbm, 1), 3)))


def arrow_leftover(lay, perm: np.ndarray, arrow: tuple) -> np.ndarray:
    """``(m, 2)`` the entries ``(row, column)`` of the Newton matrix's pattern (layout 36-37)
    that :func:`gather_arrow` does not read for the free coordinates ``perm`` (those of
    locked coordinates; none when every coordinate is free): what it must zero besides, with
    ``clear``, for ``A`` to be all zero after it."""
    blk_lo, blk_hi, blk_hb, blk_nb, n_int = arrow
    Z_ptr, Z_idx = lay.Z_ptr, lay.Z_idx
    nq = lay.B.shape[1]
    read = np.zeros((nq, nq), dtype=bool)
    nf = perm.size
    for lo, hi, hb, nb in zip(blk_lo, blk_hi, blk_hb, blk_nb):
        for k in range(lo, hi):
            read[perm[k], perm[max(lo, k - hb):min(hi, k + hb + 1)]] = True
            read[perm[k], perm[n_int:n_int + nb]] = True
        read[np.ix_(perm[n_int:n_int + nb], perm[lo:hi])] = True
    read[np.ix_(perm[n_int:nf], perm[n_int:nf])] = True
    if use_lowrank(lay):
        # the interior DOFs' couplings with their link's frame columns are never written
        # (their rank-3 factors are), so they need no clearing either
        fc, E_link = lay.fc, lay.E_link
        interior = ~_border_mask(lay)
        for i in range(fc.shape[0]):
            own = np.flatnonzero(interior & (E_link == i))
            f = fc[i][fc[i] >= 0]
            read[np.ix_(own, f)] = True
            read[np.ix_(f, own)] = True
    rows = np.repeat(np.arange(nq), np.diff(Z_ptr))
    left = ~read[rows, Z_idx]
    return np.ascontiguousarray(np.stack([rows[left], Z_idx[left]], axis=1), dtype=np.int64)


def cache_is_warm() -> bool:
    """Whether numba's cache holds compiled kernels of this module, in the directory numba
    itself uses for them (``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` beside the
    module if writable, else the user-wide cache: numba's cache locator, as the dispatchers'
    own ``FunctionCache`` finds it); False means the next call compiles them (about a
    minute, once per installation)."""
    import glob
    import os

    from numba.core.caching import FunctionCache

    path = FunctionCache(assemble.py_func).cache_path
    return bool(glob.glob(os.path.join(glob.escape(path), __name__.rsplit(".", 1)[-1] + ".*.nbi")))
