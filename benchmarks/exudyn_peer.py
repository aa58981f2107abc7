"""Side-by-side peer run: the paper case (phase 1) in flexdeploy and in Exudyn.

    pip install ".[bench]"                       # brings exudyn
    python benchmarks/exudyn_peer.py              # dt 1e-3 and 2.5e-4, median of 3 runs each
    python benchmarks/exudyn_peer.py --dt 1e-3 --repeat 5
    python benchmarks/exudyn_peer.py --phase2     # also 2 s after the latch, side by side

The Exudyn model is built from ``flexdeploy.load_model()[0]`` (the embedded Table 1
benchmark, natural configuration), element by element:

* each link: ``ObjectBeamGeometricallyExact2D`` (Timoshenko kinematics: axial, shear and
  bending; two ``NodeRigidBody2D`` per element, i.e. linear interpolation of position and
  section rotation), 8 elements per link; mass per length rho A, section inertia rho I,
  bending EI, shear k G A, axial E A (flexdeploy's beams are inextensible: no counterpart);
* joint 1: ``ObjectJointRevolute2D`` between the ground and the root node of link 1;
  joint 2: the same between the tip node of link 1 and the root node of link 2 (two nodes
  at one point), so ``theta_i`` is the rotation of link ``i``'s root section relative to
  link ``i-1``'s tip section, times the sense ``s_i``, as in flexdeploy (docs/theory.md §Kinematics);
* hinge springs: ``ObjectConnectorCoordinateSpringDamper`` on the two rotation coordinates,
  offset from the pre-rotation; joint torques: ``LoadCoordinate`` pairs (``+s_i tau`` on the
  root rotation of link ``i``, ``-s_i tau`` on the tip rotation of link ``i-1``), i.e. the
  constant generalized force ``tau`` on ``theta_i`` of Eq. (10);
* joint rotary inertias: ``ObjectRigidBody2D`` (mass 0) on the root node of the link the
  joint drives; tip masses: ``ObjectRigidBody2D`` (point mass) on the tip node;
* Z-fold from theta = (0, -180 deg): link 2 starts lying back over link 1, stress free;
* time integration: Exudyn's implicit generalized-alpha solver in its Newmark mode with
  beta = 1/4, gamma = 1/2 (trapezoidal rule, flexdeploy's default scheme), fixed step,
  the same dt as flexdeploy; default Exudyn Newton (modified Newton, relative tolerance 1e-8);
* lock: a ``preStepUserFunction`` reads the two rotation coordinates after every step,
  stops the run once ``theta_2`` has risen through 0, and the lock time / joint-1 angle are
  found by cubic Hermite interpolation of (theta, theta_dot) over the crossing step;
* ``--phase2``: also 2 s after the latch, the latch in Exudyn being an
  ``ObjectConnectorCoordinate`` between the two rotation coordinates, inactive until the
  located crossing (the run restarts from the step before it, takes one step to the lock
  time and switches the constraint on there; see :func:`run_exudyn_latched`).

Max tip deflections are ``w_i(l_i)`` in the root frame of link ``i`` (the frame of its root
section, as flexdeploy's ``tip_w_i_m``), maximised over step ends. Timing: wall time of
``SolveDynamic`` (median over repeats) divided by the steps taken; flexdeploy's is that of
``simulate`` with ``solver.stop_at_lock = true`` after one warm-up run. Not part of the test
suite (CI does not install Exudyn).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

import flexdeploy as fd
from flexdeploy import analysis


def _hermite_root(t0, t1, g0, g1, d0, d1):
    """Root in [t0, t1] of the cubic Hermite interpolant of g (values g, slopes d)."""
    h = t1 - t0

    def g(s):
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * g0 + h10 * h * d0 + h01 * g1 + h11 * h * d1

    a, b = 0.0, 1.0
    for _ in range(80):
        m = 0.5 * (a + b)
        if (g(a) < 0) == (g(m) < 0):
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def _hermite(s, h, y0, y1, d0, d1):
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


def build_exudyn(model, n_el: int, latch: bool = False):
    """``(SC, mbs, idx)``; with ``latch`` also ``latches``: per joint after the first, an
    inactive ``ObjectConnectorCoordinate`` between the two rotation coordinates (the
    latch, switched on at the located crossing by :func:`run_exudyn_latched`)."""
    import exudyn as exu
    import exudyn.itemInterface as ei

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ei.ObjectGround(referencePosition=[0, 0, 0]))
    n_ground = mbs.AddNode(ei.NodePointGround(referenceCoordinates=[0, 0, 0]))
    m_ground_pos = mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=ground, localPosition=[0, 0, 0]))
    m_ground_coord = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_ground, coordinate=0))

    links, joints = model.links, model.joints
    theta0 = [math.radians(j.initial_angle_deg) for j in joints]
    root = np.zeros(2)
    beta = 0.0
    nodes = []  # per link: list of node numbers, root to tip
    latches = []
    for i, (lk, jt) in enumerate(zip(links, joints)):
        beta = beta + jt.sense * theta0[i]  # stress-free start: psi_tip = 0
        e = np.array([math.cos(beta), math.sin(beta)])
        le = lk.length_m / n_el
        A = lk.width_m * lk.thickness_m
        I = lk.width_m * lk.thickness_m**3 / 12.0
        G = lk.youngs_modulus_pa / (2.0 * (1.0 + lk.poisson_ratio))
        ns = []
        for k in range(n_el + 1):
            p = root + e * (k * le)
            # reference rotation 0 for every node: its rotation coordinate is the change of
            # section rotation (includeReferenceRotations = False)
            ns.append(mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[p[0], p[1], 0.0])))
        for k in range(n_el):
            mbs.AddObject(ei.ObjectBeamGeometricallyExact2D(
                nodeNumbers=[ns[k], ns[k + 1]], length=le,
                massPerLength=lk.density_kg_m3 * A, crossSectionInertia=lk.density_kg_m3 * I,
                bendingStiffness=lk.youngs_modulus_pa * I, axialStiffness=lk.youngs_modulus_pa * A,
                shearStiffness=lk.shear_coefficient * G * A, includeReferenceRotations=False,
                visualization={"show": False, "drawHeight": 0.0, "color": [-1.0, -1.0, -1.0, -1.0]}))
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
        mbs.AddObject(ei.ObjectJointRevolute2D(markerNumbers=[m_prev_pos, m_root_pos],
                                               visualization={"show": False, "drawSize": -1.0,
                                                              "color": [-1.0, -1.0, -1.0, -1.0]}))
        # s_i theta_i = (beta_ref + dphi_root) - (ref_prev + dphi_prev)  =>  dphi_root - dphi_prev
        #             = s_i theta_i - (beta - ref_prev); spring 0.5 k (theta_i - theta_pre)^2
        offset = jt.sense * math.radians(jt.pre_rotation_deg) - (beta - ref_prev)
        if jt.spring_stiffness_nm_per_rad:
            mbs.AddObject(ei.ObjectConnectorCoordinateSpringDamper(
                markerNumbers=[m_prev_rot, m_root_rot], stiffness=jt.spring_stiffness_nm_per_rad, offset=offset,
                visualization={"show": False, "drawSize": -1.0, "color": [-1.0, -1.0, -1.0, -1.0]}))
        if jt.torque_nm:
            if jt.torque_model != "constant":
                raise SystemExit("exudyn_peer: only torque_model = 'constant' is modelled")
            mbs.AddLoad(ei.LoadCoordinate(markerNumber=m_root_rot, load=jt.sense * jt.torque_nm))
            if i > 0:
                mbs.AddLoad(ei.LoadCoordinate(markerNumber=m_prev_rot, load=-jt.sense * jt.torque_nm))
        if latch and i > 0:
            latches.append(mbs.AddObject(ei.ObjectConnectorCoordinate(
                markerNumbers=[m_prev_rot, m_root_rot], offset=0.0, activeConnector=False,
                visualization={"show": False, "drawSize": -1.0, "color": [-1.0, -1.0, -1.0, -1.0]})))
        nodes.append(ns)
        root = root + e * lk.length_m
    mbs.Assemble()
    # ODE2 coordinate indices (x, y, phi) of every node
    idx = [[mbs.GetNodeODE2Index(n) for n in ns] for ns in nodes]
    if latch:
        return SC, mbs, idx, latches
    return SC, mbs, idx


class _Watch:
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


def run_exudyn(model, dt: float, n_el: int, t_max: float, watch_state: bool = True, rho: float | None = None):
    """``rho`` None: Newmark trapezoidal rule; else generalized-alpha with that spectral radius.
    Exudyn's adaptive step is left on (its default): at dt 1e-3 the undamped trapezoidal rule
    needs step reductions to converge (reported as the number of steps taken)."""

    SC, mbs, idx = build_exudyn(model, n_el)
    watch = _Watch(mbs, model, idx)
    if watch_state:
        mbs.SetPreStepUserFunction(watch)
    t0 = time.perf_counter()
    mbs.SolveDynamic(_settings(dt, 0.0, t_max, rho), storeSolver=True)
    wall = time.perf_counter() - t0
    _solver_counts(mbs, watch)
    return mbs, idx, watch, wall


def _solver_counts(mbs, watch) -> None:
    """Steps, Newton iterations and Jacobians of the last ``SolveDynamic(storeSolver=True)``."""
    it = mbs.sys["dynamicSolver"].it
    watch.steps_taken, watch.newton, watch.jacobians = it.currentStepIndex, it.newtonStepsCount, it.newtonJacobiCount


def _settings(dt: float, t0: float, t1: float, rho: float | None):
    """Exudyn's simulation settings from ``t0`` to ``t1`` at step ``dt``: Newmark (trapezoidal)
    for ``rho`` None, else generalized-alpha with that spectral radius; adaptive step on."""
    import exudyn as exu

    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.startTime = t0
    ti.endTime = t1
    ti.numberOfSteps = max(1, int(round((t1 - t0) / dt)))
    ti.verboseMode = 0
    ti.adaptiveStep = True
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


class _Record:
    """preStepUserFunction: the state after every step, no stop."""

    def __init__(self):
        self.t, self.q, self.v = [], [], []

    def __call__(self, mbs, t):
        self.t.append(mbs.systemData.GetTime())
        self.q.append(mbs.systemData.GetODE2Coordinates())
        self.v.append(mbs.systemData.GetODE2Coordinates_t())
        return True


def _set_initial(mbs, q, v) -> None:
    import exudyn as exu

    mbs.systemData.SetODE2Coordinates(list(q), configuration=exu.ConfigurationType.Initial)
    mbs.systemData.SetODE2Coordinates_t(list(v), configuration=exu.ConfigurationType.Initial)


def run_exudyn_latched(model, dt: float, n_el: int, rho: float | None, after_s: float = 2.0) -> dict:
    """Phase 1 to the crossing, then the latch: restart from the step before the crossing,
    one step to the located lock time, switch on the latch constraint there (its offset the
    relative rotation reached, so that it holds the joint where it latched) and run
    ``after_s`` more. The velocity jump is left to Exudyn's index-3 solver (the constraint
    is enforced from the first step on; there is no momentum balance)."""
    SC, mbs, idx, latches = build_exudyn(model, n_el, latch=True)
    watch = _Watch(mbs, model, idx)
    mbs.SetPreStepUserFunction(watch)
    t_wall = time.perf_counter()
    mbs.SolveDynamic(_settings(dt, 0.0, 3.5, rho), storeSolver=True)
    _solver_counts(mbs, watch)
    n1 = watch.steps_taken
    if not watch.crossed:
        raise RuntimeError("exudyn: no lock within 3.5 s")
    p1 = exudyn_results(model, idx, watch)
    k = len(watch.t) - 1
    t_prev, t_lock = watch.t[k - 1], p1["lock_t_s"]
    # to the located crossing: one step from the state before it
    _set_initial(mbs, watch.q[k - 1], watch.v[k - 1])
    mbs.SetPreStepUserFunction(lambda mbs, t: True)
    mbs.SolveDynamic(_settings(t_lock - t_prev, t_prev, t_lock, rho))
    q = np.array(mbs.systemData.GetODE2Coordinates())
    v = np.array(mbs.systemData.GetODE2Coordinates_t())
    rel = q[watch.i_root2] - q[watch.i_tip1]
    mbs.SetObjectParameter(latches[0], "offset", float(rel))
    mbs.SetObjectParameter(latches[0], "activeConnector", True)
    _set_initial(mbs, q, v)
    rec = _Record()
    mbs.SetPreStepUserFunction(rec)
    mbs.SolveDynamic(_settings(dt, t_lock, t_lock + after_s, rho))
    wall = time.perf_counter() - t_wall
    T, Q = np.array(rec.t), np.array(rec.q)
    rel_after = Q[:, watch.i_root2] - Q[:, watch.i_tip1]
    th1 = Q[:, watch.i1] * model.joints[0].sense + math.radians(model.joints[0].initial_angle_deg)
    w = _exudyn_tip_series(model, idx, Q)
    vib = [analysis.vibration(T, w[i]) for i in range(len(model.links))]
    steps = n1 + 1 + len(T)
    return p1 | {"latch_hold_rad": float(np.max(np.abs(rel_after - rel))), "theta1_after_deg": math.degrees(th1[-1]),
                 "t_end": float(T[-1]), "amp": [x.amplitude for x in vib], "freq": [x.frequency_hz for x in vib],
                 "wall_s": wall, "steps": steps, "us_per_step": 1e6 * wall / steps}


def exudyn_results(model, idx, watch) -> dict:
    T = np.array(watch.t)
    Q = np.array(watch.q)
    V = np.array(watch.v)
    out = {"steps": watch.steps_taken, "it_per_step": watch.newton / watch.steps_taken,
           "jac_per_step": watch.jacobians / watch.steps_taken}
    i1 = watch.i1
    th2 = watch.s2 * (Q[:, watch.i_root2] - Q[:, watch.i_tip1]) - watch.offset2
    om2 = watch.s2 * (V[:, watch.i_root2] - V[:, watch.i_tip1])
    th1 = Q[:, i1] * model.joints[0].sense + math.radians(model.joints[0].initial_angle_deg)
    om1 = V[:, i1] * model.joints[0].sense
    if watch.crossed:
        k = len(T) - 1
        h = T[k] - T[k - 1]
        s = _hermite_root(T[k - 1], T[k], th2[k - 1] - watch.lock, th2[k] - watch.lock, om2[k - 1], om2[k])
        out["lock_t_s"] = T[k - 1] + s * h
        out["theta1_lock_deg"] = math.degrees(_hermite(s, h, th1[k - 1], th1[k], om1[k - 1], om1[k]))
        last = k - 1  # tips: step ends up to the one before the crossing (flexdeploy: up to the lock)
    else:
        out["lock_t_s"] = out["theta1_lock_deg"] = math.nan
        last = len(T) - 1
    return out | {"tips": _exudyn_tips(model, idx, Q[: last + 1])}


def _exudyn_tip_series(model, idx, Q) -> list[np.ndarray]:
    """w_i(l_i)(t) in the frame of link i's root section (root node position and rotation)."""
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


