"""The time stepping of a run: every step, in one compiled call between events.

:func:`advance` takes the steps of the grid ``t_k = k dt`` (the last one ends at ``t_end``)
from a state, and returns to Python only when something must be decided there:

* an event: a joint reached its lock angle within a step; the crossing was located and the
  step shortened to end on it (:mod:`.events`); Python applies the latch and restarts;
* a failure: a step that did not converge after ``max_step_cuts`` halvings, or a lock that
  could not be located;
* the output buffer is full, or the block of steps asked for is done.

Every step is the same :func:`.newton.newton_step` (one predictor, one matrix policy):
ordinary steps on the grid, steps cut after a failure, the trials of a lock location, the
remainder of a step split by a lock and a last step shortened to end at ``t_end``. A step
that is not an ordinary one (anything but a whole grid step following another) starts the
predictor's history and the Newton matrix afresh, and is taken ``careful``ly (a fresh
matrix at every iterate, damped increments), as is an ordinary step taken again after its
Newton iteration failed, before the step is cut. After each accepted step the loop body
(:func:`_accept`) adds the work of the joint torques and of damping (trapezoidal), tracks the
tip deflections and records an output row every ``output.every`` grid steps.

Like the Newton step, :func:`advance` is written once for both backends and reaches the
model only through :mod:`.evaluation`: compiled on the numba backend (the system is the
chain's layout), interpreted on the numpy backend (:data:`advance_numpy`, the system is the
chain itself). :class:`.stepper.Stepper` is its Python driver.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..interpreted import interpreted
from .evaluation import (
    NUMPY_EVALUATION,
    DenseFactors,
    energy_flows,
    newton_matrix,
    newton_residual,
    newton_solve,
    prescribe,
    step_accepted,
    step_loads,
    track_tips,
)
from .events import crossing, illinois_next
from .free_system import NO_FACTORS, new_factors
from .layout import Arrow, new_scratch
from .lowrank import LowRank
from .momentum import hold_momentum
from .newton import (
    CONVERGED,
    KAPPA,
    THETA_CHORD,
    THETA_MAX,
    NewtonMemory,
    NewtonWorkspace,
    fresh_memory,
    newton_step,
)
from .numba_internals import NO_REFCOUNT, load_quickly
from .ordering import arrow_leftover, lowrank_structure

ROWS_PER_CALL = 1024  # output rows buffered in one call of advance
LOCATE_MAX_TRIALS = 60  # Illinois iterations of a lock location

#: why :func:`advance` returned (``Outcome.code``)
OK, EVENT, BUFFER_FULL, STEP_FAILED, LOCATE_FAILED, SINGULAR_MASS = 0, 1, 2, 3, 4, 5


class StepParams(NamedTuple):
    """The constants of a run's stepping (from ``model.solver`` and the scheme's coefficients)."""

    dt: float  # the grid step [s]
    t_end: float  # the run's end [s]
    n_steps: int  # grid steps to t_end (the last one may be shorter)
    beta: float  # the scheme's coefficients (flexdeploy.integrate.newmark)
    gamma: float
    alpha_m: float
    alpha_f: float
    x_rtol: float  # Newton's increment tolerance, relative and absolute
    x_atol: float
    max_iter: int  # Newton iterations (linear solves) of a step
    reuse: bool  # solver.newton_matrix = "reuse"
    by_estimate: bool  # solver.newton_stop = "estimate"
    max_cuts: int  # halvings of a step that does not converge
    lock_tol: float  # a lock is located when |theta - theta_lock| <= lock_tol [rad]
    every: int  # an output row every this many grid steps


class EventTargets(NamedTuple):
    """The events a run can meet now (:mod:`.events`): target ``e`` happens when joint
    ``joint[e]``'s angle crosses ``angle[e]`` rising (``direction[e] = +1``) or falling (-1)."""

    joint: np.ndarray  # (m,) int
    angle: np.ndarray  # (m,) [rad]
    direction: np.ndarray  # (m,) +1 or -1


class StepCounts(NamedTuple):
    """What a call of :func:`advance` counts."""

    iterations: int  # Newton iterations (linear solves)
    factorizations: int  # of the Newton matrix
    steps: int  # steps taken
    step_cuts: int  # halvings of steps that did not converge
    location_trials: int  # trial steps of lock locations


