"""The loop of ordinary steps: runs of them in one call.

:func:`flexdeploy.simulate.simulate` hands a run of *ordinary* steps to :func:`advance`
(through :class:`OrdinaryLoop`): steps on the grid ``t_k = k dt`` at the nominal step, with
nothing happening. It takes control back for anything else, before that step is taken:

* a joint may cross its lock angle within the step (the cubic-Hermite bound of
  ``simulate._crossing``; the Python loop then locates the crossing and applies the latch);
* Newton's method does not converge quickly here (the Python loop retakes the step with
  the full Newton iteration, its backtracking and its step cuts);
* the output buffer is full, or the run reaches the last step of the block.

Within the run the step is :func:`.newton.newton_step` and the bookkeeping that of
``simulate`` (joint-torque work and damping dissipation by the trapezoidal rule, the largest
tip deflection of each link, an output row every ``output.every`` steps).

Like the Newton step, :func:`advance` is written once for both backends and reaches the
model only through :mod:`.evaluation`: compiled on the numba backend (the system is the
chain's layout), interpreted on the numpy backend (:data:`advance_numpy`, the system is the
chain itself).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..integrate import StepState
from ..interpreted import interpreted
from ..locking import HERMITE_SLOPE_BOUND
from .evaluation import NUMPY_EVALUATION, DenseFactors, energy_flows, track_tips
from .free_system import new_factors
from .layout import Arrow, arrow_leftover, lowrank_structure, new_scratch
from .lowrank import LowRank
from .newton import KAPPA, THETA_CHORD, THETA_MAX, NewtonWorkspace, newton_step
from .numba_internals import NO_REFCOUNT

ROWS_PER_CALL = 1024  # output rows buffered in one call of advance


OK, CROSSING, NEWTON, BUFFER_FULL = 0, 1, 2, 3


class LoopWorkspace(NamedTuple):
    """The work arrays of :func:`advance`: the Newton step's, the predictor's history (the
    ``aux`` of the last three steps), its guess, and the new state of a step."""

    newton: NewtonWorkspace
    hist: np.ndarray  # (3, nq)
    guess: np.ndarray  # (nq,)
    no_guess: np.ndarray  # (0,): no guess (the first steps)
    qn: np.ndarray  # (nq,)
    qdn: np.ndarray  # (nq,)
    qddn: np.ndarray  # (nq,)
    auxn: np.ndarray  # (nq,)
    lowrank: LowRank | None  # the low-rank arrays, None for the dense-coupled arrowhead


class FreeSetStructure(NamedTuple):
    """What a set of free coordinates (in arrowhead order) fixes for :func:`new_workspace`,
    kept per free set by :class:`OrdinaryLoop`."""

    leftover: np.ndarray  # :func:`.layout.arrow_leftover`
    lowrank: LowRank | None  # :func:`.layout.lowrank_structure`


def free_set_structure(lay, perm: np.ndarray, arrow: Arrow) -> FreeSetStructure:
    """The :class:`FreeSetStructure` of the free coordinates ``perm`` (arrowhead order ``arrow``)."""
    return FreeSetStructure(leftover=arrow_leftover(lay, perm, arrow), lowrank=lowrank_structure(lay, perm, arrow))


def new_workspace(lay, perm: np.ndarray, arrow: Arrow, structure: FreeSetStructure | None = None) -> LoopWorkspace:
    """Work arrays of :func:`advance` for the free coordinates ``perm`` in arrowhead order
    (structure ``arrow``; ``A`` zeroed, factors marked invalid). ``structure``:
    :func:`free_set_structure` of ``perm`` if known (with the low-rank arrowhead, the
    scratch's ``lr_on`` tells the assembly)."""
    st = free_set_structure(lay, perm, arrow) if structure is None else structure
    lr = st.lowrank
    nq = lay.B.shape[1]
    nf = perm.size
    sc = new_scratch(lay)
    sc.lr_on[0] = lr is not None
    ws = NewtonWorkspace(R=np.empty(nq), A=np.zeros((nq, nq)), Rf=np.empty(nf), Af=np.empty((nf, nf)),
                         factors=new_factors(nf, arrow.n_int), factors_valid=np.zeros(1, dtype=np.bool_),
                         factors_h=np.zeros(1), pause_steps=np.zeros(1, dtype=np.int64), scratch=sc,
                         x=np.empty(nf), q_base=np.empty(nq), v_base=np.empty(nq), dx=np.empty(nf),
                         leftover=st.leftover)
    return _loop_workspace(ws, nq, lr)


def reference_workspace(nq: int, perm: np.ndarray) -> LoopWorkspace:
    """Work arrays of :func:`advance` on the numpy backend (the evaluation's are made by
    it: :mod:`.evaluation`), for the free coordinates ``perm``."""
    nf = perm.size
    ws = NewtonWorkspace(R=None, A=None, Rf=np.empty(nf), Af=None, factors=DenseFactors(),
                         factors_valid=np.zeros(1, dtype=np.bool_), factors_h=np.zeros(1),
                         pause_steps=np.zeros(1, dtype=np.int64), scratch=None, x=np.empty(nf),
                         q_base=np.empty(nq), v_base=np.empty(nq), dx=np.empty(nf), leftover=None)
    return _loop_workspace(ws, nq, None)


def _loop_workspace(ws: NewtonWorkspace, nq: int, lowrank: LowRank | None) -> LoopWorkspace:
    """The :class:`LoopWorkspace` around the Newton step's work arrays ``ws``."""
    return LoopWorkspace(newton=ws, hist=np.zeros((3, nq)), guess=np.empty(nq), no_guess=np.empty(0),
                         qn=np.empty(nq), qdn=np.zeros(nq), qddn=np.zeros(nq), auxn=np.zeros(nq),
                         lowrank=lowrank)


@njit(cache=True, **NO_REFCOUNT)
def advance(system, perm, arrow, wk, lr, q, qd, qdd, aux, t, k0, k1, dt, beta, gamma, alpha_m, alpha_f, x_rtol, x_atol,
            max_iter, reuse, lockable, theta_lock, direction, every, out_t, out_q, out_qd, out_w, tally, n_hist):
    """Take steps ``k0 .. k1`` (to ``t_k = k dt``) from the state ``(q, qd, qdd, aux)`` at
    time ``t`` (after step ``k0 - 1``), updating that state in place.

    ``n_hist``: how many steps of ``wk``'s predictor history lead up to this state (0 for a
    fresh workspace; what the previous call returned when this call continues it, so that
    a run split into several calls takes exactly the steps of one call).

    ``lockable``: joints that can lock (indices), with ``theta_lock``, ``direction``;
    ``every``: record the state after step ``k`` when ``k % every == 0`` into ``out_t``,
    ``out_q``, ``out_qd`` and ``out_w`` (joint-torque work and damping dissipation so far);
    ``tally``: a :class:`LoopTally`, accumulated.

    ``system``: the model as :mod:`.evaluation` evaluates it (compiled: the chain's layout;
    interpreted: the chain); ``wk``: :func:`new_workspace` (:func:`reference_workspace` on the
    numpy backend; fresh: the first step evaluates the Newton matrix); ``lr``: its
    ``lowrank`` (an argument of its own, so that numba compiles the dense-coupled case
    without the low-rank code: :func:`.free_system.factor_free`).

    Returns ``(k, t, rows, code, n_hist)``: the next step to take, the time reached, the rows
    recorded, why it stopped (``OK``: after ``k1``; ``CROSSING``: step ``k`` may cross a
    lock angle; ``NEWTON``: step ``k`` did not converge here; ``BUFFER_FULL``) and the history length.

    Compiled without reference counting (``numba_internals.NO_REFCOUNT``), as is everything it
    calls: it allocates nothing, every array belongs to the caller."""
    nq = q.size
    ws, hist, guess, no_guess, qn, qdn = wk.newton, wk.hist, wk.guess, wk.no_guess, wk.qn, wk.qdn
    qddn, auxn = wk.qddn, wk.auxn
    # aux of the last steps: the predictor extrapolates every other step, 2 aux_(n-1) - aux_(n-3)
    # (the unresolved high modes of a flexible chain alternate from one step to the next)
    rows = 0
    cap = out_t.size
    for k in range(k0, k1 + 1):
        if k % every == 0 and rows == cap:
            return k, t, rows, BUFFER_FULL, n_hist
        h = k * dt - t
        for r in range(nq):
            qn[r] = q[r]
        if n_hist >= 3:
            for r in range(nq):
                guess[r] = 2.0 * hist[(k - 1) % 3, r] - hist[(k - 3) % 3, r]
        st, its, nfa = newton_step(system, perm, arrow, ws, lr, q, qd, qdd, aux, guess if n_hist >= 3 else no_guess, h,
                                   beta, gamma, alpha_m, alpha_f, x_rtol, x_atol, max_iter, reuse, THETA_MAX,
                                   THETA_CHORD, KAPPA, qn, qdn, qddn, auxn)
        tally.iterations[0] += its
        tally.factorizations[0] += nfa
        if st != 0:
            return k, t, rows, NEWTON, n_hist
        for j in lockable:
            d = direction[j]
            g0 = d * (q[j] - theta_lock[j])
            g1 = d * (qn[j] - theta_lock[j])
            if not max(g0, g1) + HERMITE_SLOPE_BOUND * h * (abs(qd[j]) + abs(qdn[j])) < 0.0:
                return k, t, rows, CROSSING, n_hist
        # work of the joint torques and of damping over the step, trapezoidal (simulate._account)
        work, dis = energy_flows(system, q, qd, qn, qdn)
        tally.work[0] += work
        tally.dissipation[0] += dis
        # (element loops: a slice assignment may allocate a copy of its source, which a
        # kernel without reference counting cannot)
        for r in range(nq):
            hist[k % 3, r] = aux[r]  # aux_(k-1), the state before step k
            q[r] = qn[r]
            qd[r] = qdn[r]
            qdd[r] = qddn[r]
            aux[r] = auxn[r]
        n_hist += 1
        t = t + h
        tally.steps[0] += 1
        track_tips(system, q, tally.max_tip)
        if k % every == 0:
            out_t[rows] = t
            for r in range(nq):
                out_q[rows, r] = q[r]
                out_qd[rows, r] = qd[r]
            out_w[rows, 0] = tally.work[0]
            out_w[rows, 1] = tally.dissipation[0]
            rows += 1
    return k1 + 1, t, rows, OK, n_hist


#: :func:`advance` as plain Python with the numpy evaluation: the numpy backend's loop
advance_numpy = interpreted(advance, NUMPY_EVALUATION)


class LoopTally(NamedTuple):
    """What :func:`advance` accumulates over its steps (one-element arrays, so that the
    compiled loop adds to them in place)."""

    work: np.ndarray  # (1,) work of the joint torques [J], from the run's start
    dissipation: np.ndarray  # (1,) energy dissipated by damping [J], from the run's start
    iterations: np.ndarray  # (1,) int: Newton iterations (linear solves) of this call
    factorizations: np.ndarray  # (1,) int: Newton-matrix factorizations of this call
    steps: np.ndarray  # (1,) int: steps taken by this call
    max_tip: np.ndarray  # (n,) the largest |tip deflection| of each link in this call [m]


class LoopRows(NamedTuple):
    """The output rows a call of :meth:`OrdinaryLoop.run` recorded (views into buffers)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    work: np.ndarray
    dissipation: np.ndarray


class LoopRun(NamedTuple):
    """What a call of :meth:`OrdinaryLoop.run` returns: the state reached, the next step
    to take, why it stopped (``OK``, ``CROSSING``, ``NEWTON``, ``BUFFER_FULL``), the rows
    recorded and the tally."""

    state: StepState
    k_next: int
    code: int
    rows: LoopRows
    tally: LoopTally


class _Continuation(NamedTuple):
    """What a call of :meth:`OrdinaryLoop.run` that stopped between ordinary steps (``OK``,
    ``BUFFER_FULL``) leaves for the next call to continue from: the state it returned, the
    free set's key, its workspace (factors, predictor history) and the history length."""

    state: StepState
    key: bytes
    workspace: LoopWorkspace
    n_hist: int


class OrdinaryLoop:
    """Runs of ordinary steps of one chain (:func:`advance`: compiled on the numba backend,
    interpreted with the numpy evaluation on the numpy backend), with the output buffers
    kept between calls.

    A call that starts from the state the previous call returned (it stopped with ``OK`` or
    ``BUFFER_FULL``, the free set unchanged) continues that call: same workspace, same
    predictor history. So where a run is split into calls (progress-bar updates, output
    buffers) never changes a number; any other start (after a step of the Python loop)
    begins with a fresh workspace."""

    OK, CROSSING, NEWTON, BUFFER_FULL = OK, CROSSING, NEWTON, BUFFER_FULL

    def __init__(self, chain, stepper, solver, theta_lock: np.ndarray, direction: np.ndarray,
                 rows_per_call: int = ROWS_PER_CALL):
        self.chain = chain
        self.stepper = stepper
        self.solver = solver
        self.theta_lock = np.ascontiguousarray(np.nan_to_num(theta_lock), dtype=float)
        self.direction = np.ascontiguousarray(direction, dtype=float)
        self.rows_per_call = rows_per_call
        self.out_t = np.empty(rows_per_call)
        self.out_w = np.empty((rows_per_call, 2))
        self._out_q = self._out_qd = None  # made at the first run that needs them
        self._per_free: dict[bytes, FreeSetStructure] = {}
        self._continuation: _Continuation | None = None

    def run(self, state: StepState, k0: int, k1: int, free: np.ndarray, lockable: np.ndarray,
            work: float, dissipation: float, every: int, out: tuple | None = None):
        """Steps ``k0 .. k1`` from ``state``: a :class:`LoopRun` (its rows are views into
        the buffers: copy or use them before the next call).

        ``out = (q, qd)``: C-contiguous arrays of at most ``rows_per_call`` rows to record
        the states into (the recorder's own storage); else buffers of this object. The
        call stops with ``BUFFER_FULL`` when they are full."""
        ch, st = self.chain, self.stepper
        if out is None:
            if self._out_q is None:
                self._out_q = np.empty((self.rows_per_call, ch.n_q))
                self._out_qd = np.empty((self.rows_per_call, ch.n_q))
            out = (self._out_q, self._out_qd)
        out_q, out_qd = out
        m = out_q.shape[0]
        if not (m <= self.rows_per_call and out_qd.shape[0] == m and out_q.flags.c_contiguous
                and out_qd.flags.c_contiguous):
            raise ValueError(f"out: two C-contiguous arrays of the same 1..{self.rows_per_call} rows expected")
        compiled = ch.backend == "numba"
        if compiled:
            perm, arrow = ch.arrow_order(free)
        else:
            perm, arrow = np.ascontiguousarray(free, dtype=np.int64), None
        q, qd, qdd, aux = (np.array(a, dtype=float) for a in (state.q, state.qd, state.qdd, state.aux))
        tally = LoopTally(work=np.array([work]), dissipation=np.array([dissipation]),
                          iterations=np.zeros(1, dtype=np.int64), factorizations=np.zeros(1, dtype=np.int64),
                          steps=np.zeros(1, dtype=np.int64), max_tip=np.zeros(ch.n_links))
        key = perm.tobytes()
        cont = self._continuation
        if cont is not None and cont.state is state and cont.key == key:
            wk, n_hist = cont.workspace, cont.n_hist
        elif compiled:
            if key not in self._per_free:
                self._per_free[key] = free_set_structure(ch._layout, perm, arrow)
            wk, n_hist = new_workspace(ch._layout, perm, arrow, self._per_free[key]), 0
        else:
            wk, n_hist = reference_workspace(ch.n_q, perm), 0
        step_run, system = (advance, ch._layout) if compiled else (advance_numpy, ch)
        k, t, nr, code, n_hist = step_run(system, perm, arrow, wk, wk.lowrank, q, qd, qdd, aux, float(state.t),
                                         int(k0), int(k1), float(self.solver.dt_s), st.beta, st.gamma, st.alpha_m,
                                         st.alpha_f, float(st.x_rtol), float(st.x_atol), int(st.max_iter),
                                         self.solver.newton_matrix == "reuse",
                                         np.ascontiguousarray(lockable, dtype=np.int64), self.theta_lock,
                                         self.direction, int(every), self.out_t[:m], out_q, out_qd,
                                         self.out_w[:m], tally, int(n_hist))
        rows = LoopRows(t=self.out_t[:nr], q=out_q[:nr], qd=out_qd[:nr], work=self.out_w[:nr, 0],
                        dissipation=self.out_w[:nr, 1])
        new = StepState(t, q, qd, qdd, aux)
        self._continuation = None
        if code in (OK, BUFFER_FULL):
            self._continuation = _Continuation(state=new, key=key, workspace=wk, n_hist=int(n_hist))
        return LoopRun(state=new, k_next=int(k), code=int(code), rows=rows, tally=tally)
