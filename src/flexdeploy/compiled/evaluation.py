"""What the step algorithm asks of the model, behind one interface with two implementations.

The Newton step (:mod:`.newton`) and the stepping of a run (:mod:`.loop`) are written
once, in the subset of Python that numba compiles. Everything they need from the model goes
through the nine functions of this module, whose first argument is the *system*::

    newton_matrix(system, perm, arrow, ws, lr, q, qd, qdd, c_q, c_v, c_qdd) -> kind
        residual and Newton matrix at the iterate (the residual of the free coordinates
        into ws.Rf), the matrix of the free coordinates factored; what the factors hold
        (free_system.ARROW, DENSE; NO_FACTORS if singular) (c_q = c_v = 0, c_qdd = 1: the
        mass matrix, for consistent accelerations)
    newton_residual(system, perm, ws, q, qd, qdd, c_v, c_qdd)
        the residual only, into ws.Rf (the factors are kept)
    newton_solve(system, arrow, ws, lr, dx, kind)
        dx <- (the factored matrix)^-1 dx (kind: what newton_matrix returned)
    energy_flows(system, q, qd, qn, qdn, flows)
        flows += the work of the joint torques and the energy dissipated by damping over a
        step from (q, qd) to (qn, qdn), trapezoidal on the coordinate increments [J]
        (the order of flexdeploy.columns.flows)
    step_accepted(system, q)
        after an accepted step ending at q: the joints' memory advanced (friction state)
    prescribe(system, t, q, qd, qdd, aux)
        the driven joints' coordinates set to their drives' motion at t
    step_loads(system, ws, q_old, q, qd, qdd, flows, accumulate)
        each driven joint's drive torque at (q, qd, qdd) into flows (the residual of its
        equation) and the links' coefficients of geometric stiffness, and with accumulate
        the drives' work and the stiffening's over the step from q_old
    track_tips(system, q, max_tip)
        max_tip <- max(max_tip, |tip deflection of each link|) [m]
    centre_momenta(system, ws, q, qd) -> (P_x, P_y, H)
        a free base's total linear momentum and angular momentum about the centre of mass

``perm``: the free coordinates (in arrowhead order on the compiled backend), ``arrow``, ``lr``:
their block structure and low-rank arrays (None on the numpy backend), ``ws``: the
:class:`.newton.NewtonWorkspace`, ``c_q``, ``c_v``, ``c_qdd``: the Newton matrix's weights of
``dR/dq``, ``dR/dqd`` and ``dR/dqdd`` (``newton_residual`` needs only the last two: the
residual does not depend on them, but the assembly takes them).

Two implementations:

* **compiled** (``backend="numba"``): the functions of this module; the system is the
  chain's :class:`.layout.Layout` (the assembly of :mod:`.assembly`, the arrowhead
  factorization of :mod:`.free_system`), inlined into the compiled step;
* **numpy** (``backend="numpy"``): :data:`NUMPY_EVALUATION`; the system is the
  :class:`~flexdeploy.chain.Chain` (the numpy equations of :mod:`flexdeploy.chain`, a dense
  LU). :func:`flexdeploy.interpreted.interpreted` runs the step's own code as plain Python
  with these in place.

So the two backends take the same steps by the same code; only the evaluation differs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..chain import Chain
from ..drives import prescribe_joints, record_drive_torques
from ..elements.stiffening import record_stiffening_work
from ..hinges import advance_joint_state, joint_flows, loop_dissipation
from .arrowhead import gather_arrow
from .assembly import assemble, clear_pattern, runtime
from .dense_lu import lu_factor, lu_solve
from .free_system import ARROW, DENSE, NO_FACTORS, apply_free_inplace, factor_arrow, factor_dense
from .link_terms import stiffening_forms, tip_w
from .lowrank import gather_lowrank
from .numba_internals import NO_REFCOUNT
from .outputs import _point_outputs_into

# -- compiled (the system: a Layout) --------------------------------------------------------


@njit(cache=True, inline="always")
def _free_residual(lay, sc, perm, q, qd, qdd, c_v, c_qdd, R, A, Rf):
    """The residual at the current iterate, of the free coordinates ``perm`` in that order
    into ``Rf``; the factors are kept (``A`` is not touched)."""
    assemble(lay, sc, q, qd, qdd, 1.0, c_v, c_qdd, R, A, runtime(False), runtime(False), runtime(False), None)
    for a in range(perm.size):
        Rf[a] = R[perm[a]]


# inlined at its one call site (in newton.newton_step, and so into loop.advance): no library
# of its own for advance to link and optimize again (a shorter first compilation)
@njit(cache=True, **NO_REFCOUNT)
def newton_matrix(lay, perm, arrow, ws, lr, q, qd, qdd, c_q, c_v, c_qdd):
    """Residual and Newton matrix at ``(q, qd, qdd)``, the free matrix factored into
    ``ws.factors``; returns what they hold (``free_system.ARROW``, ``DENSE``, or
    ``NO_FACTORS``: singular; ``lr``: the low-rank arrays or None, see
    :func:`.free_system.factor_free`).

    ``ws.A`` is all zero between calls, so the assembly skips its reset: the matrix is
    gathered out of it with ``clear``, and the pattern entries the gather does not read
    (``ws.leftover``: those of locked coordinates) are zeroed. If the arrowhead elimination
    meets a small pivot, ``A`` is assembled again for the dense fallback, which reads every
    entry, and cleared after it (``test_newton_matrix_dense_fallback_factors_the_matrix_itself``)."""
    R, A, Rf, Af, fac, sc = ws.R, ws.A, ws.Rf, ws.Af, ws.factors, ws.scratch
    left = ws.leftover
    assemble(lay, sc, q, qd, qdd, c_q, c_v, c_qdd, R, A, runtime(True), runtime(True), runtime(lr is not None), None)
    for a in range(perm.size):
        Rf[a] = R[perm[a]]
    if lr is not None:
        gather_lowrank(A, perm, arrow, Af, lr, lay, sc, True)
    else:
        gather_arrow(A, perm, arrow, Af, True)
    for e in range(left.shape[0]):
        A[left[e, 0], left[e, 1]] = 0.0
    st = factor_arrow(Af, arrow, fac, lr)
    if st == 1:
        # the dense LU needs every entry: assembled without the low-rank form
        assemble(lay, sc, q, qd, qdd, c_q, c_v, c_qdd, R, A, runtime(True), runtime(True), runtime(False), None)
        kind = DENSE if factor_dense(A, perm, fac) else NO_FACTORS
        clear_pattern(lay, A)
    else:
        kind = ARROW if st == 0 else NO_FACTORS
    if kind != NO_FACTORS and lay.stiffening and not _woodbury_factor(Af, arrow, fac, lr, sc, perm, ws.dx, kind):
        kind = NO_FACTORS
    return kind


@njit(cache=True, inline="always")
def _woodbury_factor(Af, arrow, fac, lr, sc, perm, x, kind):
    """The geometric stiffening's coupling ``sU sV^T`` (:func:`.link_terms._stiffening`),
    outside the factored matrix's pattern, added by the Woodbury identity:
    ``(A + U V^T)^-1 = A^-1 - Y C^-1 V^T A^-1`` with ``Y = A^-1 U`` (``sc.wY``, one solve per
    column) and ``C = I + V^T Y`` (``sc.wC``, factored), both on the free coordinates
    ``perm`` (``x``: a work vector of their size; ``kind``: what ``fac`` holds). False if
    ``C`` is singular."""
    U, V, Y, Vp, C, piv = sc.sU, sc.sV, sc.wY, sc.wV, sc.wC, sc.wpiv
    m = U.shape[1]
    nf = perm.size
    for c in range(m):
        for a in range(nf):
            x[a] = U[perm[a], c]
            Vp[a, c] = V[perm[a], c]
        apply_free_inplace(Af, arrow, fac, x, lr, kind)
        for a in range(nf):
            Y[a, c] = x[a]
    for c in range(m):
        for d in range(m):
            s = 1.0 if c == d else 0.0
            for a in range(nf):
                s += Vp[a, c] * Y[a, d]
            C[c, d] = s
    return lu_factor(C, piv)


@njit(cache=True, inline="always")
def newton_residual(lay, perm, ws, q, qd, qdd, c_v, c_qdd):
    """The residual at ``(q, qd, qdd)`` of the free coordinates into ``ws.Rf``."""
    _free_residual(lay, ws.scratch, perm, q, qd, qdd, c_v, c_qdd, ws.R, ws.A, ws.Rf)


@njit(cache=True, **NO_REFCOUNT)
def newton_solve(lay, arrow, ws, lr, dx, kind):
    """Overwrite ``dx`` with the solution of the factored matrix's system (``kind``: what
    :func:`newton_matrix` returned; with geometric stiffening, its Woodbury correction:
    :func:`_woodbury_factor`)."""
    apply_free_inplace(ws.Af, arrow, ws.factors, dx, lr, kind)
    if lay.stiffening:
        sc = ws.scratch
        Y, Vp, t = sc.wY, sc.wV, sc.wt
        m = t.size
        for c in range(m):
            s = 0.0
            for a in range(dx.size):
                s += Vp[a, c] * dx[a]
            t[c] = s
        lu_solve(sc.wC, sc.wpiv, t)
        for a in range(dx.size):
            s = 0.0
            for c in range(m):
                s += Y[a, c] * t[c]
            dx[a] -= s


@njit(cache=True, inline="always")
def energy_flows(lay, q, qd, qn, qdn, flows):
    """Add the work of the joint torques and the energy dissipated by damping over the step
    from ``(q, qd)`` to ``(qn, qdn)`` to ``flows`` [J] (:meth:`~flexdeploy.chain.Chain.energy_flows`)."""
    laws, js, K_ptr, K_idx, C_val, fl = lay.joints, lay.joint_state, lay.K_ptr, lay.K_idx, lay.C_val, lay.flows
    n = js.theta_start.size
    for j in range(n):
        work, hinge, latch = joint_flows(laws, js, j, q[j], qd[j], qn[j], qdn[j])
        flows[fl.work_torque] += work
        flows[fl.hinge_damped] += hinge
        flows[fl.latch + j] += latch
    flows[fl.loop_damped] += loop_dissipation(lay.loops, q, qd, qn, qdn)
    if lay.rayleigh:
        dis = 0.0
        for r in range(q.size):
            f = 0.0
            for m in range(K_ptr[r], K_ptr[r + 1]):
                f += C_val[m] * (qd[K_idx[m]] + qdn[K_idx[m]])
            dis += 0.5 * f * (qn[r] - q[r])
        flows[fl.damped] += dis


@njit(cache=True, inline="always")
def step_accepted(lay, q):
    """After an accepted step ending at ``q``: the joints' memory advanced."""
    advance_joint_state(lay.joints, lay.joint_state, q)