class Outcome(NamedTuple):
    """What :func:`advance` returns: the next grid step to take, the time reached, the rows
    recorded, why it stopped (``code``), the event target of an event, what the next call
    continues from (the predictor's history length, the step length the next step may
    double, the Newton step's memory), what it counted, and for a failure the step tried,
    its cuts and the Newton step's last :class:`.newton.NewtonOutcome` fields (``status``:
    ``newton.STATUS_NAMES``)."""

    k: int
    t: float
    rows: int
    code: int
    target: int
    n_hist: int
    h_ok: float
    memory: NewtonMemory
    counts: StepCounts
    h: float
    cuts: int
    status: int
    iterations: int
    residual_norm: float
    increment_norm: float


class LoopWorkspace(NamedTuple):
    """The work arrays of :func:`advance`: the Newton step's, the predictor's history (the
    ``aux`` of the last three steps), its guess, the new state of a step, and a copy of it
    kept while a grazing lock candidate is examined."""

    newton: NewtonWorkspace
    hist: np.ndarray  # (3, nq)
    guess: np.ndarray  # (nq,)
    no_guess: np.ndarray  # (0,): no guess
    qn: np.ndarray  # (nq,)
    qdn: np.ndarray  # (nq,)
    qddn: np.ndarray  # (nq,)
    auxn: np.ndarray  # (nq,)
    kept: np.ndarray  # (4, nq): q, qd, qdd, aux of the step, while a lock is located
    lowrank: LowRank | None  # the low-rank arrays, None for the dense-coupled arrowhead


class LoopTally(NamedTuple):
    """What :func:`advance` accumulates over its steps, in place."""

    flows: np.ndarray  # (n_flows,) the energy flows from the run's start [J] (flexdeploy.columns.flows)
    max_tip: np.ndarray  # (n,) the largest |tip deflection| of each link in this call [m]


@njit(cache=True, **NO_REFCOUNT)
def consistent_accelerations(system, perm, arrow, ws, lr, t, q, qd, qdd, aux):
    """``qdd`` (and ``aux``) at time ``t`` from ``M_ff qdd_f = -R(q, qd, qdd)_f`` with
    ``qdd`` zero on the locked coordinates and the drives' on the driven ones (R is affine
    in qdd); False if the mass matrix is singular. The factors then hold the mass matrix:
    the next step starts afresh (:func:`.newton.fresh_memory`)."""
    for r in range(q.size):
        qdd[r] = 0.0
    prescribe(system, t, q, qd, qdd, aux)
    if perm.size:
        kind = newton_matrix(system, perm, arrow, ws, lr, q, qd, qdd, 0.0, 0.0, 1.0)
        if kind == NO_FACTORS:
            return False
        dx = ws.dx
        # and one step of iterative refinement from the residual there: M_ff of a flexible
        # chain is ill-conditioned (the tip-section rotations carry almost no inertia), and
        # the accelerations of those coordinates are large
        for refine in range(2):
            if refine:
                newton_residual(system, perm, ws, q, qd, qdd, 0.0, 1.0)
            for a in range(perm.size):
                dx[a] = -ws.Rf[a]
            newton_solve(system, arrow, ws, lr, dx, kind)
            for a in range(perm.size):
                qdd[perm[a]] += dx[a]
    for r in range(q.size):
        aux[r] = qdd[r]
    return True


# inlined into advance: as a function of its own, taking and returning the Newton step's
# memory, it made a rigid step far slower (docs/performance.md, "Measurements behind the code")
@njit(cache=True, inline="always", **NO_REFCOUNT)
def _step(system, perm, arrow, wk, lr, memory, t, q, qd, qdd, aux, h, guess, careful, p):
    """One Newton step of length ``h`` from ``(q, qd, qdd, aux)`` at ``t`` into ``wk.qn,
    qdn, qddn, auxn`` (:func:`.newton.newton_step` with the run's constants ``p`` and the
    previous step's ``memory``, the driven joints at their drives' motion at ``t + h``;
    ``careful``: a fresh matrix at every iterate and damped increments from the start)."""
    qn = wk.qn
    for r in range(q.size):
        qn[r] = q[r]
    prescribe(system, t + h, qn, wk.qdn, wk.qddn, wk.auxn)
    return newton_step(system, perm, arrow, wk.newton, lr, memory, q, qd, qdd, aux, guess, h, p.beta, p.gamma,
                       p.alpha_m, p.alpha_f, p.x_rtol, p.x_atol, p.max_iter, p.reuse, THETA_MAX, THETA_CHORD, KAPPA,
                       careful, p.by_estimate, qn, wk.qdn, wk.qddn, wk.auxn)


