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
:func:`increment_tolerance`): the Newton step (``flexdeploy.compiled.newton``) runs them,
compiled on the numba backend and interpreted on the numpy one
(:func:`flexdeploy.interpreted.interpreted`). :class:`GeneralizedAlpha` holds the
coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..compiled.numba_internals import NO_REFCOUNT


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


@dataclass(frozen=True)
class GeneralizedAlpha:
    """The scheme's coefficients: ``rho_inf = None`` gives plain Newmark (average
    acceleration, ``alpha_m = alpha_f = 0``, ``beta = 1/4``, ``gamma = 1/2``); otherwise
    Chung-Hulbert's generalized-alpha with spectral radius ``rho_inf`` at infinite frequency."""

    alpha_m: float
    alpha_f: float
    beta: float
    gamma: float

    @classmethod
    def from_rho_inf(cls, rho_inf: float | None) -> GeneralizedAlpha:
        if rho_inf is None:
            return cls(alpha_m=0.0, alpha_f=0.0, beta=0.25, gamma=0.5)
        alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
        alpha_f = rho_inf / (rho_inf + 1.0)
        gamma = 0.5 + alpha_f - alpha_m
        return cls(alpha_m=alpha_m, alpha_f=alpha_f, beta=0.25 * (gamma + 0.5) ** 2, gamma=gamma)
