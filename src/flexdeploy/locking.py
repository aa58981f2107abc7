"""Latch events: detection, location in time, and the plastic momentum balance.

A joint ``j`` with a lock angle locks when ``g_j = d_j (theta_j - theta_lock_j)`` reaches 0
from below, ``d_j = +-1`` being the side its lock angle lies on as seen from its initial
angle. Detection looks at each accepted step: a sign change of ``g_j``, or a grazing
double crossing inside the step (the cubic Hermite interpolant of ``theta_j`` through the
end values and rates rises above 0). Location shortens the step (Illinois regula falsi on
the step length, each trial a full implicit step from the same start) until
``|theta_j - theta_lock| <= tol``: lock times are not quantized to the step.

The latch is a plastic impact (docs/theory.md §Locking): ``q`` is continuous and
``M(q) dqd = G^T lambda`` with ``G = e_j`` restricted to the coordinates still free,
``lambda`` chosen so that ``qd_j^+ = 0``. ``lambda`` is the angular impulse the latch
carries [N m s]; the kinetic energy lost is ``0.5 dqd^T M dqd``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .integrate import NewtonStatus, StepState

# On [0, 1] a cubic Hermite interpolant with end values g0, g1 and end slopes d0, d1 (per
# unit step) stays below max(g0, g1) + 4/27 (|d0| + |d1|): a bound a bit above 4/27 lets a
# step whose bound is negative skip the crossing search (simulate and the compiled loop).
HERMITE_SLOPE_BOUND = 0.15


@dataclass(frozen=True)
class Crossing:
    joint: int  # 0-based
    fraction: float  # estimated crossing instant as a fraction of the step
    bracket_fraction: float  # a fraction at which g >= 0 is expected


def _hermite(g0, g1, d0, d1, s):
    """Cubic Hermite on [0, 1] with values g0, g1 and slopes d0, d1 (per unit s)."""
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * g0 + h10 * d0 + h01 * g1 + h11 * d1


def find_crossing(s0: StepState, s1: StepState, joints: np.ndarray, theta_lock: np.ndarray,
                  direction: np.ndarray) -> Crossing | None:
    """Earliest lock crossing in the step ``s0 -> s1`` among ``joints`` (0-based), or None."""
    h = s1.t - s0.t
    best: Crossing | None = None
    grid = np.linspace(0.0, 1.0, 65)
    for j in joints:
        d = direction[j]
        g0 = d * (s0.q[j] - theta_lock[j])
        g1 = d * (s1.q[j] - theta_lock[j])
        if g0 >= 0.0:
            continue  # cannot happen for a free joint (it would have locked), kept for safety
        gv = _hermite(g0, g1, d * s0.qd[j] * h, d * s1.qd[j] * h, grid)
        if g1 >= 0.0:
            k = int(np.argmax(gv >= 0.0))
            frac = float(np.interp(0.0, [gv[k - 1], gv[k]], [grid[k - 1], grid[k]])) if k > 0 else 1.0
            cand = Crossing(int(j), frac, 1.0)
        elif gv.max() > 0.0:
            k = int(np.argmax(gv >= 0.0))
            frac = float(np.interp(0.0, [gv[k - 1], gv[k]], [grid[k - 1], grid[k]]))
            cand = Crossing(int(j), frac, float(grid[int(np.argmax(gv))]))
        else:
            continue
        if best is None or cand.fraction < best.fraction:
            best = cand
    return best


def locate(step: Callable[[float], tuple[StepState, NewtonStatus]], s0: StepState, h: float,
           crossing: Crossing, theta_lock: float, direction: int, tol: float,
           max_iter: int = 60) -> tuple[StepState | None, int]:
    """Find the step length at which joint ``crossing.joint`` sits on its lock angle.

    Returns ``(state, trial_steps)``; ``state`` is None when a grazing candidate turns
    out not to reach the lock angle (no event)."""
    j = crossing.joint
    trials = 0

    def g(hh: float) -> tuple[float, StepState]:
        nonlocal trials
        trials += 1
        s, st = step(hh)
        if not st.converged:
            raise RuntimeError(f"Newton failed while locating the lock of joint {j + 1} "
                               f"(trial step {hh:.3e} s from t = {s0.t:.6f} s): {st.reason}")
        return direction * (s.q[j] - theta_lock), s

    a, fa = 0.0, direction * (s0.q[j] - theta_lock)
    b = crossing.bracket_fraction * h
    fb, sb = g(b)
    if fb < 0.0:
        return None, trials  # grazing that does not reach the stop
    if abs(fb) <= tol:
        return sb, trials
    x = crossing.fraction * h
    if not a < x < b:
        x = 0.5 * (a + b)
    side = 0
    for _ in range(max_iter):
        fx, sx = g(x)
        if abs(fx) <= tol:
            return sx, trials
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
        x = (a * fb - b * fa) / (fb - fa)
        if not a < x < b:
            x = 0.5 * (a + b)
    raise RuntimeError(f"lock of joint {j + 1} near t = {s0.t:.6f} s not located to {tol:g} rad")


@dataclass(frozen=True)
class Latch:
    qd_after: np.ndarray
    impulse: float  # generalized impulse on theta_j [N m s]
    energy_lost: float  # 0.5 dqd^T M dqd [J]


def momentum_balance(M: np.ndarray, qd: np.ndarray, free: np.ndarray, joint: int) -> Latch:
    """Plastic latch of ``joint``: ``M dqd = e_j lambda`` on the free coordinates, qd_j^+ = 0."""
    Mff = M[np.ix_(free, free)]
    k = int(np.flatnonzero(free == joint)[0])
    unit = np.zeros(free.size)
    unit[k] = 1.0
    x = np.linalg.solve(Mff, unit)
    # one step of iterative refinement: M_ff of a flexible chain is ill-conditioned (the
    # tip-section rotations carry almost no inertia), and angular momentum must balance
    # to round-off
    x += np.linalg.solve(Mff, unit - Mff @ x)
    lam = -qd[joint] / x[k]
    dv = lam * x
    out = qd.copy()
    out[free] += dv
    out[joint] = 0.0
    loss = 0.5 * float(dv @ Mff @ dv)
    return Latch(out, float(lam), loss)
