"""The data of a chain for the compiled kernels, built once per chain in Python:

* :class:`Layout` (:func:`build_layout`): the kinematics and mass points, the stiffness and
  damping (CSR and by diagonals), the per-link inertia invariants and the Newton matrix's
  pattern;
* :class:`Scratch` (:func:`new_scratch`): the work arrays of the assembly, reused from call
  to call;
* :class:`Arrow`: the structure of the free coordinates in arrowhead order
  (:mod:`.ordering`).

Nothing here is compiled; the records are typed NamedTuples that the kernels read by field.
Everything in a :class:`Layout` is constant but the joints' memory during a run
(``joint_state``: the friction state and the engaged latches, the chain's own arrays).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..columns import Flows
from ..drives import Drives
from ..hinges import CableLoops, JointLaws, JointState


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


class MomentStations(NamedTuple):
    """The bending-moment stations of every link (``LinkFE.moment_x``): link ``i``'s are
    ``lo[i] .. hi[i] - 1``, each ``M = vals[s] . q[cols[s]]`` (cols -1 padded); a rigid link
    has none (``lo == hi``)."""

    cols: np.ndarray  # (S, w) int
    vals: np.ndarray  # (S, w)
    lo: np.ndarray  # (n,) int
    hi: np.ndarray  # (n,) int


def moment_stations(chain) -> MomentStations:
    """The :class:`MomentStations` of ``chain``'s links."""
    cols, vals, lo, hi = [], [], [], []
    for fe, sl in zip(chain.fe, chain.slices):
        lo.append(len(cols))
        for row in (fe.moment_rows if fe.n_dof else np.zeros((0, 0))):
            nz = np.flatnonzero(row)
            cols.append(list(nz + sl.start))
            vals.append(list(row[nz]))
        hi.append(len(cols))
    return MomentStations(cols=pad_rows(cols, -1, np.int64), vals=pad_rows(vals, 0.0, float),
                          lo=np.array(lo, dtype=np.int64), hi=np.array(hi, dtype=np.int64))


class Layout(NamedTuple):
    """The constant arrays the kernels need, built once per chain by :func:`build_layout`
    (``n`` links, ``nq`` coordinates; int arrays pad with -1). The mass points themselves
    are not among them: the kernels work from per-link invariants (:class:`Points` holds
    them for the point-by-point oracle)."""

    B: np.ndarray  # (n, nq) frame-angle rows: beta = B q
    L: np.ndarray  # (n,) link lengths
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
    joints: JointLaws  # the joints' laws (flexdeploy.hinges)
    joint_state: JointState  # their memory during a run: the chain's joint_state (the one mutable field)
    loops: CableLoops  # the cable loops between joints (flexdeploy.hinges)
    rayleigh: bool  # the links have Rayleigh damping (C != 0)
    drives: Drives  # the joints' drives (flexdeploy.drives)
    flows: Flows  # the entries of the stepping's flow vector (flexdeploy.columns)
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
    Z_idx: np.ndarray  # (the rest of A stays zero; A must start zeroed, see assemble)
    D_off: np.ndarray  # (nd,) int: M_E, G_E, K, C by diagonals (DIA):
    D_val: np.ndarray  # (4, nd, nq): D_val[s, d, r] = X_s[r, r + D_off[d]]; empty where it does not pay
    moments: MomentStations  # the links' bending-moment stations (outputs)
    stiffening: bool  # geometric stiffening (model.geometric_stiffening)
    base_cols: np.ndarray  # (3,) int: the free base's x, y, phi (-1: joint 1 fixed to the ground)
    base_mass: float  # its mass [kg]
    base_offset: np.ndarray  # (2,) joint 1 from its centre of mass in its frame, d [m]
    total_mass: float  # the whole structure's mass, the body's included [kg]
    holds_momentum: bool  # a free base without gravity (momentum.hold_momentum)
    momentum_held: np.ndarray  # (3,) P_x, P_y, H about the centre of mass: the chain's momentum_held
    S_mass: np.ndarray  # its matrices G_mass, G_moment, G_1 on the pattern of E_ptr, E_idx
    S_moment: np.ndarray  # (flexdeploy.elements.stiffening; zero without stiffening)
    S_one: np.ndarray


