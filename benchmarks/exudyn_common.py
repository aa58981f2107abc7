"""Building blocks of the Exudyn peer models in ``benchmarks/`` (the ``bench`` extra).

* :func:`simulation_settings` - Exudyn's implicit solver from ``t0`` to ``t1`` at a step:
  Newmark's trapezoidal rule or generalized-alpha;
* :func:`build_exudyn` - the chain of a flexdeploy model (the paper benchmark) in Exudyn:
  ``ObjectBeamGeometricallyExact2D`` links, revolute joints, hinge springs, joint torques,
  optionally a latch on every joint with a lock angle (a rigid coordinate constraint or a
  rotational spring-damper), inactive until :func:`advance_to_lock` switches it on;
* :class:`Watch` and :func:`advance_to_lock` - phase 1 to the crossing of joint 2's lock
  angle, located by cubic Hermite interpolation, and one step from the state before the
  crossing to the located instant;
* :func:`element_end_moments` - the bending moment at both ends of every element of a link;
* small helpers: :func:`hermite_root`, :func:`hermite`, :func:`set_initial`,
  :func:`solver_counts`, :func:`tip_series`.

Sign conventions are flexdeploy's (docs/theory.md): ``theta_i`` is the rotation of link i's
root section relative to link i-1's tip section, times the joint's sense ``s_i``; a bending
moment is positive when it bends the link towards its ``+y``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

#: visualization of items that are never drawn (Exudyn requires the full dictionary)
HIDDEN_BODY = {"show": False, "drawHeight": 0.0, "color": [-1.0, -1.0, -1.0, -1.0]}
HIDDEN_CONNECTOR = {"show": False, "drawSize": -1.0, "color": [-1.0, -1.0, -1.0, -1.0]}


def hermite(s, h, y0, y1, d0, d1):
    """Cubic Hermite interpolant at ``s`` in [0, 1] of a step of length ``h``."""
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


def hermite_root(t0, t1, g0, g1, d0, d1) -> float:
    """Root (as the fraction ``s`` of the step) of the cubic Hermite interpolant of g over
    [t0, t1] (values g, slopes d), by bisection."""
    h = t1 - t0
    a, b = 0.0, 1.0
    for _ in range(80):
        m = 0.5 * (a + b)
        if (hermite(a, h, g0, g1, d0, d1) < 0) == (hermite(m, h, g0, g1, d0, d1) < 0):
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def simulation_settings(dt: float, t0: float, t1: float, rho: float | None, adaptive: bool = True,
                        full_newton: bool = False, absolute_tolerance: float | None = None,
                        initial_accelerations: bool = True):
    """Exudyn's settings from ``t0`` to ``t1`` at step ``dt``: Newmark (trapezoidal rule,
    beta 1/4, gamma 1/2) for ``rho`` None, else generalized-alpha with that spectral radius.
    ``adaptive``: Exudyn may cut the step when Newton fails (its default); ``full_newton``:
    a fresh Jacobian at every iteration instead of Exudyn's modified Newton;
    ``absolute_tolerance``: Newton's absolute residual tolerance (Exudyn's default 1e-10);
    ``initial_accelerations``: the solver computes the initial accelerations from the
    equations of motion (else it starts from the initial accelerations set in the system,
    ``SetODE2Coordinates_tt(..., configuration=Initial)``)."""
    import exudyn as exu

    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.startTime = t0
    ti.endTime = t1
    ti.numberOfSteps = max(1, int(round((t1 - t0) / dt)))
    ti.verboseMode = 0
    ti.adaptiveStep = adaptive
    if full_newton:
        ti.newton.useModifiedNewton = False
    if absolute_tolerance is not None:
        ti.newton.absoluteTolerance = absolute_tolerance
    if not initial_accelerations:
        ti.generalizedAlpha.computeInitialAccelerations = False
        ti.generalizedAlpha.resetAccelerations = False
    if rho is None:
        ti.generalizedAlpha.useNewmark = True
        ti.generalizedAlpha.newmarkBeta = 0.25
        ti.generalizedAlpha.newmarkGamma = 0.5
        ti.generalizedAlpha.spectralRadius = 1.0
    else:
        ti.generalizedAlpha.useNewmark = False
        ti.generalizedAlpha.spectralRadius = rho
    ss.solution.file.write = False
    ss.solution.file.writePeriod = 1e9
    ss.solution.sensors.writePeriod = 1e9
    ss.show.statistics = False
    ss.show.computationTime = False
    return ss


class SolverCounts(NamedTuple):
    steps: int
    newton_iterations: int
    jacobians: int


def solver_counts(mbs) -> SolverCounts:
    """Steps, Newton iterations and Jacobians of the last ``SolveDynamic(storeSolver=True)``."""
    it = mbs.sys["dynamicSolver"].it
    return SolverCounts(it.currentStepIndex, it.newtonStepsCount, it.newtonJacobiCount)


def set_initial(mbs, q, v, a=None) -> None:
    """Make ``(q, v)`` (and the accelerations ``a``) the initial state of the next ``SolveDynamic``."""
    import exudyn as exu

    mbs.systemData.SetODE2Coordinates(list(q), configuration=exu.ConfigurationType.Initial)
    mbs.systemData.SetODE2Coordinates_t(list(v), configuration=exu.ConfigurationType.Initial)
    if a is not None:
        mbs.systemData.SetODE2Coordinates_tt(list(a), configuration=exu.ConfigurationType.Initial)


@dataclass(frozen=True)
class LatchSpring:
    """A compliant latch: torque ``-k (theta - theta_L) - c theta'`` once engaged."""

    stiffness_nm_per_rad: float
    damping_nms_per_rad: float


