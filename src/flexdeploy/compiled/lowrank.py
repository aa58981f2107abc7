"""The low-rank arrowhead: from ``ordering.LOWRANK_MIN_BORDER`` border coordinates on, the
couplings of a link's interior DOFs with its frame columns are kept as rank-3 factors (a
link meets its frame only through the frame's three motions: ``MCx, MCy`` and ``v_own`` or
``w_own``), and the link's frame-frame block is rank 3 on the same factors. Nothing of size
interior x border is assembled, gathered or eliminated; each block's Schur update is rank 3
plus its own border DOFs instead of a product over its rows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .arrowhead import _band_pivot_inverse, _gather_border, _take
from .dense_lu import lu_factor, lu_solve
from .numba_internals import NO_REFCOUNT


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


@njit(cache=True, **NO_REFCOUNT)
def gather_lowrank(A, perm, arrow, Af, lr, lay, sc, clear):
    """(Not inlined, as ``lowrank_apply_inplace``: compiled once rather than into each
    caller.) The free Newton matrix in the *low-rank arrowhead* form (assembled with the
    assembly's ``lowrank``, see :func:`.assembly.assemble`): each interior block ``b`` (of link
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
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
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
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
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
    return 0 if lu_factor(S, piv) else 2


@njit(cache=True, **NO_REFCOUNT)
def lowrank_apply_inplace(W, S, piv, x, arrow, lr):
    """Overwrite ``x`` with ``W^-1 x`` from the factors of :func:`lowrank_factor`."""
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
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
        lu_solve(S, piv, x[n_int:])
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