class Scratch(NamedTuple):
    """Work arrays of :func:`assemble` and the compiled Newton step (allocated once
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
    Pc: np.ndarray  # (n, nf, 3) low-rank factors of the frame couplings
    Qc: np.ndarray  # (n, nf, 3)
    ownb: np.ndarray  # (n, w) int: own border DOFs of each link (_own_border)
    has_int: np.ndarray  # (n,) bool: the link has interior DOFs
    Uc: np.ndarray  # (n, nf, 3) the frame-frame factor of each link
    rc_link: np.ndarray  # (nr,) int: the link each rotary inertia turns with (_rotary_links)
    # a free base's momenta (evaluation.centre_momenta; without it every array has no entries)
    mom_y: np.ndarray  # (4, nq) outputs._point_outputs_into's products
    mom_tips: np.ndarray  # (n, 2) its tip positions
    mom: np.ndarray  # (4,) its linear momentum and first moment
    # geometric stiffening (link_terms._stiffening; without it every array below has no entries)
    kg: np.ndarray  # (n, 3) each link's coefficients of its geometric stiffness
    phi_old: np.ndarray  # (n, 3) its quadratic forms at a step's start (link_terms.stiffening_forms)
    phi_new: np.ndarray  # (n, 3) and end
    P_acc: np.ndarray  # (n, 2, nq) each link's sum m J_p
    P_out: np.ndarray  # (2, nq) their sum beyond a link
    sU: np.ndarray  # (nq, 2n) the Newton matrix's stiffening coupling sU sV^T
    sV: np.ndarray  # (nq, 2n)
    wY: np.ndarray  # (nq, 2n) its Woodbury factors (evaluation.newton_matrix): A^-1 sU (free, in order)
    wV: np.ndarray  # (nq, 2n) sV of the free coordinates in order
    wC: np.ndarray  # (2n, 2n) the capacitance I + wV^T wY, LU-factored
    wpiv: np.ndarray  # (2n,) int: its pivots
    wt: np.ndarray  # (2n,)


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
                   F_own=z((n, 2)), s2_own=z(n), v1v=z(nq), f_int=z(nq), fC=z(nq),
                   Pc=z((n, nf1, 3)), Qc=z((n, nf1, 3)), ownb=ownb, has_int=has_int,
                   Uc=z((n, nf1, 3)), rc_link=_rotary_links(lay), **_momentum_scratch(lay),
                   **_stiffening_scratch(lay))


def _momentum_scratch(lay) -> dict:
    """The arrays of :class:`Scratch` for :func:`.momentum.hold_momentum` (no entries without it)."""
    n, nq = lay.B.shape
    if not lay.holds_momentum:
        n = nq = 0
    z = np.zeros
    return dict(mom_y=z((4, nq)), mom_tips=z((n, 2)), mom=z(4))


def _stiffening_scratch(lay) -> dict:
    """The geometric stiffening's arrays of :class:`Scratch` (no entries without it)."""
    n, nq = lay.B.shape
    if not lay.stiffening:
        n = nq = 0
    z = np.zeros
    return dict(kg=z((n, 3)), phi_old=z((n, 3)), phi_new=z((n, 3)), P_acc=z((n, 2, nq)), P_out=z((2, nq)),
                sU=z((nq, 2 * n)), sV=z((nq, 2 * n)), wY=z((nq, 2 * n)), wV=z((nq, 2 * n)), wC=z((2 * n, 2 * n)),
                wpiv=z(2 * n, dtype=np.int64), wt=z(2 * n))


