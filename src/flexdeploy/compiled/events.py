"""Events inside a step: detection of a crossing and its location in time.

An event target is a joint ``j``, an angle and a direction ``d``: the event happens when
``g = d (theta_j - angle)`` rises to 0 (a lock angle reached rising, docs/theory.md
§Locking; a compliant latch's contact entered or left, :mod:`flexdeploy.hinges`). After every
step :func:`crossing` looks for the earliest such instant within it among the targets: a
sign change of ``g``, or a grazing double crossing (the cubic Hermite interpolant of
``theta_j`` through the end values and rates rises above 0). :func:`.loop.advance` then
locates it (Illinois regula falsi on the step length, each trial a whole step from the same
start) until ``|theta_j - angle| <= tol``: event times are not quantized to the step.

Written once, in the subset of Python that numba compiles; the numpy backend runs the same
code interpreted (:func:`flexdeploy.interpreted.interpreted`).
"""

from __future__ import annotations

from numba import njit

# On [0, 1] a cubic Hermite interpolant with end values g0, g1 and end slopes d0, d1 (per
# unit step) stays below max(g0, g1) + 4/27 (|d0| + |d1|) (the end-value weights are in
# [0, 1] and sum to 1, the slope weights are at most 4/27 in magnitude): with a bound a bit
# above 4/27, a step whose bound is negative for every joint cannot cross, and the scan of
# the interpolant is skipped.
HERMITE_SLOPE_BOUND = 0.15
#: points of the scan of the interpolant over a step (65: the step in 64 intervals)
SCAN_POINTS = 65


@njit(cache=True, inline="always")
def hermite(g0, g1, d0, d1, s):
    """Cubic Hermite on [0, 1] with values ``g0, g1`` and slopes ``d0, d1`` (per unit s), at s."""
    s2 = s * s
    s3 = s2 * s
    return (2.0 * s3 - 3.0 * s2 + 1.0) * g0 + (s3 - 2.0 * s2 + s) * d0 + (-2.0 * s3 + 3.0 * s2) * g1 \
        + (s3 - s2) * d1


@njit(cache=True, inline="always")
def crossing(targets, q, qd, qn, qdn, h):
    """The earliest crossing in the step ``(q, qd) -> (qn, qdn)`` of length ``h`` among the
    event targets (:class:`.loop.EventTargets`): ``(target, fraction, bracket)`` with
    ``fraction`` the estimated crossing instant and ``bracket`` a fraction of the step at
    which ``g >= 0`` is expected (1 for a sign change; the interpolant's peak for a grazing
    candidate), or target -1."""
    best = -1
    best_frac = 2.0
    best_bracket = 1.0
    last = SCAN_POINTS - 1
    for e in range(targets.joint.size):
        j = targets.joint[e]
        d = targets.direction[e]
        g0 = d * (q[j] - targets.angle[e])
        g1 = d * (qn[j] - targets.angle[e])
        d0 = d * qd[j] * h
        d1 = d * qdn[j] * h
        if max(g0, g1) + HERMITE_SLOPE_BOUND * (abs(d0) + abs(d1)) < 0.0 or g0 >= 0.0:
            continue  # (g0 >= 0: at or beyond the angle already, the event would have happened)
        first = -1
        g_prev = g0
        g_first_prev = g0
        peak = -1.0e300
        k_peak = 0
        for k in range(1, SCAN_POINTS):
            gk = g1 if k == last else hermite(g0, g1, d0, d1, k / last)
            if gk >= 0.0 and first < 0:
                first = k
                g_first_prev = g_prev
                g_first = gk
            if gk > peak:
                peak = gk
                k_peak = k
            g_prev = gk
        if first < 0:
            continue
        # linear interpolation of g between the scan points around its first zero
        s0 = (first - 1) / last
        frac = s0 + (0.0 - g_first_prev) * ((first / last - s0) / (g_first - g_first_prev))
        bracket = 1.0 if g1 >= 0.0 else k_peak / last
        if frac < best_frac:
            best = e
            best_frac = frac
            best_bracket = bracket
    return best, best_frac, best_bracket


@njit(cache=True, inline="always")
def illinois_next(a, fa, b, fb):
    """The next trial of the Illinois regula falsi on ``[a, b]`` (``fa < 0 <= fb``): the
    secant root, or the middle if that falls outside."""
    x = (a * fb - b * fa) / (fb - fa)
    if not a < x < b:
        x = 0.5 * (a + b)
    return x
