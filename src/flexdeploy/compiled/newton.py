"""One Newton step (:func:`newton_step`), every step of a run, on the update formulas and
the increment tolerance of :mod:`flexdeploy.integrate.newmark`.

Written once for both backends: the model is reached only through :mod:`.evaluation`. On
the numba backend it runs compiled inside :func:`.loop.advance`, on the numpy backend
interpreted with the numpy evaluation (:func:`flexdeploy.interpreted.interpreted`).

Two things are its own (neither moves the converged state beyond far below the Newton
tolerance; tests/test_compiled_loop.py, tests/test_regression.py):

* **predictor**: ``aux_(n+1) = 2 aux_(n-1) - aux_(n-3)``, a linear extrapolation over every
  other step. Under the undamped Newmark rule the unresolved high modes of a flexible chain
  alternate in sign from step to step (theta_2, measured from link 1's tip section, carries
  accelerations of about 1e7 rad/s^2 that flip every step), so keeping the acceleration is
  the worst guess; this one follows the smooth and the alternating part (10-24 times smaller
  predictor errors on the paper case);
* **Newton matrix** (``solver.newton_matrix``): with ``"fresh"`` (default) the matrix is
  evaluated at the predictor and then at every iterate, except that the solve after a
  contraction ``theta <= THETA_CHORD`` (Newton's quadratic regime) reuses the factors: one
  factorization per step and 2-3 solves where the predictor is good. Where it is not (a step
  that needed more than three solves or a second factorization), the next ``B_PAUSE`` steps
  start instead from the previous step's factors, whose first increment is never the accepted
  one. ``"reuse"`` keeps the factors across steps while they contract by ``THETA_MAX``
  (modified Newton): fewer factorizations, but errors of up to ``KAPPA`` times the tolerance
  in q per step, which Newmark's ``qd = v_base + gamma / (beta h) (q - q_base)`` turns into
  ``2 / h`` larger errors in the rates, of one sign step after step; it is opt-in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..integrate.newmark import increment_tolerance, max_abs, newmark_predictor, newton_weights, state_from_free
from .evaluation import newton_matrix, newton_residual, newton_solve
from .free_system import NO_FACTORS, Factors
from .layout import Scratch
from .numba_internals import NO_REFCOUNT

THETA_MAX = 0.03  # reuse: refactor when an iteration contracts the increment by less than this


THETA_CHORD = 1e-2  # fresh: keep the factors after an iteration that contracted this strongly


KAPPA = 1e-3  # an increment from an older matrix: the error left must be below KAPPA tol


B_PAUSE = 32  # fresh: steps to start from the previous factors after one the predictor served badly


MAX_BACKTRACKS = 8  # halvings of a damped Newton increment (where a fresh matrix did not contract)

#: why :func:`newton_step` stopped (``NewtonOutcome.status``)
CONVERGED, MAX_ITER, DIVERGED, NONFINITE, SINGULAR = 0, 1, 2, 3, 4
#: the names of the statuses, for messages
STATUS_NAMES = ("converged", "max_iter", "diverged", "nonfinite", "singular")


class NewtonMemory(NamedTuple):
    """What a Newton step leaves to the next one (:func:`newton_step` takes and returns it):
    what the workspace's factors hold (``free_system.ARROW`` or ``DENSE``; ``NO_FACTORS``:
    none of this run, the next step evaluates the matrix), the step length they were
    evaluated for, and the steps left of a pause (``B_PAUSE``) that start from them."""

    factors: int
    factors_h: float
    pause_steps: int


@njit(cache=True, inline="always")
def fresh_memory():
    """The :class:`NewtonMemory` of a step that starts afresh: its matrix at the predictor
    (no kept factors, no pause)."""
    return NewtonMemory(NO_FACTORS, 0.0, 0)


class NewtonOutcome(NamedTuple):
    """What :func:`newton_step` returns: ``status`` (``CONVERGED`` or why it gave up), the
    linear solves and factorizations it took, the max-norms of the last residual and
    increment (of the free coordinates), and the :class:`NewtonMemory` for the next step."""

    status: int
    iterations: int
    factorizations: int
    residual_norm: float
    increment_norm: float
    memory: NewtonMemory


# inlined into its one caller, loop.advance: compiled once there instead of as a library of
# its own that advance links and optimizes again (a shorter first compilation)
@njit(cache=True, inline="always", **NO_REFCOUNT)
def newton_step(system, perm, arrow, ws, lr, memory, sq, sqd, sqdd, saux, aux_guess, h, beta, gamma, alpha_m,
                alpha_f, x_rtol, x_atol, max_iter, reuse, theta_max, theta_chord, kappa, careful, by_estimate, q, qd,
                qdd, aux):
    """One generalized-alpha step from ``(sq, sqd, sqdd, saux)`` over ``h`` by Newton's
    method, the model evaluated by ``system`` (:mod:`.evaluation`), the work arrays in the
    :class:`NewtonWorkspace` ``ws`` (``lr``: the low-rank arrays or None, see
    :func:`.free_system.factor_free`), what the previous step left in ``memory``
    (:class:`NewtonMemory`); writes the new state
    into ``q, qd, qdd, aux`` (``q`` must hold ``sq``; ``qd, qdd, aux`` zero on locked
    coordinates). ``aux_guess`` (empty: none) replaces the predictor's
    acceleration.

    When the matrix is evaluated (see the module notes):

    * ``reuse = False`` (``solver.newton_matrix = "fresh"``): at the predictor, then at
      every iterate, except that after an iteration that contracted the increment by
      ``theta <= theta_chord`` (Newton's quadratic regime, or a chord step from it; the
      first increment from the predictor's own matrix counts as contracted) the next
      solve uses the same factors. A step done so that needed more than three solves or
      a second factorization starts a pause of ``B_PAUSE`` steps (``memory.pause_steps``
      counts them down) in which the first increment comes from the previous step's factors
      instead (a corrector of the predictor, never accepted as the last one), and the
      matrix is then evaluated at the corrected iterate;
    * ``reuse = True`` (``"reuse"``): only when the step length changed or an iteration
      contracted by more than ``theta_max`` (modified Newton).

    Stopping rule: ``|dx| <= tol`` (the increment is applied) and, for an increment from
    a matrix not evaluated at that iterate, ``theta |dx| <= kappa (1 - theta) tol``: the
    error left, estimated from the observed contraction ``theta``, is below ``kappa tol``
    (a first increment from a kept matrix has no observed contraction: taken as 1, it is
    never accepted). With ``by_estimate`` (``solver.newton_stop = "estimate"``) an
    increment with an observed contraction ``theta < 1`` (not in the damped iteration) is
    also accepted when the error it leaves is estimated below the tolerance itself,
    ``theta |dx| <= (1 - theta) tol``, whatever ``|dx|``: the stopping rule of the
    simplified Newton iterations of implicit Runge-Kutta codes (Hairer and Wanner, Solving
    ODEs II, IV.8).

    Where an increment from a fresh matrix does not contract (a hard step: a large step on a
    stiff nonlinearity), and from the start with ``careful`` (a step taken again after a
    failure, or without a history: see :func:`.loop.advance`), the iteration is Newton's
    with a fresh matrix at every iterate, each increment halved up to ``MAX_BACKTRACKS``
    times until the residual's 2-norm decreases; it has diverged when an increment grows
    beyond 1e3 times the first one after four iterations.

    Returns a :class:`NewtonOutcome`: converged, or why it gave up (``DIVERGED``,
    ``NONFINITE``, ``SINGULAR``, ``MAX_ITER``), and the memory for the next step."""
    Rf = ws.Rf
    x, q_base, v_base, dx = ws.x, ws.q_base, ws.v_base, ws.dx
    x_tol = increment_tolerance(sq, sqd, h, x_rtol, x_atol)
    c_v, c_qdd = newton_weights(h, beta, gamma, alpha_m, alpha_f)
    newmark_predictor(sq, sqd, sqdd, saux, h, beta, gamma, alpha_m, perm, x, q_base, v_base)
    nf = perm.size
    if aux_guess.size:
        for a in range(nf):
            x[a] = q_base[perm[a]] + h * h * beta * aux_guess[perm[a]]
    state_from_free(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
    n_fact = 0
    # fresh mode: the matrix at the predictor while that converges within one
    # factorization and three solves (it saves the corrector's residual and solve when the
    # predictor is good); after a step that did not, B_PAUSE steps from the previous
    # factors (pause: steps left)
    kind, factors_h, pause = memory.factors, memory.factors_h, memory.pause_steps
    at_predictor = not reuse and pause <= 0
    if pause > 0:
        pause -= 1
    # refactor: evaluate and factor the matrix at the current iterate before the next solve
    # (one place for it, so that the compiled evaluation is inlined here once)
    refactor = at_predictor or kind == NO_FACTORS or abs(h - factors_h) > 1e-3 * h
    fresh = False  # whether the factors are those of the current iterate
    if not refactor:
        newton_residual(system, perm, ws, q, qd, qdd, c_v, c_qdd)
    prev = np.inf
    its = 0
    dxn = np.inf
    dx_first = np.inf
    damped = careful  # Newton with a fresh matrix at every iterate and damped increments
    while True:
        if refactor:
            n_fact += 1
            kind = newton_matrix(system, perm, arrow, ws, lr, q, qd, qdd, 1.0, c_v, c_qdd)
            factors_h = h
            if kind == NO_FACTORS:
                return NewtonOutcome(SINGULAR, its, n_fact, _norm(Rf), np.inf, NewtonMemory(kind, factors_h, pause))
            fresh = True
            refactor = False
        if its >= max_iter:
            return NewtonOutcome(MAX_ITER, its, n_fact, _norm(Rf), dxn, NewtonMemory(kind, factors_h, pause))
        for a in range(nf):
            dx[a] = -Rf[a]
        newton_solve(system, arrow, ws, lr, dx, kind)
        its += 1
        dxn = max_abs(dx) if nf else 0.0
        if not np.isfinite(dxn):
            return NewtonOutcome(NONFINITE, its, n_fact, _norm(Rf), dxn, NewtonMemory(kind, factors_h, pause))
        # contraction of this iteration; unknown (taken as 1: never accepted) for a first
        # increment from a kept matrix
        theta = dxn / prev if prev < np.inf else (0.0 if fresh else 1.0)
        if (dxn <= x_tol and (fresh or theta * dxn <= kappa * (1.0 - theta) * x_tol)) or (
                by_estimate and not damped and prev < np.inf and theta < 1.0
                and theta * dxn <= (1.0 - theta) * x_tol):
            for a in range(nf):
                x[a] += dx[a]
            state_from_free(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
            if at_predictor and (its > 3 or n_fact > 1):
                pause = B_PAUSE
            return NewtonOutcome(CONVERGED, its, n_fact, _norm(Rf), dxn, NewtonMemory(kind, factors_h, pause))
        if its == 1:
            dx_first = dxn
        if dxn >= prev and not damped:
            if not fresh:
                # an old matrix that no longer contracts: evaluate it here and redo the iteration
                refactor = True
                prev = np.inf
                continue
            # a fresh matrix whose increment did not contract: from here on Newton's
            # iteration with a fresh matrix at every iterate, each increment damped by
            # halving until the residual decreases
            damped = True
        if damped:
            if its >= 4 and dxn > 1e3 * dx_first:
                return NewtonOutcome(DIVERGED, its, n_fact, _norm(Rf), dxn, NewtonMemory(kind, factors_h, pause))
            r2 = _norm2(Rf)
            s = 1.0
            for bt in range(MAX_BACKTRACKS + 1):
                for a in range(nf):
                    x[a] += s * dx[a]
                state_from_free(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd,
                                aux)
                newton_residual(system, perm, ws, q, qd, qdd, c_v, c_qdd)
                r2_new = _norm2(Rf)
                if r2_new <= r2 or bt == MAX_BACKTRACKS:  # (False for a NaN: halved)
                    break
                for a in range(nf):
                    x[a] -= 0.5 * s * dx[a]
                s *= 0.5
            refactor = True
            prev = dxn
            continue
        for a in range(nf):
            x[a] += dx[a]
        state_from_free(x, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux)
        if reuse:
            keep = theta <= theta_max or (prev == np.inf and not fresh)  # a first increment: measure it first
        else:
            # Newton's quadratic regime (a fresh matrix that contracted by theta_chord), or a
            # chord step from it that contracted as well: the next solve keeps the factors
            keep = (prev < np.inf or at_predictor) and theta <= theta_chord
        if keep:
            newton_residual(system, perm, ws, q, qd, qdd, c_v, c_qdd)
            fresh = False
        else:
            refactor = True
        prev = dxn


@njit(cache=True, inline="always")
def _norm2(x):
    """``|x|_2``."""
    s = 0.0
    for a in range(x.size):
        s += x[a] * x[a]
    return np.sqrt(s)


@njit(cache=True, inline="always")
def _norm(x):
    """``max |x|`` (0 for an empty vector)."""
    return max_abs(x) if x.size else 0.0


class NewtonWorkspace(NamedTuple):
    """The work arrays of :func:`newton_step` for ``nf`` free coordinates of ``nq``, so
    that a compiled step allocates nothing. ``R``, ``A``, ``Af``, ``scratch`` and
    ``leftover`` belong to the compiled evaluation (None on the numpy backend, whose
    ``factors`` are :class:`.evaluation.DenseFactors`)."""

    R: np.ndarray  # (nq,) residual
    A: np.ndarray  # (nq, nq) Newton matrix as assembled (zeroed at the start)
    Rf: np.ndarray  # (nf,) residual on the free coordinates, in the order of perm
    Af: np.ndarray  # (nf, nf) Newton matrix on them, then its arrowhead factors
    factors: Factors  # what they hold: the run's NewtonMemory says
    scratch: Scratch
    x: np.ndarray  # (nf,) the free coordinates' iterate
    q_base: np.ndarray  # (nq,) Newmark's predictor parts
    v_base: np.ndarray  # (nq,)
    dx: np.ndarray  # (nf,) the Newton increment
    leftover: np.ndarray  # (m, 2) int: the entries of A the gather does not read (evaluation.factor_newton_matrix)