@njit(cache=True, inline="always")
def centre_momenta(lay, ws, q, qd):
    """``(P_x, P_y, H)``: the linear momentum and the angular momentum about the centre of
    mass at ``(q, qd)`` (a free base's; the work arrays of ``ws.scratch``)."""
    sc = ws.scratch
    _, _, hm, _ = _point_outputs_into(lay, q, qd, sc.mom_tips, sc.mom_y, sc.mom)
    mom = sc.mom
    return mom[0], mom[1], hm - (mom[2] * mom[1] - mom[3] * mom[0]) / lay.total_mass


@njit(cache=True, inline="always")
def prescribe(lay, t, q, qd, qdd, aux):
    """The driven joints' coordinates at their drives' motion at ``t``."""
    prescribe_joints(lay.drives, lay.joint_state.driven, t, q, qd, qdd, aux)


@njit(cache=True, inline="always")
def step_loads(lay, ws, q_old, q, qd, qdd, flows, accumulate):
    """At an accepted state ``(q, qd, qdd)``: each driven joint's drive torque, the residual
    of its equation (the torque its drive adds to the joint's laws to make it follow), and
    each link's coefficients of geometric stiffness into the flow vector's entries for them;
    with ``accumulate`` the drives' work and the stiffening's over the step from ``q_old``
    (trapezoidal) into its work entries (``Layout.flows``). Nothing without a driven joint
    or geometric stiffening."""
    driven = lay.joint_state.driven
    any_driven = False  # (not np.any: loading its code imports numba.np.arraymath and scipy.linalg)
    for k in range(driven.size):
        if driven[k]:
            any_driven = True
    if not any_driven and not lay.stiffening:
        return
    sc = ws.scratch
    assemble(lay, sc, q, qd, qdd, 1.0, 0.0, 0.0, ws.R, ws.A, runtime(False), runtime(False), runtime(False), None)
    if any_driven:
        record_drive_torques(lay.flows, driven, ws.R, q_old, q, flows, accumulate)
    if lay.stiffening:
        stiffening_forms(lay, q_old, sc.phi_old)
        stiffening_forms(lay, q, sc.phi_new)
        record_stiffening_work(lay.flows, sc.kg, sc.phi_old, sc.phi_new, flows, accumulate)