def _exudyn_tips(model, idx, Q) -> list[float]:
    """max |w_i(l_i)| over the rows of ``Q``."""
    return [float(np.max(np.abs(w))) for w in _exudyn_tip_series(model, idx, Q)]


def run_flexdeploy(dt: float, repeat: int, order: int = 3) -> dict:
    ov = [f"solver.dt_s={dt}", "solver.stop_at_lock=true", "solver.t_end_s=3.5", f"mesh.element_order={order}"]
    model, _ = fd.load_model(overrides=ov)
    fd.simulate(fd.load_model(overrides=ov + ["solver.t_end_s=5e-3"])[0])
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = fd.simulate(model)
        walls.append(time.perf_counter() - t0)
    s = r.summary
    ev = r.events[0]
    tips = s["max_abs_tip_deflection_m"]["phase_1"]
    wall = statistics.median(walls)
    return {"dofs": s["n_dof"], "steps": s["steps"], "it_per_step": s["newton_iterations_per_step"],
            "lock_t_s": ev["t_s"], "theta1_lock_deg": ev["theta_1_deg"],
            "tips": [tips["link_1"], tips["link_2"]], "wall_s": wall, "us_per_step": 1e6 * wall / s["steps"]}


def _table(cols):
    """Print the header of a side-by-side table of ``cols = [(name, result), ...]`` and
    return ``line(label, fmt, get)``, which prints one row."""
    print(f"{'':28s}" + "".join(f"{c:>20s}" for c, _ in cols))

    def line(label, fmt, get):
        print(f"{label:28s}" + "".join(f"{fmt.format(get(r)):>20s}" for _, r in cols))

    return line


