"""The arrowhead solve of the free coordinates (:class:`.layout.Arrow`): each link's
interior DOFs couple only with their own link (within the element band) and with the
*border* (free joint angles, tip DOFs of links ``1..n-1``), ordered link by link so that
each block meets a prefix of the border. :func:`arrow_factor` eliminates each banded
interior block without pivoting (the blocks are dominated by the symmetric positive definite
``c_qdd M + K``; a pivot small against its row makes it give up, and the caller falls back
to a dense LU) and factors the border's Schur complement: ``O(n_dof b^2)`` instead of
``O(n_dof^3)``. :func:`gather_arrow` copies the free system out of the full matrix.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .dense_lu import lu_factor, lu_solve
from .numba_internals import NO_REFCOUNT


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
    partial pivoting (``piv``, :func:`.dense_lu.lu_factor`). Returns 0 on success, 1 if a pivot of the banded part is
    zero, non-finite or small against its row (no pivoting is done there), 2 if the
    Schur complement is singular."""
    nf = W.shape[0]
    for b in range(blk_lo.size):
        lo = blk_lo[b]
        hi = blk_hi[b]
        hb = blk_hb[b]
        bend = n_int + blk_nb[b]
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
                    for c in range(n_int, bend):
                        W[r, c] -= lr * W[k, c]
    nb = nf - n_int
    for r in range(nb):
        for c in range(nb):
            S[r, c] = W[n_int + r, n_int + c]
    return 0 if lu_factor(S, piv) else 2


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
        lu_solve(S, piv, x[n_int:])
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
    assembly writes (``Layout.Z_ptr``, ``Z_idx``), so with those of :func:`arrow_leftover` zeroed as well
    ``A`` is all zero after it, and the next assembly can skip its reset: the
    reset costs a pass over ``A``'s pattern, clearing what is read anyway next to nothing."""
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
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