def _rotary_links(lay) -> np.ndarray:
    """``(nr,)`` int: for each rotary inertia (``Layout.rc``, ``rv``, ``rJ``) the link ``i`` it turns with,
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
    (``Layout.rc``); and ``(n,)`` bool, whether the link has others (an interior block)."""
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


# ----------------------------------------------------------------- layout (python)
def pad_rows(rows: list[list], fill, dtype) -> np.ndarray:
    width = max([len(r) for r in rows] + [1])
    out = np.full((len(rows), width), fill, dtype=dtype)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def build_layout(chain) -> Layout:
    """The constant arrays of ``chain`` that the kernels read (:class:`Layout`)."""
    n, nq = chain.n_links, chain.n_q
    B = np.ascontiguousarray(chain.B, dtype=float)
    L = np.array([fe.length for fe in chain.fe], dtype=float)
    tcols, tcy = [], []
    for i, fe in enumerate(chain.fe):
        nz = np.flatnonzero(fe.Nw_tip) if fe.n_dof else np.zeros(0, int)
        tcols.append(list(nz + chain.slices[i].start))
        tcy.append(list(fe.Nw_tip[nz]))
    # frame columns: where B_i or the root Jacobian of link i can be nonzero
    fcols = []
    root = np.zeros(nq, dtype=bool)
    if chain.base is not None:  # joint 1 rides on the body: its x, y move every link (phi is in B)
        root[chain.base_cols[:2]] = True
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
    # one CSR pattern for K, C, M_E, G_E and the stiffening's matrices (the union; each is
    # zero where it has no entry):
    # one pass over it gives all their products (the assembly, the output rows)
    pat = (chain.K != 0) | (chain.C_damp != 0) | (EM != 0) | (EG != 0)
    grams = chain.slope_grams() if chain.stiffening else None
    for G in grams or ():
        pat |= G != 0
    if pat[:n].any() or pat[:, :n].any():
        raise AssertionError("internal: K, C or the link inertia couple a joint angle")
    ptr = np.concatenate([[0], np.cumsum(pat.sum(axis=1))]).astype(np.int64)
    rows, idx = np.nonzero(pat)  # row by row, columns ascending
    idx = idx.astype(np.int64)

    def values(X):
        return np.ascontiguousarray(X[rows, idx], dtype=float)

    Z_ptr, Z_idx = _matrix_pattern(chain, fcols, rc, pat)
    D_off, D_val = _diagonals(pat, (EM, EG, chain.K, chain.C_damp))
    return Layout(
        B=B, L=L,
        tc=pad_rows(tcols, -1, np.int64), tcy=pad_rows(tcy, 0.0, float), fc=pad_rows(fcols, -1, np.int64),
        sl_lo=np.array([sl.start for sl in chain.slices], dtype=np.int64),
        sl_hi=np.array([sl.stop for sl in chain.slices], dtype=np.int64),
        rc=pad_rows(rc, -1, np.int64), rv=pad_rows(rv, 0.0, float), rJ=np.ascontiguousarray(chain.rot_J, dtype=float),
        K_ptr=ptr, K_idx=idx, K_val=values(chain.K), C_val=values(chain.C_damp), joints=chain.laws,
        joint_state=chain.joint_state, loops=chain.loops, rayleigh=bool(chain.has_damping), drives=chain.drives,
        flows=chain.flows,
        grav=np.ascontiguousarray(chain.gravity, dtype=float), mtot=mtot, MCx=MCx, MCy=MCy,
        E_ptr=ptr, E_idx=idx, E_M=values(EM), E_G=values(EG), E_link=E_link, Cd=Cd, CSd=CSd, md=md, Id=Id,
        Z_ptr=Z_ptr, Z_idx=Z_idx, D_off=D_off, D_val=D_val, moments=moment_stations(chain),
        stiffening=chain.stiffening, **_stiffening_values(grams, values, idx.size),
        base_cols=np.full(3, -1, dtype=np.int64) if chain.base is None else chain.base_cols.astype(np.int64),
        base_mass=0.0 if chain.base is None else float(chain.base.mass_kg),
        base_offset=np.zeros(2) if chain.base is None else np.array(chain.base.joint_offset_m, dtype=float),
        total_mass=chain.total_mass, holds_momentum=chain.holds_momentum, momentum_held=chain.momentum_held)