def run_flexdeploy_latched(dt: float, order: int = 3, after_s: float = 2.0, rho: float | None = None) -> dict:
    """Phase 1, the latch (momentum balance) and ``after_s`` of phase 2."""
    ov = [f"solver.dt_s={dt}", "solver.t_end_s=3.5", f"mesh.element_order={order}"]
    if rho is not None:
        ov += ['solver.scheme="generalized-alpha"', f"solver.rho_inf={rho}"]
    t_lock = fd.simulate(fd.load_model(overrides=ov + ["solver.stop_at_lock=true"])[0]).events[0]["t_s"]
    model = fd.load_model(overrides=ov[:1] + ov[2:] + [f"solver.t_end_s={t_lock + after_s}"])[0]
    t0 = time.perf_counter()
    r = fd.simulate(model)
    wall = time.perf_counter() - t0
    ev = r.events[0]
    win = analysis.after_lock(r, after_s)
    vib = [analysis.vibration(r.t[win], r[f"tip_w_{i + 1}_m"][win]) for i in range(2)]
    return {"lock_t_s": ev["t_s"], "theta1_lock_deg": ev["theta_1_deg"],
            "theta1_after_deg": float(r["theta_1_deg"][-1]),
            "t_end": float(r.t[-1]), "amp": [x.amplitude for x in vib], "freq": [x.frequency_hz for x in vib],
            "lost_j": ev["energy_lost_j"], "wall_s": wall, "steps": r.summary["steps"],
            "us_per_step": 1e6 * wall / r.summary["steps"]}


