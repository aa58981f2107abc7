"""Latch events: the plastic momentum balance, and the event records of a lock and of a
compliant latch's engagement.

A joint ``j`` with a lock angle latches when ``g_j = d_j (theta_j - theta_lock_j)`` reaches
0 from below. The stepping finds and locates that instant (:mod:`flexdeploy.compiled.events`,
inside :func:`flexdeploy.compiled.loop.advance`); this module applies the latch there. A
compliant latch (``latch = "compliant"``) engages: nothing jumps, its law switches on for
good (:mod:`flexdeploy.hinges`). A plastic one locks the joint:

The plastic latch is an impact (docs/theory.md §Locking): ``q`` is continuous and
``M(q) dqd = G^T lambda`` with ``G = e_j`` restricted to the coordinates still free,
``lambda`` chosen so that ``qd_j^+ = 0``. ``lambda`` is the angular impulse the latch
carries [N m s]; the kinetic energy lost is ``0.5 dqd^T M dqd``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .chain import Chain
from .integrate import StepState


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


def lock_event(chain: Chain, state: StepState, j: int, free: np.ndarray, theta_lock: np.ndarray,
               kind: str) -> tuple[StepState, dict, float, float]:
    """The latch of joint ``j`` (0-based) at ``state``: ``(post-event state, event record,
    kinetic energy lost, work of the drives)``. ``kind``: ``"lock"`` (a plastic latch: the
    momentum balance), ``"engage"`` (a compliant latch: nothing jumps; the caller switches
    its law on) or ``"stop"`` (the run ends here; nothing is applied).

    A driven joint (the model's prescribed joints that are not ``j`` nor in ``free``) keeps
    its rate through the impact: its drive supplies the angular impulse ``(M dqd)_d``
    (``drive_impulse_{d}_nms`` in the record, for every prescribed joint of the model) and
    does the work ``impulse * rate`` (``drive_work_j``): the kinetic energy changes by that
    work less the loss."""
    n = chain.n_links
    prescribed = [d for d, jt in enumerate(chain.model.joints) if jt.prescribed]
    q = state.q.copy()
    lock_err = float(q[j] - theta_lock[j])
    M = chain.mass_matrix(q)
    ke_before = 0.5 * float(state.qd @ M @ state.qd)
    h_before = chain.angular_momentum(q, state.qd)
    ev = {"t_s": state.t, "joint": j + 1, "kind": kind, "theta_deg": math.degrees(q[j]), "lock_error_rad": lock_err}
    for i in range(n):
        ev[f"theta_{i + 1}_deg"] = math.degrees(q[i])
    for i in range(n):
        ev[f"omega_before_{i + 1}_deg_s"] = math.degrees(state.qd[i])
    if kind != "lock":
        for i in range(n):
            ev[f"omega_after_{i + 1}_deg_s"] = math.degrees(state.qd[i])
        ev.update(kinetic_before_j=ke_before, kinetic_after_j=ke_before, energy_lost_j=0.0,
                  latch_angular_impulse_nms=0.0, angular_momentum_before_nms=h_before,
                  angular_momentum_after_nms=h_before)
        if prescribed:
            ev.update({f"drive_impulse_{d + 1}_nms": 0.0 for d in prescribed}, drive_work_j=0.0)
        return state, ev, 0.0, 0.0
    q[j] = theta_lock[j]  # within lock_tol_rad already; makes the locked angle exact
    latch = momentum_balance(M, state.qd, free, j)
    ke_after = 0.5 * float(latch.qd_after @ M @ latch.qd_after)
    for i in range(n):
        ev[f"omega_after_{i + 1}_deg_s"] = math.degrees(latch.qd_after[i])
    ev.update(kinetic_before_j=ke_before, kinetic_after_j=ke_after, energy_lost_j=latch.energy_lost,
              latch_angular_impulse_nms=latch.impulse, angular_momentum_before_nms=h_before,
              angular_momentum_after_nms=chain.angular_momentum(q, latch.qd_after))
    held = np.zeros(n, dtype=bool)
    held[prescribed] = True
    held[free[free < n]] = False
    impulse = M[:n] @ (latch.qd_after - state.qd)
    work = 0.0
    if prescribed:
        for d in prescribed:
            ev[f"drive_impulse_{d + 1}_nms"] = float(impulse[d]) if held[d] else 0.0
            work += float(impulse[d] * state.qd[d]) if held[d] else 0.0
        ev["drive_work_j"] = work
    return StepState(state.t, q, latch.qd_after, state.qdd, state.aux), ev, latch.energy_lost, work