class PeerModel(NamedTuple):
    """An assembled Exudyn chain. ``idx[i]``: the ODE2 index of (x, y, phi) of every node
    of link i, root to tip; ``elements[i]``: its beam elements, root to tip; ``latches``:
    per joint after the first with a lock angle, the latch object (None without latches);
    ``springs``: per joint, its hinge spring-damper (None without a spring)."""

    SC: object
    mbs: object
    idx: list[list[int]]
    elements: list[list[int]]
    latches: list[int]
    springs: list[int | None]


def build_exudyn(model, n_el: int, latch: str | LatchSpring | None = None,
                 latch_active: bool = False, strain_damping_s: float = 0.0) -> PeerModel:
    """The chain of ``model`` (a flexdeploy ``Model``), ``n_el`` elements per link, in its
    initial configuration (stress free). ``latch``: None, ``"rigid"`` (an
    ``ObjectConnectorCoordinate`` between the two rotation coordinates of the joint) or a
    :class:`LatchSpring` (an ``ObjectConnectorCoordinateSpringDamper`` there, at rest at the
    lock angle), on every joint after the first with a lock angle; inactive unless
    ``latch_active``. ``strain_damping_s``: viscous (Kelvin-Voigt) damping of every strain of
    the beams, that time times the stiffness (0: none, the benchmark)."""
    import exudyn as exu
    import exudyn.itemInterface as ei

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ei.ObjectGround(referencePosition=[0, 0, 0]))
    n_ground = mbs.AddNode(ei.NodePointGround(referenceCoordinates=[0, 0, 0]))
    m_ground_pos = mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=ground, localPosition=[0, 0, 0]))
    m_ground_coord = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_ground, coordinate=0))

    theta0 = [math.radians(j.initial_angle_deg) for j in model.joints]
    root = np.zeros(2)
    beta = 0.0
    nodes, elements, latches, springs = [], [], [], []
    for i, (lk, jt) in enumerate(zip(model.links, model.joints)):
        beta = beta + jt.sense * theta0[i]  # stress-free start: psi_tip = 0
        e = np.array([math.cos(beta), math.sin(beta)])
        le = lk.length_m / n_el
        A = lk.width_m * lk.thickness_m
        I = lk.width_m * lk.thickness_m**3 / 12.0
        G = lk.youngs_modulus_pa / (2.0 * (1.0 + lk.poisson_ratio))
        # reference rotation 0 for every node: its rotation coordinate is the change of
        # section rotation (includeReferenceRotations = False)
        ns = [mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[*(root + e * (k * le)), 0.0]))
              for k in range(n_el + 1)]
        elements.append([mbs.AddObject(ei.ObjectBeamGeometricallyExact2D(
            nodeNumbers=[ns[k], ns[k + 1]], length=le,
            massPerLength=lk.density_kg_m3 * A, crossSectionInertia=lk.density_kg_m3 * I,
            bendingStiffness=lk.youngs_modulus_pa * I, axialStiffness=lk.youngs_modulus_pa * A,
            shearStiffness=lk.shear_coefficient * G * A, includeReferenceRotations=False,
            bendingDamping=strain_damping_s * lk.youngs_modulus_pa * I,
            axialDamping=strain_damping_s * lk.youngs_modulus_pa * A,
            shearDamping=strain_damping_s * lk.shear_coefficient * G * A,
            visualization=HIDDEN_BODY)) for k in range(n_el)])
        if jt.rotary_inertia_kg_m2 > 0:
            mbs.AddObject(ei.ObjectRigidBody2D(nodeNumber=ns[0], mass=0.0, inertia=jt.rotary_inertia_kg_m2))
        if lk.tip_mass_kg > 0 or lk.tip_rotary_inertia_kg_m2 > 0:
            mbs.AddObject(ei.ObjectRigidBody2D(nodeNumber=ns[-1], mass=lk.tip_mass_kg,
                                               inertia=lk.tip_rotary_inertia_kg_m2))
        # joint i: position constraint, spring, torque, on the relative rotation coordinate
        m_root_pos = mbs.AddMarker(ei.MarkerNodePosition(nodeNumber=ns[0]))
        m_root_rot = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=ns[0], coordinate=2))
        if i == 0:
            m_prev_pos, m_prev_rot, ref_prev = m_ground_pos, m_ground_coord, 0.0
        else:
            tip = nodes[-1][-1]
            m_prev_pos = mbs.AddMarker(ei.MarkerNodePosition(nodeNumber=tip))
            m_prev_rot = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=tip, coordinate=2))
            ref_prev = beta - jt.sense * theta0[i]  # reference section angle of the previous tip
        mbs.AddObject(ei.ObjectJointRevolute2D(markerNumbers=[m_prev_pos, m_root_pos], visualization=HIDDEN_CONNECTOR))
        # s_i theta_i = (beta_ref + dphi_root) - (ref_prev + dphi_prev), so the relative rotation
        # coordinate dphi_root - dphi_prev = s_i (theta_i - theta_i(0)); spring 0.5 k (theta_i - theta_pre)^2
        offset = jt.sense * math.radians(jt.pre_rotation_deg) - (beta - ref_prev)
        spring = None
        if jt.spring_stiffness_nm_per_rad:
            spring = mbs.AddObject(ei.ObjectConnectorCoordinateSpringDamper(
                markerNumbers=[m_prev_rot, m_root_rot], stiffness=jt.spring_stiffness_nm_per_rad, offset=offset,
                visualization=HIDDEN_CONNECTOR))
        springs.append(spring)
        if jt.torque_nm:
            if jt.torque_model != "constant":
                raise SystemExit("exudyn peer: only torque_model = 'constant' is modelled")
            mbs.AddLoad(ei.LoadCoordinate(markerNumber=m_root_rot, load=jt.sense * jt.torque_nm))
            if i > 0:
                mbs.AddLoad(ei.LoadCoordinate(markerNumber=m_prev_rot, load=-jt.sense * jt.torque_nm))
        if latch is not None and i > 0 and jt.lock_angle_deg is not None:
            rel_lock = jt.sense * (math.radians(jt.lock_angle_deg) - theta0[i])
            if latch == "rigid":
                obj = ei.ObjectConnectorCoordinate(markerNumbers=[m_prev_rot, m_root_rot], offset=rel_lock,
                                                   activeConnector=latch_active, visualization=HIDDEN_CONNECTOR)
            else:
                obj = ei.ObjectConnectorCoordinateSpringDamper(
                    markerNumbers=[m_prev_rot, m_root_rot], stiffness=latch.stiffness_nm_per_rad,
                    damping=latch.damping_nms_per_rad, offset=rel_lock, activeConnector=latch_active,
                    visualization=HIDDEN_CONNECTOR)
            latches.append(mbs.AddObject(obj))
        nodes.append(ns)
        root = root + e * lk.length_m
    mbs.Assemble()
    idx = [[mbs.GetNodeODE2Index(n) for n in ns] for ns in nodes]
    return PeerModel(SC, mbs, idx, elements, latches, springs)