def phase2(dt: float, n_el: int, rho_list) -> None:
    """Print phase 2 side by side: flexdeploy's latch (momentum balance) and Exudyn's latch
    constraint switched on at the located crossing."""
    cols = [("flexdeploy cubic", run_flexdeploy_latched(dt, 3)), ("flexdeploy linear", run_flexdeploy_latched(dt, 1))]
    cols += [(f"flexdeploy lin. g-a {rho:g}", run_flexdeploy_latched(dt, 1, rho=rho)) for rho in rho_list]
    model, _ = fd.load_model(overrides=[f"solver.dt_s={dt}"])
    for rho in [None, *rho_list]:
        name = "exudyn Newmark" if rho is None else f"exudyn gen-a {rho:g}"
        try:
            cols.append((name, run_exudyn_latched(model, dt, n_el, rho)))
        except Exception as exc:  # noqa: BLE001 - a failed peer run is reported, not fatal
            print(f"{name}: phase 2 failed: {exc}")
    print(f"\nphase 2 (2 s after the latch), dt = {dt:g} s")
    line = _table(cols)
    line("lock time s", "{:.5f}", lambda r: r["lock_t_s"])
    line("theta_1 at lock deg", "{:.3f}", lambda r: r["theta1_lock_deg"])
    line("theta_1 at lock + 2 s deg", "{:.3f}", lambda r: r["theta1_after_deg"])
    line("tip amplitude link 1 mm", "{:.2f}", lambda r: 1e3 * r["amp"][0])
    line("tip amplitude link 2 mm", "{:.2f}", lambda r: 1e3 * r["amp"][1])
    line("tip frequency link 1 Hz", "{:.3f}", lambda r: r["freq"][0])
    line("tip frequency link 2 Hz", "{:.3f}", lambda r: r["freq"][1])
    line("latch held to rad", "{:.1e}", lambda r: r.get("latch_hold_rad", 0.0))
    line("steps (phase 1 + 2)", "{}", lambda r: r["steps"])
    line("us/step (whole run)", "{:.0f}", lambda r: r["us_per_step"])
    print(flush=True)