@njit(cache=True, inline="always")
def _keep(wk, restore):
    """Copy the step's new state into ``wk.kept`` (``restore``: back from it)."""
    src = (wk.qn, wk.qdn, wk.qddn, wk.auxn)
    for s in range(4):
        x = src[s]
        for r in range(x.size):
            if restore:
                x[r] = wk.kept[s, r]
            else:
                wk.kept[s, r] = x[r]


@njit(cache=True, inline="always")
def _accept(system, wk, q, qd, qdd, aux, tally):
    """The loop body after a step: a free base's momenta held (:func:`.momentum.hold_momentum`),
    the work of the joint torques, of damping, of the
    drives and of the geometric stiffening over it (:func:`.evaluation.energy_flows`, trapezoidal;
    :func:`.evaluation.step_loads`), the new state into ``q, qd, qdd, aux``, the joints'
    memory advanced, the tip deflections tracked (the caller counts the step)."""
    qn, qdn, qddn, auxn = wk.qn, wk.qdn, wk.qddn, wk.auxn
    hold_momentum(system, wk.newton, qn, qdn)
    energy_flows(system, q, qd, qn, qdn, tally.flows)
    step_loads(system, wk.newton, q, qn, qdn, qddn, tally.flows, True)
    # (element loops: a slice assignment may allocate a copy of its source, which a kernel
    # without reference counting cannot)
    for r in range(q.size):
        q[r] = qn[r]
        qd[r] = qdn[r]
        qdd[r] = qddn[r]
        aux[r] = auxn[r]
    step_accepted(system, q)
    track_tips(system, q, tally.max_tip)