class Watch:
    """preStepUserFunction: the state after every step; stops once theta_2 crossed its lock."""

    def __init__(self, mbs, model, idx):
        self.mbs = mbs
        j = model.joints[1]
        self.s2 = float(j.sense)
        self.lock = math.radians(j.lock_angle_deg)
        self.i1 = idx[0][0] + 2
        self.i_tip1 = idx[0][-1] + 2
        self.i_root2 = idx[1][0] + 2
        self.offset2 = -math.radians(j.initial_angle_deg)  # theta_2 = s2 (dphi_r - dphi_t) + theta_2(0)
        self.t, self.q, self.v = [], [], []
        self.crossed = False
        self.counts = SolverCounts(0, 0, 0)

    def theta2(self, q):
        return self.s2 * (q[self.i_root2] - q[self.i_tip1]) - self.offset2

    def __call__(self, mbs, t):
        q = mbs.systemData.GetODE2Coordinates()
        self.t.append(mbs.systemData.GetTime())
        self.q.append(q)
        self.v.append(mbs.systemData.GetODE2Coordinates_t())
        if len(self.q) > 1 and self.theta2(q) >= self.lock:
            self.crossed = True
            return False
        return True


def phase1_results(model, idx, watch: Watch) -> dict:
    """Lock time, theta_1 at the lock, max |tip w| per link up to the step before the
    crossing, and the solver's counts, from the states ``watch`` recorded."""
    T = np.array(watch.t)
    Q = np.array(watch.q)
    V = np.array(watch.v)
    c = watch.counts
    out = {"steps": c.steps, "it_per_step": c.newton_iterations / c.steps, "jac_per_step": c.jacobians / c.steps}
    th2 = watch.s2 * (Q[:, watch.i_root2] - Q[:, watch.i_tip1]) - watch.offset2
    om2 = watch.s2 * (V[:, watch.i_root2] - V[:, watch.i_tip1])
    th1 = Q[:, watch.i1] * model.joints[0].sense + math.radians(model.joints[0].initial_angle_deg)
    om1 = V[:, watch.i1] * model.joints[0].sense
    if watch.crossed:
        k = len(T) - 1
        h = T[k] - T[k - 1]
        s = hermite_root(T[k - 1], T[k], th2[k - 1] - watch.lock, th2[k] - watch.lock, om2[k - 1], om2[k])
        out["lock_t_s"] = T[k - 1] + s * h
        out["theta1_lock_deg"] = math.degrees(hermite(s, h, th1[k - 1], th1[k], om1[k - 1], om1[k]))
        last = k - 1  # tips: step ends up to the one before the crossing (flexdeploy: up to the lock)
    else:
        out["lock_t_s"] = out["theta1_lock_deg"] = math.nan
        last = len(T) - 1
    return out | {"tips": [float(np.max(np.abs(w))) for w in tip_series(model, idx, Q[: last + 1])]}


