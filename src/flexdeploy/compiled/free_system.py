"""The Newton system of the free coordinates (those not locked), in arrowhead order:
:class:`Factors` holds its factorization
(:func:`factor_arrow`: arrowhead or low-rank; :func:`factor_dense`: the dense LU with
partial pivoting that a small arrowhead pivot falls back to) and :func:`apply_free_inplace`
solves with it. A factorization returns what the factors then hold (``ARROW``, ``DENSE`` or
``NO_FACTORS``), which the solve is given.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .arrowhead import arrow_apply_inplace, arrow_factor
from .dense_lu import lu_factor, lu_solve
from .lowrank import lowrank_apply_inplace, lowrank_factor
from .numba_internals import NO_REFCOUNT

#: what a factorization leaves in :class:`Factors`: the arrowhead's factors (in the low-rank
#: form where the low-rank arrays are given), the fallback's dense LU, or none (singular)
ARROW, DENSE, NO_FACTORS = 0, 1, -1


class Factors(NamedTuple):
    """The factors of the free Newton matrix (:func:`factor_free`, :func:`factor_arrow`,
    :func:`factor_dense`), for ``nf`` free coordinates of which ``n_int`` interior."""

    S: np.ndarray  # (nb, nb) the border's Schur complement, LU-factored (nb = nf - n_int)
    piv: np.ndarray  # (nb,) int: its pivots
    Sd: np.ndarray  # (nf, nf) the dense LU of the fallback
    pivd: np.ndarray  # (nf,) int: its pivots


def new_factors(nf: int, n_int: int) -> Factors:
    """Work arrays for :func:`factor_free`."""
    nb = nf - n_int
    return Factors(S=np.empty((nb, nb)), piv=np.empty(nb, dtype=np.int64), Sd=np.empty((nf, nf)),
                   pivd=np.empty(nf, dtype=np.int64))


@njit(cache=True, **NO_REFCOUNT)
def factor_free(Af, A, perm, arrow, fac, lr):
    """Factor the free Newton matrix ``Af`` (gathered from ``A``) in place: by the
    arrowhead elimination, or when that meets a small pivot, by a dense LU with partial
    pivoting of ``Af`` gathered again. ``fac`` (:class:`Factors`) receives the factors;
    ``lr``: the low-rank arrays (:class:`.lowrank.LowRank`) or None for the dense-coupled
    arrowhead. Returns what ``fac`` holds: ``ARROW``, ``DENSE``, or ``NO_FACTORS`` if the
    matrix is singular.

    ``lr`` is an argument, never a record field, wherever the code branches on it: numba
    compiles a None argument's branch away (``if lr is not None``), so a chain without the
    low-rank form compiles none of its kernels."""
    st = factor_arrow(Af, arrow, fac, lr)
    if st == 1:
        return DENSE if factor_dense(A, perm, fac) else NO_FACTORS
    return ARROW if st == 0 else NO_FACTORS


@njit(cache=True, inline="always")
def factor_arrow(Af, arrow, fac, lr):
    """The arrowhead part of :func:`factor_free`: :func:`arrow_factor`'s status (0 done,
    1 a small pivot: the dense fallback :func:`factor_dense` is needed, 2 singular)."""
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
    S, piv = fac.S, fac.piv
    if lr is not None:
        return lowrank_factor(Af, S, piv, arrow, lr)
    return arrow_factor(Af, S, piv, blk_lo, blk_hi, blk_hb, blk_nb, n_int)


@njit(cache=True, inline="always")
def factor_dense(A, perm, fac):
    """The fallback of :func:`factor_free`: ``A[perm, perm]`` by a dense LU with partial
    pivoting into ``fac``; False if singular."""
    Sd, pivd = fac.Sd, fac.pivd
    nf = perm.size
    for a in range(nf):
        for b in range(nf):
            Sd[a, b] = A[perm[a], perm[b]]
    return lu_factor(Sd, pivd)


@njit(cache=True)
def apply_free(Af, arrow, fac, rhs, lr, kind):
    """``Af^-1 rhs`` from the factors of :func:`factor_free` (``kind``: what it returned; a
    new array)."""
    x = rhs.copy()
    apply_free_inplace(Af, arrow, fac, x, lr, kind)
    return x


@njit(cache=True, inline="always")
def apply_free_inplace(Af, arrow, fac, x, lr, kind):
    """Overwrite ``x`` with ``Af^-1 x`` (:func:`apply_free`)."""
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
    S, piv, Sd, pivd = fac.S, fac.piv, fac.Sd, fac.pivd
    if kind == DENSE:
        lu_solve(Sd, pivd, x)
    elif lr is not None:
        lowrank_apply_inplace(Af, S, piv, x, arrow, lr)
    else:
        arrow_apply_inplace(Af, S, piv, x, blk_lo, blk_hi, blk_hb, blk_nb, n_int)
