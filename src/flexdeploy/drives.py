"""Prescribed joint motion: the drives, written once for both backends.

A joint with ``drive = "prescribed"`` follows ``theta(t)`` and takes no degree of freedom of
its own; its spring, torque and damper still act, and the drive applies whatever torque on
top of them makes the joint follow (its *drive torque*, the residual of the joint's equation
of motion at the prescribed state). Two kinds (docs/theory.md §Driven joints):

* the spin-up profile (``drive_profile = "spin-up"``, rate ``Omega``, ramp ``T``)::

      theta(t) = theta(0) + (Omega/T) (t^2/2 + (T/(2 pi))^2 (cos(2 pi t/T) - 1))    t <= T
               = theta(0) + Omega (t - T/2)                                         t > T

* a table (``drive_times_s``, ``drive_angles_deg``) through which a C2 cubic spline runs
  (``scipy.interpolate.CubicSpline``, not-a-knot), evaluated here from its piecewise
  coefficients.

A drive ends when its joint latches (``JointState.driven``). :func:`drive_motion` is in the
subset of Python that numba compiles: the compiled step inlines it, the numpy backend runs
it interpreted.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

NONE, SPIN_UP, TABLE = 0, 1, 2


class Drives(NamedTuple):
    """Every joint's drive (one entry per joint; ``kind`` NONE for a free joint): the spin-up
    profile's ``theta(0)``, ``Omega`` and ``T`` [rad, rad/s, s], and a table's spline: its
    knots (``knots[j, :n_knots[j]]``, [s]) and coefficients (``coef[j, m, i]`` of ``(t -
    knots[j, i])^(3 - m)`` on interval ``i``, [rad])."""

    kind: np.ndarray  # (n,) int
    theta0: np.ndarray  # (n,)
    rate: np.ndarray  # (n,)
    ramp: np.ndarray  # (n,)
    knots: np.ndarray  # (n, K)
    coef: np.ndarray  # (n, 4, K - 1)
    n_knots: np.ndarray  # (n,) int


def drives_of(model) -> Drives:
    """The :class:`Drives` of ``model``'s joints."""
    n = len(model.joints)
    splines = {i: j.drive_spline() for i, j in enumerate(model.joints) if j.prescribed and j.drive_times_s}
    K = max([2] + [len(s.x) for s in splines.values()])
    kind = np.zeros(n, dtype=np.int64)
    theta0, rate, ramp = np.zeros(n), np.zeros(n), np.ones(n)
    knots, coef = np.zeros((n, K)), np.zeros((n, 4, K - 1))
    n_knots = np.zeros(n, dtype=np.int64)
    for i, j in enumerate(model.joints):
        if not j.prescribed:
            continue
        theta0[i] = j.theta_init
        if i in splines:
            s = splines[i]
            kind[i] = TABLE
            n_knots[i] = len(s.x)
            knots[i, :len(s.x)] = s.x
            coef[i, :, :len(s.x) - 1] = np.radians(s.c)
        else:
            kind[i] = SPIN_UP
            rate[i] = math.radians(j.drive_rate_deg_s)
            ramp[i] = j.drive_ramp_s
    return Drives(kind=kind, theta0=theta0, rate=rate, ramp=ramp, knots=knots, coef=coef, n_knots=n_knots)


@njit(cache=True, inline="always")
def drive_motion(drives, j, t):
    """``(theta, theta', theta'')`` of joint ``j``'s drive at time ``t`` [rad, rad/s, rad/s^2]."""
    if drives.kind[j] == SPIN_UP:
        w, T, th0 = drives.rate[j], drives.ramp[j], drives.theta0[j]
        if t >= T:
            return th0 + w * (t - 0.5 * T), w, 0.0
        a = 2.0 * math.pi / T
        return (th0 + w / T * (0.5 * t * t + (math.cos(a * t) - 1.0) / (a * a)),
                w / T * (t - math.sin(a * t) / a), w / T * (1.0 - math.cos(a * t)))
    # the table's spline: the interval holding t (the last one beyond its end)
    m = drives.n_knots[j]
    i = 0
    while i < m - 2 and t >= drives.knots[j, i + 1]:
        i += 1
    x = t - drives.knots[j, i]
    c0, c1, c2, c3 = drives.coef[j, 0, i], drives.coef[j, 1, i], drives.coef[j, 2, i], drives.coef[j, 3, i]
    return ((c0 * x + c1) * x + c2) * x + c3, (3.0 * c0 * x + 2.0 * c1) * x + c2, 6.0 * c0 * x + 2.0 * c1


@njit(cache=True, inline="always")
def prescribe_joints(drives, driven, t, q, qd, qdd, aux):
    """Set the coordinates of the driven joints (``driven``) to their drives' motion at ``t``
    (``aux`` = ``qdd``)."""
    for j in range(driven.size):
        if driven[j]:
            th, w, a = drive_motion(drives, j, t)
            q[j] = th
            qd[j] = w
            qdd[j] = a
            aux[j] = a


@njit(cache=True, inline="always")
def record_drive_torques(fl, driven, R, q_old, q, flows, accumulate):
    """Each driven joint's drive torque, the residual ``R`` of its equation (the torque its
    drive adds to the joint's laws to make it follow), into ``flows`` (the entries of
    :class:`flexdeploy.columns.Flows` ``fl``), and with ``accumulate`` the drives' work over
    the step from ``q_old`` to ``q`` (trapezoidal)."""
    for j in range(driven.size):
        if driven[j]:
            at = fl.drive_torque + j
            if accumulate:
                flows[fl.work_drive] += 0.5 * (flows[at] + R[j]) * (q[j] - q_old[j])
            flows[at] = R[j]


def initial_rate(joint) -> float:
    """A joint's rate at t = 0 [rad/s]: its drive's for a prescribed joint, else its own."""
    if joint.prescribed and joint.drive_times_s:
        return math.radians(float(joint.drive_spline()(0.0, 1)))
    return 0.0 if joint.prescribed else joint.omega_init