@njit(cache=True, inline="always")
def track_tips(lay, q, max_tip):
    """Raise ``max_tip`` to each link's ``|tip deflection|`` at ``q`` where larger."""
    for i in range(max_tip.size):
        max_tip[i] = max(max_tip[i], abs(tip_w(lay.tc, lay.tcy, i, q)))


# -- numpy (the system: a Chain) -------------------------------------------------------------


def _numpy_newton_matrix(system, perm, arrow, ws, lr, q, qd, qdd, c_q, c_v, c_qdd):
    """Residual and Newton matrix at ``(q, qd, qdd)``, the free matrix LU-factored into
    ``ws.factors`` (:class:`DenseFactors`): ``DENSE``, or ``NO_FACTORS`` if it is singular."""
    from scipy.linalg import lu_factor

    R, A, _ = system.residual_and_tangent(q, qd, qdd, c_q, c_v, c_qdd, want_mass=False)
    ws.Rf[:] = R[perm]
    lu, piv = lu_factor(A[np.ix_(perm, perm)], check_finite=False)
    ws.factors.lu, ws.factors.piv = lu, piv
    return DENSE if np.all(np.diag(lu) != 0.0) else NO_FACTORS


def _numpy_newton_residual(system, perm, ws, q, qd, qdd, c_v, c_qdd):
    """The residual at ``(q, qd, qdd)`` of the free coordinates into ``ws.Rf``."""
    ws.Rf[:] = system.residual(q, qd, qdd)[perm]


