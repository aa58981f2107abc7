"""Dense LU with partial pivoting, in place and allocation-free (:func:`lu_factor`,
:func:`lu_solve`): the arrowhead's border (its Schur complement) and the dense fallback of
the free Newton system.

The elimination updates each row below the pivot as a slice (``S[r, k + 1:]``), a loop
without index arithmetic that LLVM vectorizes: about twice as fast as indexing ``S[r, c]``;
LAPACK's ``getrf`` (through numba's private entry point) would save under 2 % of a 32-link
chain's step, not worth a private API (docs/performance.md, "Measurements behind the code").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .numba_internals import NO_REFCOUNT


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
        row_k = S[k, k + 1:]
        m = n - k - 1
        for r in range(k + 1, n):
            lr = S[r, k] * inv
            S[r, k] = lr
            if lr != 0.0:
                row_r = S[r, k + 1:]
                for c in range(m):
                    row_r[c] -= lr * row_k[c]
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
