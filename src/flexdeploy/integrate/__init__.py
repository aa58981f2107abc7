"""Time integration: the Newmark / generalized-alpha scheme.

Nothing here knows about beams or joints: the scheme's update formulas act on the
coordinates of any second-order system ``R(q, qd, qdd) = 0``, with only the coordinates
listed in ``free`` unknown (:mod:`.base` states the rules; the Newton step that uses them is
``flexdeploy.compiled.newton``).
"""

from .base import StepState
from .newmark import GeneralizedAlpha

__all__ = ["GeneralizedAlpha", "StepState"]