class LockState(NamedTuple):
    """The state at the located lock instant ``t_lock_s`` (``q``, ``v``, accelerations ``a``), the results of
    phase 1 (:func:`phase1_results`), the steps taken to get there and the watch's indices."""

    t_lock_s: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    phase1: dict
    steps: int
    watch: Watch


def advance_to_lock(model, peer: PeerModel, dt: float, rho: float | None, t_max: float = 3.5,
                    **settings) -> LockState:
    """Phase 1 to the crossing of joint 2's lock angle, then one step from the state before
    the crossing to the located lock instant (the step end that a latch switches on at).
    ``settings``: further keywords of :func:`simulation_settings` for both."""
    mbs = peer.mbs
    watch = Watch(mbs, model, peer.idx)
    mbs.SetPreStepUserFunction(watch)
    mbs.SolveDynamic(simulation_settings(dt, 0.0, t_max, rho, **settings), storeSolver=True)
    watch.counts = solver_counts(mbs)
    if not watch.crossed:
        raise RuntimeError(f"exudyn: no lock within {t_max} s")
    p1 = phase1_results(model, peer.idx, watch)
    k = len(watch.t) - 1
    t_prev, t_lock = watch.t[k - 1], p1["lock_t_s"]
    set_initial(mbs, watch.q[k - 1], watch.v[k - 1])
    mbs.SetPreStepUserFunction(lambda mbs, t: True)
    mbs.SolveDynamic(simulation_settings(t_lock - t_prev, t_prev, t_lock, rho, **settings))
    q = np.array(mbs.systemData.GetODE2Coordinates())
    v = np.array(mbs.systemData.GetODE2Coordinates_t())
    a = np.array(mbs.systemData.GetODE2Coordinates_tt())
    return LockState(t_lock, q, v, a, p1, watch.counts.steps + 1, watch)


