"""Time integration: Newton-Raphson and the Newmark / generalized-alpha stepper.

Nothing here knows about beams or joints: a stepper sees a :class:`~.base.MechanicalSystem`
(residual and tangent functions of ``(q, qd, qdd)``) and a set of free coordinates.
"""

from .base import MechanicalSystem, StepState
from .newmark import GeneralizedAlpha
from .newton import NewtonStatus, newton

__all__ = ["GeneralizedAlpha", "MechanicalSystem", "NewtonStatus", "StepState", "newton"]