def run_peer(dt: float, repeat: int, n_el: int, rho: float | None) -> dict:
    model, _ = fd.load_model(overrides=[f"solver.dt_s={dt}"])
    walls, walls_plain = [], []
    res = None
    for _ in range(repeat):
        mbs, idx, watch, wall = run_exudyn(model, dt, n_el, 3.5, rho=rho)
        walls.append(wall)
        res = exudyn_results(model, idx, watch)
    # the same number of steps without the Python callback: the C++ core alone
    t_stop = watch.t[-1] + dt
    for _ in range(repeat):
        _, _, w2, wall = run_exudyn(model, dt, n_el, t_stop, watch_state=False, rho=rho)
        walls_plain.append(wall)
    wall = statistics.median(walls)
    n_coord = mbs.systemData.ODE2Size() + mbs.systemData.AEsize()
    return res | {"dofs": n_coord, "ode2": mbs.systemData.ODE2Size(), "wall_s": wall,
                  "us_per_step": 1e6 * wall / res["steps"],
                  "us_per_step_plain": 1e6 * statistics.median(walls_plain) / w2.steps_taken}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, nargs="*", default=[1e-3, 2.5e-4])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--elements", type=int, default=8, help="elements per link (both codes)")
    ap.add_argument("--rho", type=float, nargs="*", default=[0.9],
                    help="also run Exudyn's generalized-alpha with these spectral radii (besides Newmark)")
    ap.add_argument("--phase2", action="store_true",
                    help="also 2 s after the latch: Exudyn's latch constraint switched on at the located crossing")
    args = ap.parse_args()
    import exudyn

    print(f"paper case phase 1 (Table 1, natural configuration), {args.elements} elements per link; "
          f"exudyn {exudyn.__version__}, flexdeploy {fd.__version__}; median of {args.repeat} run(s)")
    for dt in args.dt:
        if args.elements != 8:
            raise SystemExit("flexdeploy side uses the embedded mesh (8 elements per link)")
        fx3 = run_flexdeploy(dt, args.repeat, order=3)
        fx1 = run_flexdeploy(dt, args.repeat, order=1)
        ex = run_peer(dt, args.repeat, args.elements, None)
        cols = [("flexdeploy cubic", fx3), ("flexdeploy linear", fx1), ("exudyn Newmark", ex)]
        for rho in args.rho:
            cols.append((f"exudyn gen-a {rho:g}", run_peer(dt, args.repeat, args.elements, rho)))
        print(f"\ndt = {dt:g} s")
        line = _table(cols)
        line("coordinates", "{}", lambda r: r["dofs"])
        line("steps", "{}", lambda r: r["steps"])
        line("Newton it/step", "{:.2f}", lambda r: r["it_per_step"])
        line("lock time s", "{:.5f}", lambda r: r["lock_t_s"])
        line("theta_1 at lock deg", "{:.3f}", lambda r: r["theta1_lock_deg"])
        line("max |tip w| link 1 mm", "{:.3f}", lambda r: 1e3 * r["tips"][0])
        line("max |tip w| link 2 mm", "{:.3f}", lambda r: 1e3 * r["tips"][1])
        line("wall s", "{:.3f}", lambda r: r["wall_s"])
        line("us/step", "{:.0f}", lambda r: r["us_per_step"])
        line("us/step, no Python callback", "{:.0f}", lambda r: r.get("us_per_step_plain", r["us_per_step"]))
        line("wall s / flexdeploy cubic", "{:.2f}", lambda r: r["wall_s"] / fx3["wall_s"])
        for name, r in cols[2:]:
            print(f"ratio {name} / flexdeploy, us per step: cubic {r['us_per_step'] / fx3['us_per_step']:.2f}, "
                  f"linear {r['us_per_step'] / fx1['us_per_step']:.2f}; without the callback: "
                  f"{r['us_per_step_plain'] / fx3['us_per_step']:.2f}, "
                  f"{r['us_per_step_plain'] / fx1['us_per_step']:.2f}")
        print(flush=True)
        if args.phase2:
            phase2(dt, args.elements, args.rho)


if __name__ == "__main__":
    main()