def tip_series(model, idx, Q) -> list[np.ndarray]:
    """w_i(l_i) per row of ``Q`` in the frame of link i's root section (root node position
    and rotation), as flexdeploy's ``tip_w_i_m``."""
    out = []
    beta0 = 0.0
    for i, (lk, jt) in enumerate(zip(model.links, model.joints)):
        beta0 += jt.sense * math.radians(jt.initial_angle_deg)
        r, t = idx[i][0], idx[i][-1]
        # undeformed tip minus root is l e(beta0); positions = reference + displacement
        dx = lk.length_m * math.cos(beta0) + Q[:, t] - Q[:, r]
        dy = lk.length_m * math.sin(beta0) + Q[:, t + 1] - Q[:, r + 1]
        b = beta0 + Q[:, r + 2]
        out.append(-np.sin(b) * dx + np.cos(b) * dy)
    return out


def element_end_moments(mbs, elements: list[int], length_m: float) -> np.ndarray:
    """``(n_el, 3)``: per element, the moment at its root end, its constant ``E I kappa``
    and the moment at its tip end [N m]. ``ObjectBeamGeometricallyExact2D`` evaluates its
    strains at the midpoint (one-point rule), so its curvature, and ``E I kappa``, is one
    value per element, the moment at the midpoint; the element's own equilibrium gives the
    end moments ``E I kappa +- Q h / 2`` (its nodal moments, ``Q`` its shear force, ``h``
    its length; terms of the order of the strains times ``Q h`` are left out). On a
    cantilever with a tip load they are the exact ``P (l - x)`` at every node."""
    import exudyn as exu

    h = length_m / len(elements)
    out = np.empty((len(elements), 3))
    for k, obj in enumerate(elements):
        m = mbs.GetObjectOutputBody(obj, exu.OutputVariableType.TorqueLocal, [0.0, 0.0, 0.0])[2]
        q = mbs.GetObjectOutputBody(obj, exu.OutputVariableType.ForceLocal, [0.0, 0.0, 0.0])[1]
        out[k] = (m + 0.5 * h * q, m, m - 0.5 * h * q)
    return out
