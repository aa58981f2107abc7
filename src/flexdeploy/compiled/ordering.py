"""The free coordinates of a chain in arrowhead order (:func:`arrow_order`, its structure an
:class:`.layout.Arrow`), and what the low-rank form (:func:`use_lowrank`,
:func:`lowrank_structure`) and the gathers (:func:`arrow_leftover`) need of that order.
Built in Python once per set of free coordinates; nothing here is compiled.
"""

from __future__ import annotations

import numpy as np

from .layout import Arrow, pad_rows
from .lowrank import LowRank


def arrow_order(chain, lay, free: np.ndarray, pc: np.ndarray) -> tuple:
    """``(perm, arrow)``: the free coordinates in arrowhead order and the structure of the
    interior blocks (:class:`Arrow`; ``pc``: :func:`own_columns` of ``chain``).

    Each link's interior DOFs come first (one banded block per link, half-bandwidth
    ``blk_hb``), then the border: a free base's ``x, y, phi``, then the free joint angles and
    the tip DOFs that later links hang on, *link by link* (``theta_1``, tip of link 1,
    ``theta_2``, tip of link 2, ...).
    A point of link ``i`` moves with the frame columns of link ``i`` (joint angles
    ``1..i``, tips of links ``1..i-1``) and its own DOFs, so link ``i``'s interior block
    couples only with the border up to and including link ``i``'s entries: the first
    ``blk_nb`` border coordinates. Eliminating it costs ``O(n_int_i (hb + blk_nb)^2)``
    instead of ``O(n_int_i n_border^2)``, which is what keeps long chains cheap."""
    is_free = np.zeros(chain.n_q, dtype=bool)
    is_free[free] = True
    border = _border_mask(lay)
    # structural pattern of the Newton matrix within a link: elements and stiffness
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
    if chain.base is not None:  # the free base's coordinates move every link: first in the border
        perm += [int(k) for k in chain.base_cols]
        n_border += 3
    for i, sl in enumerate(chain.slices):
        own = [i] + list(range(sl.start, sl.stop))
        add = [k for k in own if is_free[k] and border[k]]
        perm += add
        n_border += len(add)
        border_end.append(n_border)
    nb = [border_end[i] for i in owner]
    arrow = Arrow(blk_lo=np.array(lo, dtype=np.int64), blk_hi=np.array(hi, dtype=np.int64),
                  blk_hb=np.array(hb, dtype=np.int64), blk_nb=np.array(nb, dtype=np.int64), n_int=n_int)
    return np.array(perm, dtype=np.int64), arrow


# the low-rank arrowhead (gather_lowrank) from a border of this many coordinates on: where
# it began to pay (docs/performance.md, "Measurements behind the code")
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
    coupling with the frame columns is not of the rank-3 form (``_own_border``)."""
    border = _frame_border(lay)
    if use_lowrank(lay):
        rc = lay.rc
        border[rc[rc >= 0]] = True
    return border


def lowrank_structure(lay, perm: np.ndarray, arrow: Arrow) -> LowRank | None:
    """The arrays of :func:`gather_lowrank` for the free coordinates ``perm`` in arrowhead
    order (None unless :func:`use_lowrank` and there are interior blocks: the dense-coupled
    arrowhead, whose kernels are then compiled without the low-rank code): per interior
    block its link,
    ``bslot[b, a]`` the frame slot (index in ``Layout.fc``) of border coordinate ``a`` of its
    prefix (-1: not a frame column of the link), ``tpos[b, j]`` the prefix positions of the
    link's own DOFs in the border (-1 padded), and the factor arrays."""
    blk_lo, blk_nb, n_int = arrow.blk_lo, arrow.blk_nb, arrow.n_int
    nblk = blk_lo.size
    if not use_lowrank(lay) or nblk == 0:
        return None
    fc, E_link = lay.fc, lay.E_link
    nbm = int(blk_nb.max(initial=0))
    link = E_link[perm[blk_lo]].astype(np.int64)
    bslot = np.full((nblk, max(nbm, 1)), -1, dtype=np.int64)
    tp: list[list[int]] = []
    for b in range(nblk):
        i = link[b]
        slot = {int(f): a for a, f in enumerate(fc[i]) if f >= 0}
        pref = perm[n_int:n_int + blk_nb[b]]
        bslot[b, :pref.size] = [slot.get(int(f), -1) for f in pref]
        tp.append([a for a, f in enumerate(pref) if E_link[f] == i])
    nt = max([len(t) for t in tp] + [1])
    tpos = pad_rows(tp, -1, np.int64)
    if tpos.shape[1] < nt:
        tpos = np.pad(tpos, ((0, 0), (0, nt - tpos.shape[1])), constant_values=-1)
    nr = 3 + nt
    ni, nbw = max(n_int, 1), max(nbm, 1)
    return LowRank(link=np.ascontiguousarray(link), bslot=bslot, tpos=np.ascontiguousarray(tpos),
                   Xr=np.zeros((ni, nr)), Xl=np.zeros((ni, nr)), YrT=np.zeros((nblk, nr, nbw)),
                   Yl=np.zeros((nblk, nbw, nr)), T=np.zeros((nbw, nr)), core=np.zeros((nr, nr)), u=np.zeros(nr),
                   Ul=np.zeros((nblk, nbw, 3)))


def arrow_leftover(lay, perm: np.ndarray, arrow: tuple) -> np.ndarray:
    """``(m, 2)`` the entries ``(row, column)`` of the Newton matrix's pattern (``Layout.Z_ptr``, ``Z_idx``)
    that :func:`gather_arrow` does not read for the free coordinates ``perm`` (those of
    locked coordinates; none when every coordinate is free): what it must zero besides, with
    ``clear``, for ``A`` to be all zero after it."""
    blk_lo, blk_hi, blk_hb, blk_nb = arrow.blk_lo, arrow.blk_hi, arrow.blk_hb, arrow.blk_nb
    n_int = arrow.n_int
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
