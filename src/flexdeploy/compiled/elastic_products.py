"""The elastic and mass-coupling products ``M_E x, G_E x, K x, C x`` by diagonals (DIA
storage, ``Layout.D_off``, ``Layout.D_val``): a loop over one diagonal at a time, which LLVM
vectorizes, summing each row's terms in ascending column order as the CSR rows do (the
same numbers to the last bit for finite states).
"""

from __future__ import annotations

from numba import njit

from .numba_internals import NO_REFCOUNT


@njit(cache=True, inline="always")
def _diag_axpy(y, v, x, o):
    """``y[r] += v[r] x[r + o]`` for the rows ``r`` of diagonal ``o`` (``0 <= r, r + o <
    n``): written on slices, so that the loop has no index arithmetic that may be negative
    (which numba wraps around, and which keeps LLVM from vectorizing it)."""
    n = y.size
    r0 = max(0, -o)
    r1 = max(r0, min(n, n - o))  # (an empty range, not an early return: that keeps
    # reference counts on the arrays of a numba-inlined helper, in every call)
    yv = y[r0:r1]
    vv = v[r0:r1]
    xv = x[r0 + o:r1 + o]
    for j in range(r1 - r0):
        yv[j] += vv[j] * xv[j]


@njit(cache=True, **NO_REFCOUNT)
def _band_products(D_off, D_val, q, qd, qdd, yM, yG, yMd, yGd, yMdd, yGdd, yK, yC, tangent, damped):
    """``M_E q, G_E q, G_E q', M_E q'', K q`` (and with ``tangent`` ``M_E q', G_E q''``, with
    ``damped`` ``C q'``) from the diagonal storage (``Layout.D_off``, ``D_val``), each a loop over one
    diagonal at a time that LLVM vectorizes, faster than row by row on the CSR (whose
    accumulators chain one addition per entry; docs/performance.md, "Measurements behind
    the code"). Each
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