@njit(cache=True, **NO_REFCOUNT)
def advance(system, perm, arrow, wk, lr, q, qd, qdd, aux, t, k0, k1, n_hist, h_ok, memory, restart, p, targets, out_t,
            out_q, out_qd, out_w, tally):
    """Take grid steps ``k0 .. k1`` (step ``k`` ends at ``t_k = k dt``, the last one at
    ``t_end``) from the state ``(q, qd, qdd, aux)`` at time ``t``, updating it in place;
    ``t`` may lie before ``t_(k0-1)``'s successor's end anywhere in step ``k0`` (after an
    event), which is then completed first.

    ``restart``: first make the accelerations consistent with the state (the start of a
    run, or after an event changed the state or the free coordinates); ``n_hist``: how many
    ordinary steps of ``wk``'s predictor history lead up to this state, ``h_ok`` the last
    step length that converged, ``memory`` what the last Newton step left
    (:class:`.newton.NewtonMemory`; what the previous call returned, to continue it: a run
    split into several calls takes exactly the steps of one); ``p``: :class:`StepParams`;
    ``targets``: :class:`EventTargets`. Every ``p.every``-th grid step (and the last) records
    ``t``, ``q``, ``qd`` and the energy flows so far into ``out_t``, ``out_q``, ``out_qd``,
    ``out_w``; ``tally``: a :class:`LoopTally`, accumulated; the counts are returned.

    ``system``: the model as :mod:`.evaluation` evaluates it (compiled: the chain's layout;
    interpreted: the chain); ``wk``: :func:`new_workspace` (:func:`reference_workspace` on the
    numpy backend); ``lr``: its ``lowrank`` (an argument of its own, so that numba compiles
    the dense-coupled case without the low-rank code: :func:`.free_system.factor_free`).

    Returns an :class:`Outcome`. Compiled without reference counting
    (``numba_internals.NO_REFCOUNT``), as is everything it calls: it allocates nothing,
    every array belongs to the caller."""
    nq = q.size
    ws, hist, guess = wk.newton, wk.hist, wk.guess
    mem = memory
    # the counts: Newton iterations, factorizations, steps, step cuts, location trials
    n_it = n_fa = n_st = n_cut = n_loc = 0
    if restart:
        step_accepted(system, q)  # (a latch may have moved the state by its tolerance)
        mem = fresh_memory()
        if not consistent_accelerations(system, perm, arrow, ws, lr, t, q, qd, qdd, aux):
            return Outcome(k0, t, 0, SINGULAR_MASS, -1, 0, h_ok, mem, StepCounts(0, 0, 0, 0, 0), 0.0, 0, 0, 0, 0.0,
                           0.0)
        step_loads(system, ws, q, q, qd, qdd, tally.flows, False)
        n_hist = 0
    rows = 0
    cap = out_t.size
    dt = p.dt
    for k in range(k0, k1 + 1):
        t_target = k * dt if k < p.n_steps else p.t_end
        record = k % p.every == 0 or k == p.n_steps
        if record and rows == cap:
            return Outcome(k, t, rows, BUFFER_FULL, -1, n_hist, h_ok, mem, StepCounts(n_it, n_fa, n_st, n_cut, n_loc),
                           0.0, 0, 0, 0, 0.0, 0.0)
        eps = 1e-12 * max(1.0, t_target)
        while t < t_target - eps:
            h = min(t_target - t, 2.0 * h_ok)
            if t_target - t - h < eps:
                h = t_target - t
            # an ordinary step: a whole grid step from the grid (the predictor's history
            # continues over these only)
            ordinary = abs(t - (k - 1) * dt) <= 1e-12 * max(1.0, t) and h == t_target - t and t_target == k * dt
            if not ordinary:
                n_hist = 0
                mem = fresh_memory()
            hh = h
            cuts = 0
            retried = False
            while True:
                use_guess = ordinary and hh == h and n_hist >= 3
                if use_guess:
                    a1 = (n_hist - 1) % 3
                    a3 = (n_hist - 3) % 3
                    for r in range(nq):
                        guess[r] = 2.0 * hist[a1, r] - hist[a3, r]
                careful = not (ordinary and hh == h) or retried
                st = _step(system, perm, arrow, wk, lr, mem, t, q, qd, qdd, aux, hh,
                           guess if use_guess else wk.no_guess, careful, p)
                mem = st.memory
                n_it += st.iterations
                n_fa += st.factorizations
                if st.status == CONVERGED:
                    break
                if ordinary and hh == h and not retried:
                    # once more from the predictor alone, before the step is cut
                    retried = True
                    n_hist = 0
                    mem = fresh_memory()
                    continue
                n_cut += 1
                if cuts == p.max_cuts:
                    return Outcome(k, t, rows, STEP_FAILED, -1, 0, h_ok, mem,
                                   StepCounts(n_it, n_fa, n_st, n_cut, n_loc), hh, cuts, st.status, st.iterations,
                                   st.residual_norm, st.increment_norm)
                cuts += 1
                hh *= 0.5
                n_hist = 0
                mem = fresh_memory()
            # only a cut lowers the step the next one starts from: a step shortened to land
            # on the grid (after a lock split one) is no sign of trouble
            h_ok = hh if hh < h else max(h_ok, hh)
            h_used = hh
            e, frac, bracket = crossing(targets, q, qd, wk.qn, wk.qdn, hh)
            event = -1
            if e >= 0:
                # locate it: trial steps from the same start, of lengths in [0, b]
                _keep(wk, False)
                j = targets.joint[e]
                d = targets.direction[e]
                tl = targets.angle[e]
                a = 0.0
                fa = d * (q[j] - tl)
                x = bracket * hh
                b = fb = 0.0
                side = 0
                located = False
                grazing = False
                for trial in range(LOCATE_MAX_TRIALS + 1):
                    st = _step(system, perm, arrow, wk, lr, fresh_memory(), t, q, qd, qdd, aux, x, wk.no_guess, True,
                               p)
                    mem = st.memory
                    n_it += st.iterations
                    n_fa += st.factorizations
                    n_loc += 1
                    if st.status != CONVERGED:
                        return Outcome(k, t, rows, LOCATE_FAILED, e, 0, h_ok, mem,
                                       StepCounts(n_it, n_fa, n_st, n_cut, n_loc), x, 0, st.status, st.iterations,
                                       st.residual_norm, st.increment_norm)
                    fx = d * (wk.qn[j] - tl)
                    if abs(fx) <= p.lock_tol:
                        located = True
                        h_used = x
                        break
                    if trial == 0:  # the bracket
                        if fx < 0.0:
                            grazing = True  # a grazing candidate that does not reach the lock angle
                            break
                        b, fb = x, fx
                        x = frac * hh
                        if not a < x < b:
                            x = 0.5 * (a + b)
                        continue
                    if fx < 0.0:
                        a, fa = x, fx
                        if side == -1:
                            fb *= 0.5
                        side = -1
                    else:
                        b, fb = x, fx
                        if side == 1:
                            fa *= 0.5
                        side = 1
                    x = illinois_next(a, fa, b, fb)
                if grazing:
                    _keep(wk, True)
                elif not located:
                    return Outcome(k, t, rows, LOCATE_FAILED, e, 0, h_ok, mem,
                                   StepCounts(n_it, n_fa, n_st, n_cut, n_loc), x, 0, CONVERGED, 0, 0.0, 0.0)
                else:
                    event = e
            if ordinary and hh == h and event < 0:
                for r in range(nq):
                    hist[n_hist % 3, r] = aux[r]  # aux before the step
                n_hist += 1
            else:
                n_hist = 0
                mem = fresh_memory()
            _accept(system, wk, q, qd, qdd, aux, tally)
            n_st += 1
            t = t + h_used
            if event >= 0:
                return Outcome(k, t, rows, EVENT, event, 0, h_ok, mem, StepCounts(n_it, n_fa, n_st, n_cut, n_loc),
                               h_used, 0, 0, 0, 0.0, 0.0)
        if record:
            out_t[rows] = t
            for r in range(nq):
                out_q[rows, r] = q[r]
                out_qd[rows, r] = qd[r]
            for f in range(out_w.shape[1]):
                out_w[rows, f] = tally.flows[f]
            rows += 1
    return Outcome(k1 + 1, t, rows, OK, -1, n_hist, h_ok, mem, StepCounts(n_it, n_fa, n_st, n_cut, n_loc), 0.0, 0, 0,
                   0, 0.0, 0.0)