def _stiffening_values(grams, values, nnz: int) -> dict:
    """``Layout.S_mass``, ``S_moment``, ``S_one``: the chain's matrices of geometric
    stiffness (``grams``, None without it: zeros) on the own-block pattern."""
    if grams is None:
        return {"S_mass": np.zeros(nnz), "S_moment": np.zeros(nnz), "S_one": np.zeros(nnz)}
    return {"S_mass": values(grams.mass), "S_moment": values(grams.moment), "S_one": values(grams.one)}


class Points(NamedTuple):
    """The mass points of a chain, for the point-by-point form of the assembly
    (:func:`.assembly.assemble` with ``points``, the oracle the per-link invariants are
    tested against; runs pass None and compile none of it). ``P`` points; int arrays pad
    with -1."""

    pt_lo: np.ndarray  # (n,) int: first mass point of each link
    pt_hi: np.ndarray  # (n,) int: one past its last
    x_p: np.ndarray  # (P,) undeformed place of each mass point, x
    y_p: np.ndarray  # (P,) y
    m_p: np.ndarray  # (P,) mass
    pc: np.ndarray  # (P, nc) int: own columns of each point (global index)
    pcx: np.ndarray  # (P, nc) C_p rows: c_p = [x_p, y_p] + [pcx, pcy] . q[pc]
    pcy: np.ndarray  # (P, nc)


def own_columns(chain) -> np.ndarray:
    """``(P, nc)`` int: the own columns of each mass point (global index, -1 padded), the
    argument ``pc`` of :func:`arrow_order`."""
    return _point_columns(chain)[0]


def build_points(chain) -> Points:
    """The :class:`Points` of ``chain``."""
    pc, pcx, pcy = _point_columns(chain)
    return Points(pt_lo=np.array([rg.start for rg in chain._ranges], dtype=np.int64),
                  pt_hi=np.array([rg.stop for rg in chain._ranges], dtype=np.int64),
                  x_p=np.concatenate([fe.x_p for fe in chain.fe]), y_p=np.concatenate([fe.y_p for fe in chain.fe]),
                  m_p=np.ascontiguousarray(chain.m_p), pc=pc, pcx=pcx, pcy=pcy)


def _diagonals(pat: np.ndarray, mats: tuple) -> tuple:
    """``(D_off, D_val)``: the diagonals ``c - r`` the pattern ``pat`` occupies and the values
    of ``mats`` on them (``Layout.D_off``, ``D_val``)."""
    nq = pat.shape[0]
    r, c = np.nonzero(pat)
    off = np.unique(c - r).astype(np.int64)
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
    both sets (both ways) and ``own``, with the rotary-inertia groups ``rc``, the
    diagonal (joint springs and torques) and the pairs of joints a cable loop ties.
    ``tests/test_compiled_loop.py`` checks that nothing is written outside it."""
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
    for pair in zip(chain.loops.joint_i, chain.loops.joint_j):
        mask[np.ix_(pair, pair)] = True
    Z_ptr = np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int64)
    Z_idx = np.flatnonzero(mask.ravel()) % nq
    return Z_ptr, Z_idx.astype(np.int64)


def _own_blocks(chain) -> tuple:
    """Per link the constants ``sum m`` (mtot), ``sum m C`` (MCx, MCy rows over all of q),
    ``sum m C^T C``, ``sum m C^T S C`` (dense (nq, nq), block diagonal over the links; the
    layout keeps them as CSR), the link of each coordinate (-1 for the joint angles) and
    the invariants of :func:`assemble`."""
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
