"""The state of a run at one instant, and the rules for a time-integration scheme.

A *scheme* advances a :class:`StepState` over a step ``h`` with only the coordinates listed
in ``free`` unknown (the others, locked joints, keep their value with zero rate). It is
given by its update formulas, written once in the subset of Python that numba compiles (see
:mod:`.newmark`), which the one Newton step of ``flexdeploy.compiled.newton`` calls:

* ``newmark_predictor``: the known parts of ``q_{n+1}``, ``qd_{n+1}`` and a predictor;
* ``state_from_free``: the state at ``t + h`` from the free coordinates' values;
* ``newton_weights``: ``d qd / d q`` and ``d qdd / d q`` of the step, the Newton matrix's
  weights of ``dR/dqd`` and ``dR/dqdd``;
* ``increment_tolerance``: when Newton's increment is small enough.

To add a scheme, provide these with its coefficients. A scheme must be second-order
accurate, enforce the equations of motion at the step's end (so that events and the energy
bookkeeping see a true equilibrium state), and end a step exactly at ``t + h`` for any
``h``, so that events can be located by shortening the step; after a velocity jump (an
impact) the run restarts it from consistent accelerations (``aux = qdd``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepState:
    """State at one instant: time [s], coordinates, rates, accelerations and the scheme's
    auxiliary acceleration ``aux`` (generalized-alpha's ``a``; equal to ``qdd`` for Newmark)."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    aux: np.ndarray