#: :func:`advance` as plain Python with the numpy evaluation: the numpy backend's loop
advance_numpy = interpreted(advance, NUMPY_EVALUATION)
load_quickly(advance)


class FreeSetStructure(NamedTuple):
    """What a set of free coordinates (in arrowhead order) fixes for :func:`new_workspace`,
    kept per free set by :class:`Stepper`."""

    leftover: np.ndarray  # :func:`.ordering.arrow_leftover`
    lowrank: LowRank | None  # :func:`.ordering.lowrank_structure`


def free_set_structure(lay, perm: np.ndarray, arrow: Arrow) -> FreeSetStructure:
    """The :class:`FreeSetStructure` of the free coordinates ``perm`` (arrowhead order ``arrow``)."""
    return FreeSetStructure(leftover=arrow_leftover(lay, perm, arrow), lowrank=lowrank_structure(lay, perm, arrow))


def new_workspace(lay, perm: np.ndarray, arrow: Arrow, structure: FreeSetStructure | None = None) -> LoopWorkspace:
    """Work arrays of :func:`advance` for the free coordinates ``perm`` in arrowhead order
    (structure ``arrow``; ``A`` zeroed). ``structure``: :func:`free_set_structure` of
    ``perm`` if known."""
    st = free_set_structure(lay, perm, arrow) if structure is None else structure
    lr = st.lowrank
    nq = lay.B.shape[1]
    nf = perm.size
    ws = NewtonWorkspace(R=np.empty(nq), A=np.zeros((nq, nq)), Rf=np.empty(nf), Af=np.empty((nf, nf)),
                         factors=new_factors(nf, arrow.n_int), scratch=new_scratch(lay), x=np.empty(nf),
                         q_base=np.empty(nq), v_base=np.empty(nq), dx=np.empty(nf),
                         leftover=st.leftover)
    return _loop_workspace(ws, nq, lr)


def reference_workspace(nq: int, perm: np.ndarray) -> LoopWorkspace:
    """Work arrays of :func:`advance` on the numpy backend (the evaluation's are made by
    it: :mod:`.evaluation`), for the free coordinates ``perm``."""
    nf = perm.size
    ws = NewtonWorkspace(R=None, A=None, Rf=np.empty(nf), Af=None, factors=DenseFactors(), scratch=None,
                         x=np.empty(nf),
                         q_base=np.empty(nq), v_base=np.empty(nq), dx=np.empty(nf), leftover=None)
    return _loop_workspace(ws, nq, None)


def _loop_workspace(ws: NewtonWorkspace, nq: int, lowrank: LowRank | None) -> LoopWorkspace:
    """The :class:`LoopWorkspace` around the Newton step's work arrays ``ws``."""
    return LoopWorkspace(newton=ws, hist=np.zeros((3, nq)), guess=np.empty(nq), no_guess=np.empty(0),
                         qn=np.empty(nq), qdn=np.zeros(nq), qddn=np.zeros(nq), auxn=np.zeros(nq),
                         kept=np.zeros((4, nq)), lowrank=lowrank)
