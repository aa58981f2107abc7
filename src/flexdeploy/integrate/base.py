"""Rules for systems and steppers.

A *system* is anything with the two methods of :class:`MechanicalSystem`; it describes
``R(q, qd, qdd) = 0`` (second-order equations of motion with a configuration-dependent
mass matrix). A *stepper* advances a :class:`StepState` over a step ``h`` with only the
coordinates listed in ``free`` unknown (the others - locked joints - keep their value
with zero rate). To add a method, subclass nothing: provide

* ``start(system, t, q, qd, free) -> StepState`` - consistent initial accelerations;
* ``step(system, state, h, free) -> (StepState, NewtonStatus)`` - never raises on
  non-convergence, returns the status instead; the caller cuts the step;
* ``restart(system, state, free) -> StepState`` - after a velocity jump (an impact), drop
  any history (e.g. generalized-alpha's auxiliary accelerations) and recompute accelerations.

Steppers must be second-order accurate and end a step exactly at ``t + h`` for any ``h``,
so that events can be located by shortening the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class MechanicalSystem(Protocol):
    def residual(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray: ...

    def residual_and_tangent(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                             c_q: float, c_qd: float, c_qdd: float, want_mass: bool = True
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(R, c_q dR/dq + c_qd dR/dqd + c_qdd dR/dqdd, M)``; ``M`` may be None without
        ``want_mass``."""
        ...


@dataclass(frozen=True)
class StepState:
    """State at one instant: time [s], coordinates, rates, accelerations and the stepper's
    auxiliary acceleration ``aux`` (generalized-alpha's ``a``; equal to ``qdd`` for Newmark)."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    aux: np.ndarray
