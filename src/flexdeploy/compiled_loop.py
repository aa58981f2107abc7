"""The time loop, compiled: runs of ordinary steps in one call.

:func:`flexdeploy.simulate.simulate` hands a run of *ordinary* steps to :func:`advance`:
steps on the grid ``t_k = k dt`` at the nominal step, with nothing happening. It takes
control back for anything else, before that step is taken:

* a joint may cross its lock angle within the step (the cubic-Hermite bound of
  ``simulate._crossing``; the Python loop then locates the crossing and applies the latch);
* Newton's method does not converge quickly here (the Python loop retakes the step with
  the full Newton iteration, its backtracking and its step cuts);
* the output buffer is full, or the run reaches the last step of the block.

Within the run, the step is that of :class:`flexdeploy.integrate.GeneralizedAlpha` (same
update formulas, same increment tolerance) and the bookkeeping that of ``simulate``
(joint-torque work and damping dissipation by the trapezoidal rule, the largest tip
deflection of each link, an output row every ``output.every`` steps). Two things differ,
neither in the converged state beyond far below the Newton tolerance
(tests/test_compiled_loop.py, tests/test_regression.py):

* **predictor**: ``aux_(n+1) = 2 aux_(n-1) - aux_(n-3)``, a linear extrapolation over every
  other step. Under the undamped Newmark rule the unresolved high modes of a flexible chain
  alternate in sign from step to step (the joint angle theta_2, measured from link 1's tip
  section, carries accelerations of about 1e7 rad/s^2 that flip every step), so keeping
  the acceleration is the worst guess; this one follows the smooth and the alternating
  part (10-24 times smaller predictor errors on the paper case);
* **Newton matrix** (``solver.newton_matrix``, see :func:`newton_step`): with ``"fresh"``
  (default) the matrix is evaluated at the predictor and then at every iterate, except that
  the solve after a contraction ``theta <= THETA_CHORD`` (Newton's quadratic regime)
  reuses the factors: one factorization per step and 2-3 solves where the predictor is
  good (dt 2.5e-4 on the paper case: 2.5 solves). Where it is not (a step that needed more
  than three solves or a second factorization), the next ``B_PAUSE`` steps start instead
  from the previous step's factors, whose first increment is never the accepted one (dt
  1e-3: about 3 solves, as with that start alone). ``"reuse"`` keeps
  the factors across steps while they contract by ``THETA_MAX`` (modified Newton): fewer
  factorizations, but it leaves errors of up to ``KAPPA`` times the tolerance in q per step,
  which Newmark's ``qd = v_base + gamma / (beta h) (q - q_base)`` turns into ``2 / h``
  larger errors in the rates, of one sign step after step; the convergence-order tests do
  not pass with it, so it is opt-in (docs/performance.md).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .integrate import StepState
from .kernels import (
    NO_REFCOUNT,
    Arrow,
    Factors,
    LowRank,
    Scratch,
    _assemble_inv,
    _free_system,
    _newton_coefficients,
    _predictor,
    _unpack,
    _x_tol,
    apply_free_inplace,
    arrow_leftover,
    factor_arrow,
    factor_dense,
    gather_arrow,
    gather_lowrank,
    lowrank_structure,
    max_abs,
    new_factors,
    new_scratch,
    pattern_is_sparse,
    runtime,
    tip_w,
)
from .locking import HERMITE_SLOPE_BOUND

# numba checks a cached function against its own file only, and this module's cached code
# inlines that of kernels.py: after an edit of kernels.py (a working tree, an editable
# install) it is stale until this file changes too. numba has no public way to declare the
# dependency; the tests and benchmarks use a cache directory keyed by the kernel sources
# (testkit.use_source_keyed_numba_cache), and docs/performance.md ("Known limits") says what
# to do elsewhere.

THETA_MAX = 0.03  # reuse: refactor when an iteration contracts the increment by less than this
THETA_CHORD = 1e-2  # fresh: keep the factors after an iteration that contracted this strongly
KAPPA = 1e-3  # an increment from an older matrix: the error left must be below KAPPA tol
B_PAUSE = 32  # fresh: steps to start from the previous factors after one the predictor served badly
ROWS_PER_CALL = 1024  # output rows buffered in one call of advance

OK, CROSSING, NEWTON, BUFFER_FULL = 0, 1, 2, 3


@njit(cache=True, **NO_REFCOUNT)
def _refactor(lay, perm, arrow, ws, q, qd, qdd, c_v, c_qdd, h):
    """Residual and Newton matrix at the current iterate, matrix factored; False if singular.

    The matrix is gathered out of ``A`` with ``clear`` (and the pattern entries it does not
    read, ``ws.leftover``, zeroed): ``A`` is then all zero, which the scratch's flag ``a_zero``
    records, and the next assembly skips its reset. (The entries the gather does not read
    are those of locked coordinates, which nothing reads while this workspace lives;
    zeroing them keeps ``A`` exactly zero, so that no reader needs to know which entries
    are stale.) If the arrowhead elimination meets a small pivot, ``A`` is assembled again
    for the dense fallback: onto zeros if it was cleared, with its reset if not (the flag
    says which; ``test_refactor_dense_fallback_factors_the_matrix_itself``), and left
    assembled (flag 0)."""
    R, A, Rf, Af, fac, sc = ws.R, ws.A, ws.Rf, ws.Af, ws.factors, ws.scratch
    left = ws.leftover
    a_zero = sc.a_zero
    _assemble_inv(lay, sc, q, qd, qdd, 1.0, c_v, c_qdd, R, A, runtime(True), runtime(False))
    for a in range(perm.size):
        Rf[a] = R[perm[a]]
    # where the pattern is most of A (the smallest models) the assembly's dense reset, a
    # memset, is cheaper than clearing entry by entry: with a pattern of half of A the
    # paper case was 1.5 us per step slower cleared; with its pattern now 15 % of A it is
    # 0.5 us faster, 32 links 80-100 us (simulate to the lock, medians of 7, alternating)
    clear = pattern_is_sparse(lay)
    lr = fac.lowrank
    if lr.link.size:
        gather_lowrank(A, perm, arrow, Af, lr, lay, sc, clear)
    else:
        gather_arrow(A, perm, arrow, Af, clear)
    if clear:
        for e in range(left.shape[0]):
            A[left[e, 0], left[e, 1]] = 0.0
        a_zero[0] = True
    st = factor_arrow(Af, arrow, fac)
    if st == 1:
        # the dense LU needs every entry: assembled without the low-rank form
        lr_on = sc.lr_on
        on = lr_on[0]
        lr_on[0] = False
        _assemble_inv(lay, sc, q, qd, qdd, 1.0, c_v, c_qdd, R, A, runtime(True), runtime(False))
        lr_on[0] = on
        ok = factor_dense(A, perm, fac)
    else:
        ok = st == 0
    ws.factors_valid[0] = ok
    ws.factors_h[0] = h
    return ok


@njit(cache=True, **NO_REFCOUNT)
def newton_step(lay, perm, arrow, ws, sq, sqd, sqdd, saux, aux_guess, h, beta, gamma, alpha_m, alpha_f,
                x_rtol, x_atol, max_iter, reuse, theta_max, theta_chord, kappa, q, qd, qdd, aux):
    """One generalized-alpha step from ``(sq, sqd, sqdd, saux)`` over ``h`` by Newton's
    method on the factored matrix in
    the :class:`NewtonWorkspace` ``ws``; writes
    the new state into ``q, qd, qdd, aux`` (``q`` must hold ``sq``; ``qd, qdd, aux`` zero
    on locked coordinates). ``aux_guess`` (empty: none) replaces the predictor's
    acceleration.

    When the matrix is evaluated (see the module notes):

    * ``reuse = False`` (``solver.newton_matrix = "fresh"``): at the predictor, then at
      every iterate, except that after an iteration that contracted the increment by
      ``theta <= theta_chord`` (Newton's quadratic regime, or a chord step from it; the
      first increment from the predictor's own matrix counts as contracted) the next
      solve uses the same factors. A step done so that needed more than three solves or
      a second factorization starts a pause of ``B_PAUSE`` steps (``ws.pause_steps`` counts
      them down) in which the first increment comes from the previous step's factors
      instead (a corrector of the predictor, never accepted as the last one), and the
      matrix is then evaluated at the corrected iterate;
    * ``reuse = True`` (``"reuse"``): only when the step length changed or an iteration
      contracted by more than ``theta_max`` (modified Newton).

    Stopping rule: ``|dx| <= tol`` (the increment is applied) and, for an increment from
    a matrix not evaluated at that iterate, ``theta |dx| <= kappa (1 - theta) tol``: the
    error left, estimated from the observed contraction ``theta``, is below ``kappa tol``
    (a first increment from a kept matrix has no observed contraction: taken as 1, it is
    never accepted).

    Returns ``(status, iterations, factorizations)``: status 0 converged, 1 gave up (not
    contracting with a fresh matrix, non-finite, singular, or ``max_iter``)."""
    R, A, Rf, Af, fac, sc = ws.R, ws.A, ws.Rf, ws.Af, ws.factors, ws.scratch
    x, q_base, v_base, dx = ws.x, ws.q_base, ws.v_base, ws.dx
    x_tol = _x_tol(sq, sqd, h, x_rtol, x_atol)
    c_v, c_qdd = _newton_coefficients(h, beta, gamma, alpha_m, alpha_f)
    _predictor(sq, sqd, sqdd, saux, h, beta, gamma, alpha_m, perm, x, q_base, v_base)
    nf = perm.size
    if aux_guess.size:
        for a in range(nf):
            x[a] = q_base[perm[a]] + h * h * beta * aux_guess[perm[a]]
    _unpack(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
    n_fact = 0
    # fresh mode: the matrix at the predictor while that converges within one
    # factorization and three solves (it saves the corrector's residual and solve when the
    # predictor is good); after a step that did not, B_PAUSE steps from the previous
    # factors (ws.pause_steps: steps left)
    pause = ws.pause_steps
    at_predictor = not reuse and pause[0] <= 0
    if pause[0] > 0:
        pause[0] -= 1
    if at_predictor or not ws.factors_valid[0] or abs(h - ws.factors_h[0]) > 1e-3 * h:
        n_fact += 1
        if not _refactor(lay, perm, arrow, ws, q, qd, qdd, c_v, c_qdd, h):
            return 1, 0, n_fact
        fresh = True  # the matrix is that of the current iterate
    else:
        _free_system(lay, sc, q, qd, qdd, 1.0, c_v, c_qdd, R, A, perm, arrow, Rf, Af, False)
        fresh = False
    prev = np.inf
    its = 0
    while its < max_iter:
        for a in range(nf):
            dx[a] = -Rf[a]
        apply_free_inplace(Af, arrow, fac, dx)
        its += 1
        dxn = max_abs(dx) if nf else 0.0
        if not np.isfinite(dxn):
            return 1, its, n_fact
        # contraction of this iteration; unknown (taken as 1: never accepted) for a first
        # increment from a kept matrix
        theta = dxn / prev if prev < np.inf else (0.0 if fresh else 1.0)
        if dxn <= x_tol and (fresh or theta * dxn <= kappa * (1.0 - theta) * x_tol):
            for a in range(nf):
                x[a] += dx[a]
            _unpack(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
            if at_predictor and (its > 3 or n_fact > 1):
                pause[0] = B_PAUSE
            return 0, its, n_fact
        if dxn >= prev:
            if fresh:
                return 1, its, n_fact
            # an old matrix that no longer contracts: evaluate it here and redo the iteration
            n_fact += 1
            if not _refactor(lay, perm, arrow, ws, q, qd, qdd, c_v, c_qdd, h):
                return 1, its, n_fact
            fresh = True
            prev = np.inf
            continue
        for a in range(nf):
            x[a] += dx[a]
        _unpack(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
        if reuse:
            keep = theta <= theta_max or (prev == np.inf and not fresh)  # a first increment: measure it first
        else:
            # Newton's quadratic regime (a fresh matrix that contracted by theta_chord), or a
            # chord step from it that contracted as well: the next solve keeps the factors
            keep = (prev < np.inf or at_predictor) and theta <= theta_chord
        if keep:
            _free_system(lay, sc, q, qd, qdd, 1.0, c_v, c_qdd, R, A, perm, arrow, Rf, Af, False)
            fresh = False
        else:
            n_fact += 1
            if not _refactor(lay, perm, arrow, ws, q, qd, qdd, c_v, c_qdd, h):
                return 1, its, n_fact
            fresh = True
        prev = dxn
    return 1, its, n_fact


@njit(cache=True, inline="always")
def _joint_torque(joint, j, w):
    """Joint ``j``'s torque at rate ``w`` (as ``Chain.joint_torque``)."""
    if joint[3, j] != 0.0:
        return -joint[2, j] * np.tanh(w / joint[4, j])
    return joint[2, j]


class NewtonWorkspace(NamedTuple):
    """The work arrays of :func:`newton_step` for ``nf`` free coordinates of ``nq``, so
    that a step allocates nothing."""

    R: np.ndarray  # (nq,) residual
    A: np.ndarray  # (nq, nq) Newton matrix as assembled (zeroed at the start)
    Rf: np.ndarray  # (nf,) residual on the free coordinates, arrowhead order
    Af: np.ndarray  # (nf, nf) Newton matrix on them, then its arrowhead factors
    factors: Factors
    factors_valid: np.ndarray  # (1,) bool: the factors hold a matrix of this run
    factors_h: np.ndarray  # (1,) the step length they were evaluated for
    pause_steps: np.ndarray  # (1,) int: steps left to start from the previous factors (B_PAUSE)
    scratch: Scratch
    x: np.ndarray  # (nf,) the free coordinates' iterate
    q_base: np.ndarray  # (nq,) Newmark's predictor parts
    v_base: np.ndarray  # (nq,)
    dx: np.ndarray  # (nf,) the Newton increment
    leftover: np.ndarray  # (m, 2) int: the pattern entries of A the gather does not read (see _refactor)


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


def new_workspace(lay, perm: np.ndarray, arrow: Arrow, leftover: np.ndarray | None = None,
                  lowrank: LowRank | None = None) -> LoopWorkspace:
    """Work arrays of :func:`advance` for the free coordinates ``perm`` in arrowhead order
    (structure ``arrow``; ``A`` zeroed, factors marked invalid).
    ``leftover``: :func:`kernels.arrow_leftover` of ``perm`` if known; ``lowrank``: its
    :func:`kernels.lowrank_structure` if known (the low-rank arrowhead where
    :func:`kernels.use_lowrank`; the scratch's ``lr_on`` then tells the assembly)."""
    nq = lay.B.shape[1]
    nf = perm.size
    lr = lowrank_structure(lay, perm, arrow) if lowrank is None else lowrank
    sc = new_scratch(lay)
    sc.lr_on[0] = lr.link.size > 0
    ws = NewtonWorkspace(R=np.empty(nq), A=np.zeros((nq, nq)), Rf=np.empty(nf), Af=np.empty((nf, nf)),
                         factors=new_factors(nf, arrow.n_int, lr), factors_valid=np.zeros(1, dtype=np.bool_),
                         factors_h=np.zeros(1), pause_steps=np.zeros(1, dtype=np.int64), scratch=sc,
                         x=np.empty(nf), q_base=np.empty(nq), v_base=np.empty(nq), dx=np.empty(nf),
                         leftover=arrow_leftover(lay, perm, arrow) if leftover is None else leftover)
    return LoopWorkspace(newton=ws, hist=np.zeros((3, nq)), guess=np.empty(nq), no_guess=np.empty(0),
                         qn=np.empty(nq), qdn=np.zeros(nq), qddn=np.zeros(nq), auxn=np.zeros(nq))


@njit(cache=True, **NO_REFCOUNT)
def advance(lay, perm, arrow, wk, q, qd, qdd, aux, t, k0, k1, dt, beta, gamma, alpha_m, alpha_f, x_rtol, x_atol,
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

    ``wk``: :func:`new_workspace` (fresh: the first step evaluates the Newton matrix).

    Returns ``(k, t, rows, code, n_hist)``: the next step to take, the time reached, the rows
    recorded, why it stopped (``OK``: after ``k1``; ``CROSSING``: step ``k`` may cross a
    lock angle; ``NEWTON``: step ``k`` did not converge here; ``BUFFER_FULL``) and the history length.

    Compiled without reference counting (``kernels.NO_REFCOUNT``), as is everything it
    calls: it allocates nothing, every array belongs to the caller."""
    B, tc, tcy = lay.B, lay.tc, lay.tcy
    K_ptr, K_idx, C_val, joint = lay.K_ptr, lay.K_idx, lay.C_val, lay.joint
    n, nq = B.shape
    ws, hist, guess, no_guess, qn, qdn, qddn, auxn = wk  # (a LoopWorkspace)
    damped = False
    for v in C_val:
        if v != 0.0:
            damped = True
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
        st, its, nfa = newton_step(lay, perm, arrow, ws, q, qd, qdd, aux, guess if n_hist >= 3 else no_guess, h,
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
        work = 0.0
        for j in range(n):
            work += 0.5 * (_joint_torque(joint, j, qd[j]) + _joint_torque(joint, j, qdn[j])) * (qn[j] - q[j])
        tally.work[0] += work
        if damped:
            dis = 0.0
            for r in range(nq):
                f = 0.0
                for m in range(K_ptr[r], K_ptr[r + 1]):
                    f += C_val[m] * (qd[K_idx[m]] + qdn[K_idx[m]])
                dis += 0.5 * f * (qn[r] - q[r])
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
        for i in range(n):
            tally.max_tip[i] = max(tally.max_tip[i], abs(tip_w(tc, tcy, i, q)))
        if k % every == 0:
            out_t[rows] = t
            for r in range(nq):
                out_q[rows, r] = q[r]
                out_qd[rows, r] = qd[r]
            out_w[rows, 0] = tally.work[0]
            out_w[rows, 1] = tally.dissipation[0]
            rows += 1
    return k1 + 1, t, rows, OK, n_hist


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
    """The output rows a call of :meth:`CompiledLoop.run` recorded (views into buffers)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    work: np.ndarray
    dissipation: np.ndarray


class LoopRun(NamedTuple):
    """What a call of :meth:`CompiledLoop.run` returns: the state reached, the next step
    to take, why it stopped (``OK``, ``CROSSING``, ``NEWTON``, ``BUFFER_FULL``), the rows
    recorded and the tally."""

    state: StepState
    k_next: int
    code: int
    rows: LoopRows
    tally: LoopTally


class _Continuation(NamedTuple):
    """What a call of :meth:`CompiledLoop.run` that stopped between ordinary steps (``OK``,
    ``BUFFER_FULL``) leaves for the next call to continue from: the state it returned, the
    free set's key, its workspace (factors, predictor history) and the history length."""

    state: StepState
    key: bytes
    workspace: tuple
    n_hist: int


class CompiledLoop:
    """Runs of ordinary steps of one chain, compiled (:func:`advance`), with the output
    buffers kept between calls.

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
        self._per_free: dict[bytes, tuple] = {}  # per set of free coordinates: leftover, low-rank arrays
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
        perm, arrow = ch.arrow_order(free)
        q, qd, qdd, aux = (np.array(a, dtype=float) for a in (state.q, state.qd, state.qdd, state.aux))
        tally = LoopTally(work=np.array([work]), dissipation=np.array([dissipation]),
                          iterations=np.zeros(1, dtype=np.int64), factorizations=np.zeros(1, dtype=np.int64),
                          steps=np.zeros(1, dtype=np.int64), max_tip=np.zeros(ch.n_links))
        key = perm.tobytes()
        cont = self._continuation
        if cont is not None and cont.state is state and cont.key == key:
            wk, n_hist = cont.workspace, cont.n_hist
        else:
            if key not in self._per_free:
                self._per_free[key] = (arrow_leftover(ch._layout, perm, arrow),
                                       lowrank_structure(ch._layout, perm, arrow))
            wk, n_hist = new_workspace(ch._layout, perm, arrow, *self._per_free[key]), 0
        k, t, nr, code, n_hist = advance(ch._layout, perm, arrow, wk, q, qd, qdd, aux, float(state.t), int(k0),
                                         int(k1), float(self.solver.dt_s), st.beta, st.gamma, st.alpha_m,
                                         st.alpha_f, float(st.x_rtol), float(st.x_atol), int(st.max_iter),
                                         self.solver.newton_matrix == "reuse",
                                         np.ascontiguousarray(lockable, dtype=np.int64), self.theta_lock,
                                         self.direction, int(every), self.out_t[:m], out_q, out_qd,
                                         self.out_w[:m], tally, int(n_hist))
        rows = LoopRows(self.out_t[:nr], out_q[:nr], out_qd[:nr], self.out_w[:nr, 0], self.out_w[:nr, 1])
        new = StepState(t, q, qd, qdd, aux)
        self._continuation = _Continuation(new, key, wk, int(n_hist)) if code in (OK, BUFFER_FULL) else None
        return LoopRun(new, int(k), int(code), rows, tally)
