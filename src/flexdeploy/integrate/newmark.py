"""Newmark and generalized-alpha time stepping with Newton-Raphson.

Generalized-alpha in the form of Arnold & Bruls (2007), which enforces the equations of
motion exactly at ``t_{n+1}`` (so events and energy bookkeeping see a true equilibrium
state) and handles a configuration-dependent mass matrix without weighting forces::

    q_{n+1}  = q_n + h qd_n + h^2 (1/2 - beta) a_n + h^2 beta a_{n+1}
    qd_{n+1} = qd_n + h (1 - gamma) a_n + h gamma a_{n+1}
    (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) qdd_{n+1} + alpha_f qdd_n
    R(q_{n+1}, qd_{n+1}, qdd_{n+1}) = 0

With ``alpha_m = alpha_f = 0`` and ``beta = 1/4, gamma = 1/2`` this is Newmark's average
acceleration rule (``a = qdd``): second order, no numerical dissipation. From ``rho_inf``
(spectral radius at infinite frequency, 1 = none, 0 = asymptotic annihilation)::

    alpha_m = (2 rho_inf - 1) / (rho_inf + 1),   alpha_f = rho_inf / (rho_inf + 1)
    gamma = 1/2 + alpha_f - alpha_m,              beta = (gamma + 1/2)^2 / 4

The unknown of Newton's method is ``q_{n+1}`` on the free coordinates; its matrix is
``dR/dq + gamma/(beta h) dR/dqd + (1 - alpha_m)/((1 - alpha_f) beta h^2) dR/dqdd``.

These formulas are written once, element by element in the subset of Python that numba
compiles (:func:`newmark_predictor`, :func:`state_from_free`, :func:`newton_weights`,
:func:`increment_tolerance`): the compiled Newton step (``flexdeploy.compiled.newton``)
runs them compiled, :meth:`GeneralizedAlpha.step` compiled (``compiled=True``) or
interpreted (:func:`flexdeploy.interpreted.interpreted`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit

from ..compiled.numba_internals import NO_REFCOUNT
from ..interpreted import interpreted
from .base import MechanicalSystem, StepState
from .newton import NewtonStatus, newton


@njit(cache=True, inline="always")
def max_abs(x):
    """``max |x|`` of a non-empty vector, without the temporary of ``np.max(np.abs(x))``
    (the compiled step allocates nothing); NaN if ``x`` holds a NaN, as ``np.max``."""
    m = 0.0
    for a in range(x.size):
        v = abs(x[a])
        if v > m:
            m = v
        elif v != v:
            return np.nan
    return m


@njit(cache=True, inline="always")
def increment_tolerance(sq, sqd, h, x_rtol, x_atol):
    """Newton's increment tolerance for a step from ``(sq, sqd)``:
    ``x_rtol (max|q| + h max|qd|) + x_atol``."""
    if sq.size == 0:
        return x_rtol + x_atol
    return x_rtol * (max_abs(sq) + h * max_abs(sqd)) + x_atol


@njit(cache=True, inline="always")
def newton_weights(h, beta, gamma, alpha_m, alpha_f):
    """``(c_v, c_qdd)``: ``d qd / d q`` and ``d qdd / d q`` of the step, the Newton matrix's
    weights of ``dR/dqd`` and ``dR/dqdd``."""
    return gamma / (beta * h), (1.0 - alpha_m) / ((1.0 - alpha_f) * beta * h * h)


@njit(cache=True, inline="always")
def newmark_predictor(sq, sqd, sqdd, saux, h, beta, gamma, alpha_m, perm, x, q_base, v_base):
    """Fill ``q_base``, ``v_base`` (all coordinates) with the known parts of ``q_{n+1}``,
    ``qd_{n+1}`` of a step from ``(sq, sqd, sqdd, saux)``, and ``x`` (the free coordinates
    ``perm``) with the predictor that keeps the acceleration; returns them."""
    c_q = h * h * (0.5 - beta)
    c_v = h * (1.0 - gamma)
    for k in range(sq.size):
        q_base[k] = sq[k] + h * sqd[k] + c_q * saux[k]
        v_base[k] = sqd[k] + c_v * saux[k]
    for a in range(perm.size):
        k = perm[a]
        aux_pred = (sqdd[k] - alpha_m * saux[k]) / (1.0 - alpha_m)
        x[a] = q_base[k] + h * h * beta * aux_pred
    return x, q_base, v_base


@njit(cache=True, **NO_REFCOUNT)
def state_from_free(xf, perm, q_base, v_base, sqdd, saux, h, beta, gamma, alpha_m, alpha_f, q, qd, qdd, aux):
    """The state at ``t + h`` from the free coordinates' values ``xf`` into ``q, qd, qdd,
    aux`` (their entries of the free coordinates ``perm``; locked ones keep theirs: ``q``
    its value, the others zero)."""
    c_a = 1.0 / (beta * h * h)
    for a in range(perm.size):
        k = perm[a]
        q[k] = xf[a]
        aux[k] = c_a * (xf[a] - q_base[k])
        qd[k] = v_base[k] + h * gamma * aux[k]
        qdd[k] = ((1.0 - alpha_m) * aux[k] + alpha_m * saux[k] - alpha_f * sqdd[k]) / (1.0 - alpha_f)


class UpdateFormulas(NamedTuple):
    """The update formulas as :meth:`GeneralizedAlpha.step` calls them."""

    increment_tolerance: Callable
    newton_weights: Callable
    newmark_predictor: Callable
    state_from_free: Callable


#: the code run by the interpreter (with the numpy backend: nothing compiled)
INTERPRETED = UpdateFormulas(increment_tolerance=interpreted(increment_tolerance),
                             newton_weights=interpreted(newton_weights),
                             newmark_predictor=interpreted(newmark_predictor),
                             state_from_free=interpreted(state_from_free))
#: with the numba backend: ``state_from_free`` (called at every evaluation of the residual)
#: compiled, which the loop compiles anyway. A GeneralizedAlpha.step of the paper case takes
#: 1.35 ms all interpreted, 0.79 so, 0.62 all compiled (a script, alternating); compiling the
#: three called once a step as well would add 0.4 s to the first run.
COMPILED = INTERPRETED._replace(state_from_free=state_from_free)


class GeneralizedAlpha:
    """Stepper; ``rho_inf=None`` gives plain Newmark (average acceleration); ``compiled``:
    run the update formulas compiled (the same numbers as interpreted)."""

    def __init__(self, rho_inf: float | None = None, x_rtol: float = 1e-10, x_atol: float = 1e-12,
                 max_iter: int = 20, compiled: bool = False):
        if rho_inf is None:
            self.alpha_m = self.alpha_f = 0.0
            self.gamma, self.beta = 0.5, 0.25
        else:
            self.alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
            self.alpha_f = rho_inf / (rho_inf + 1.0)
            self.gamma = 0.5 + self.alpha_f - self.alpha_m
            self.beta = 0.25 * (self.gamma + 0.5) ** 2
        self.x_rtol = x_rtol
        self.x_atol = x_atol
        self.max_iter = max_iter
        self.formulas = COMPILED if compiled else INTERPRETED

    def _accelerations(self, system: MechanicalSystem, q, qd, free) -> np.ndarray:
        """Solve ``M_ff qdd_f = -R(q, qd, 0)_f`` (R is affine in qdd)."""
        qdd = np.zeros_like(q)
        if free.size == 0:
            return qdd
        R, _, M = system.residual_and_tangent(q, qd, qdd, 0.0, 0.0, 1.0)
        qdd[free] = np.linalg.solve(M[np.ix_(free, free)], -R[free])
        return qdd

    def start(self, system: MechanicalSystem, t: float, q, qd, free) -> StepState:
        qd = qd.copy()
        locked = np.setdiff1d(np.arange(q.size), free)
        qd[locked] = 0.0
        qdd = self._accelerations(system, q, qd, free)
        return StepState(t, q.copy(), qd, qdd, qdd.copy())

    def restart(self, system: MechanicalSystem, state: StepState, free) -> StepState:
        return self.start(system, state.t, state.q, state.qd, free)

    def step(self, system: MechanicalSystem, s: StepState, h: float, free
             ) -> tuple[StepState, NewtonStatus]:
        b, g, am, af = self.beta, self.gamma, self.alpha_m, self.alpha_f
        nq, f = s.q.size, self.formulas
        tol = f.increment_tolerance(s.q, s.qd, h, self.x_rtol, self.x_atol)
        c_v, c_qdd = f.newton_weights(h, b, g, am, af)
        # the predictor keeps the acceleration
        q0, q_base, v_base = f.newmark_predictor(s.q, s.qd, s.qdd, s.aux, h, b, g, am, free, np.empty(free.size),
                                                 np.empty(nq), np.empty(nq))

        def unpack(qf):
            q, qd, qdd, aux = s.q.copy(), np.zeros(nq), np.zeros(nq), np.zeros(nq)
            f.state_from_free(qf, free, q_base, v_base, s.qdd, s.aux, h, b, g, am, af, q, qd, qdd, aux)
            return q, qd, qdd, aux

        def fun(qf):
            q, qd, qdd = unpack(qf)[:3]
            R, A, _ = system.residual_and_tangent(q, qd, qdd, 1.0, c_v, c_qdd, want_mass=False)
            return R[free], A[np.ix_(free, free)]

        qf, status = newton(fun, q0, tol, self.max_iter)
        q, qd, qdd, aux = unpack(qf)
        return StepState(s.t + h, q, qd, qdd, aux), status
