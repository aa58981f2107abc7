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
"""

from __future__ import annotations

import numpy as np

from .base import MechanicalSystem, StepState
from .newton import NewtonStatus, newton


class GeneralizedAlpha:
    """Stepper; ``rho_inf=None`` gives plain Newmark (average acceleration)."""

    def __init__(self, rho_inf: float | None = None, x_rtol: float = 1e-10, x_atol: float = 1e-12,
                 max_iter: int = 20):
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
        scale = float(np.max(np.abs(s.q))) if s.q.size else 1.0
        tol = self.x_rtol * (scale + h * float(np.max(np.abs(s.qd), initial=0.0))) + self.x_atol
        q_base = s.q + h * s.qd + h * h * (0.5 - b) * s.aux
        v_base = s.qd + h * (1.0 - g) * s.aux
        c_a = 1.0 / (b * h * h)
        c_v = g / (b * h)
        c_qdd = (1.0 - am) / ((1.0 - af) * b * h * h)

        def unpack(qf):
            q = s.q.copy()
            q[free] = qf
            aux = np.zeros_like(s.aux)
            aux[free] = c_a * (qf - q_base[free])
            qd = np.zeros_like(s.qd)
            qd[free] = v_base[free] + h * g * aux[free]
            qdd = np.zeros_like(s.qdd)
            qdd[free] = ((1.0 - am) * aux[free] + am * s.aux[free] - af * s.qdd[free]) / (1.0 - af)
            return q, qd, qdd, aux

        def fun(qf):
            q, qd, qdd = unpack(qf)[:3]
            R, A, _ = system.residual_and_tangent(q, qd, qdd, 1.0, c_v, c_qdd, want_mass=False)
            return R[free], A[np.ix_(free, free)]

        # predictor: keep the acceleration
        aux_pred = (s.qdd[free] - am * s.aux[free]) / (1.0 - am)
        q0 = q_base[free] + h * h * b * aux_pred
        qf, status = newton(fun, q0, tol, self.max_iter)
        q, qd, qdd, aux = unpack(qf)
        return StepState(s.t + h, q, qd, qdd, aux), status