def _numpy_newton_solve(system, arrow, ws, lr, dx, kind):
    """Overwrite ``dx`` with the solution of the factored matrix's system."""
    from scipy.linalg import lu_solve

    dx[:] = lu_solve((ws.factors.lu, ws.factors.piv), dx, check_finite=False)


def _numpy_prescribe(system, t, q, qd, qdd, aux):
    """The driven joints' coordinates at their drives' motion at ``t``."""
    system.prescribe(t, q, qd, qdd, aux)


def _numpy_step_loads(system, ws, q_old, q, qd, qdd, flows, accumulate):
    """The drive torques and the stiffening's coefficients, and their work (:func:`step_loads`)."""
    system.step_loads(q_old, q, qd, qdd, flows, accumulate)


def _numpy_track_tips(system, q, max_tip):
    """Raise ``max_tip`` to each link's ``|tip deflection|`` at ``q`` where larger."""
    np.maximum(max_tip, np.abs(system.tip_deflection(q)), out=max_tip)


@dataclass
class DenseFactors:
    """The numpy backend's factors of the free Newton matrix (``scipy.linalg.lu_factor``)."""

    lu: np.ndarray | None = None
    piv: np.ndarray | None = None


#: The numpy evaluation: what :func:`flexdeploy.interpreted.interpreted` puts in place of this
#: module's functions for the numpy backend.
NUMPY_EVALUATION = {"newton_matrix": _numpy_newton_matrix, "newton_residual": _numpy_newton_residual,
                    "newton_solve": _numpy_newton_solve, "energy_flows": Chain.energy_flows,
                    "step_accepted": Chain.step_accepted, "track_tips": _numpy_track_tips,
                    "centre_momenta": Chain.centre_momenta,
                    "prescribe": _numpy_prescribe, "step_loads": _numpy_step_loads}
