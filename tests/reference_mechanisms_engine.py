"""The hybrid integrator behind ``reference_mechanisms.simulate``: hinge laws, constraint
modes, events and their transitions, and the solution with its sampled quantities.

A *mode* says which joints are frozen (latched or stuck), which slide (with the sign of
their rate), which follow a drive and where each engaged compliant latch is (stop, play,
hook). Within a mode the equations are smooth and solve_ivp integrates them with dense
output; each change of mode is an event located by its root finding. Nothing from
``flexdeploy`` is imported; the dynamics object comes from ``reference_mechanisms``.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

N_ACC = 4  # accumulators before the per-joint latch dissipation: drive work, damper, friction, loop
ACC_DRIVE, ACC_DAMPER, ACC_FRICTION, ACC_LOOP = range(N_ACC)


@dataclass
class Mode:
    """Which constraints and contact states hold (joints 0-based)."""

    frozen: dict[int, float] = field(default_factory=dict)  # joint -> angle held [rad] (latched or stuck)
    stuck: set[int] = field(default_factory=set)  # held by Coulomb friction
    slide_sign: dict[int, float] = field(default_factory=dict)  # sliding Coulomb joints
    contact: dict[int, str] = field(default_factory=dict)  # engaged latch: stop | play | hook
    driving: set[int] = field(default_factory=set)

    def copy(self) -> Mode:
        return Mode(dict(self.frozen), set(self.stuck), dict(self.slide_sign), dict(self.contact), set(self.driving))


@dataclass(frozen=True)
class Event:
    """A transition: kind (lock, engage, stop, release, hook, stick, slip, reverse), joint
    (1-based), time [s], q, the generalized velocities before / after; for a plastic lock
    the energy its impact dissipated, 1/2 du^T M du [J], the generalized impulse M du on
    every coordinate (on a driven joint the drive's, on joints latched before their
    reactions), the latch's angular impulse on theta_joint [N m s] and the work of the
    drives' impulses [J] (the kinetic energy changes by drive_work_j - energy_lost_j)."""

    kind: str
    joint: int
    t_s: float
    q: np.ndarray
    u_before: np.ndarray
    u_after: np.ndarray
    energy_lost_j: float = 0.0
    impulse: np.ndarray | None = None
    latch_impulse_nms: float = 0.0
    drive_work_j: float = 0.0


class CoordinateMap:
    """q = P r + q0(t), q' = P r' + u0(t), q'' = P r'' + a0(t) for a mode."""

    def __init__(self, dyn, mode: Mode):
        th, joints = dyn.theta_index, dyn.mech.joints
        fixed: dict[int, float] = {int(th[j]): v for j, v in mode.frozen.items()}
        self.drives = [(int(th[j]), joints[j].drive) for j in sorted(mode.driving)]
        slaves = {}
        for loop in dyn.mech.cable_loops:
            if loop.stiffness_nm_per_rad is None:
                i, j = loop.joints[0] - 1, loop.joints[1] - 1
                if th[j] not in fixed:
                    slaves[int(th[j])] = (int(th[i]), loop.ratio, loop.offset(joints))
        taken = set(fixed) | {k for k, _ in self.drives} | set(slaves)
        self.free = [k for k in range(dyn.N) if k not in taken]
        col = {k: c for c, k in enumerate(self.free)}
        self.P = np.zeros((dyn.N, len(self.free)))
        self.P[self.free, range(len(self.free))] = 1.0
        self.q_fixed = np.zeros(dyn.N)
        for k, v in fixed.items():
            self.q_fixed[k] = v
        for k, (m, ratio, off) in slaves.items():
            self.P[k, col[m]] = ratio
            self.q_fixed[k] = off

    def offsets(self, t: float):
        q0, u0, a0 = self.q_fixed.copy(), np.zeros_like(self.q_fixed), np.zeros_like(self.q_fixed)
        for k, prof in self.drives:
            q0[k], u0[k], a0[k] = prof(t)
        return q0, u0, a0


class Hinges:
    """The hinge laws (springs, torques, dampers, friction, latches, finite cable loops)."""

    def __init__(self, dyn):
        js = dyn.mech.joints
        self.dyn, self.th, self.n = dyn, dyn.theta_index, dyn.n
        self.k = np.array([j.spring_stiffness_nm_per_rad for j in js])
        self.th0 = np.array([j.spring_rest_angle_rad for j in js])
        self.tau = np.array([j.torque_nm for j in js])
        self.c = np.array([j.damping_nms_per_rad for j in js])
        self.F = np.array([j.coulomb_friction_nm for j in js])
        self.loops = [lp for lp in dyn.mech.cable_loops if lp.stiffness_nm_per_rad is not None]
        self.loop_offsets = [lp.offset(js) for lp in self.loops]

    def latch_deflection(self, j: int, state: str, theta: float) -> float:
        """theta - theta_L on the stop, theta - (theta_L - b) on the hook, 0 in the play."""
        latch, lock = self.dyn.mech.joints[j].latch, self.dyn.mech.joints[j].lock_angle_rad
        return {"stop": theta - lock, "hook": theta - lock + latch.backlash_rad}.get(state, 0.0)

    def latch_torque(self, j: int, state: str, theta: float, omega: float) -> float:
        if state == "play":
            return 0.0
        latch = self.dyn.mech.joints[j].latch
        return -latch.stiffness_nm_per_rad * self.latch_deflection(j, state, theta) - latch.damping_nms_per_rad * omega

    def loop_stretch(self, loop_no: int, theta, omega):
        lp = self.loops[loop_no]
        i, j = lp.joints[0] - 1, lp.joints[1] - 1
        return (theta[j] - lp.ratio * theta[i] - self.loop_offsets[loop_no], omega[j] - lp.ratio * omega[i])

    def forces(self, mode: Mode, q, u):
        """Generalized hinge forces on q and the dissipated powers (damper, friction, loop,
        latch per joint)."""
        theta, omega = q[self.th], u[self.th]
        Qj = self.k * (self.th0 - theta) + self.tau - self.c * omega
        power = np.zeros(N_ACC + self.n)
        power[ACC_DAMPER] = np.sum(self.c * omega**2)
        for j, sgn in mode.slide_sign.items():
            Qj[j] -= self.F[j] * sgn
            power[ACC_FRICTION] += self.F[j] * sgn * omega[j]
        for j, state in mode.contact.items():
            if state != "play":
                Qj[j] += self.latch_torque(j, state, theta[j], omega[j])
                power[N_ACC + j] = self.dyn.mech.joints[j].latch.damping_nms_per_rad * omega[j] ** 2
        for no, lp in enumerate(self.loops):
            e, ed = self.loop_stretch(no, theta, omega)
            tension = lp.stiffness_nm_per_rad * e + lp.damping_nms_per_rad * ed
            Qj[lp.joints[1] - 1] -= tension
            Qj[lp.joints[0] - 1] += lp.ratio * tension
            power[ACC_LOOP] += lp.damping_nms_per_rad * ed**2
        Q = np.zeros(self.dyn.N)
        Q[self.th] = Qj
        return Q, power

    def potential(self, mode: Mode, q) -> float:
        """Springs, constant torques (-tau theta), gravity, engaged latch springs, loops [J]."""
        theta = q[self.th]
        V = 0.5 * np.sum(self.k * (self.th0 - theta) ** 2) - np.sum(self.tau * theta) + self.dyn.gravity_potential(q)
        for j, state in mode.contact.items():
            k = self.dyn.mech.joints[j].latch.stiffness_nm_per_rad
            V += 0.5 * k * self.latch_deflection(j, state, theta[j]) ** 2
        for no, lp in enumerate(self.loops):
            V += 0.5 * lp.stiffness_nm_per_rad * self.loop_stretch(no, theta, theta)[0] ** 2
        return float(V)


@dataclass
class Point:
    """Everything at one instant of a mode: q, q', q'', the constraint forces lambda = M q''
    - (Q - h), the hinge forces Q and the derivative of the accumulators."""

    q: np.ndarray
    u: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    Q: np.ndarray
    acc_rate: np.ndarray


class Segment:
    """One mode between two events, with solve_ivp's dense output."""

    def __init__(self, dyn, hinges: Hinges, mode: Mode, t0: float):
        self.dyn, self.hinges, self.mode, self.t0, self.t1 = dyn, hinges, mode, t0, t0
        self.map = CoordinateMap(dyn, mode)
        self.nr = len(self.map.free)
        self.dense = None
        self.extrema: list[tuple[int, float]] = []  # (joint, t) where a latch torque peaks

    def pack(self, u, acc, q) -> np.ndarray:
        return np.concatenate([q[self.map.free], u[self.map.free], acc])

    def config(self, t, y):
        q0, u0, a0 = self.map.offsets(t)
        return self.map.P @ y[: self.nr] + q0, self.map.P @ y[self.nr : 2 * self.nr] + u0, a0

    def point(self, t: float, y: np.ndarray) -> Point:
        dyn, P = self.dyn, self.map.P
        q, u, a0 = self.config(t, y)
        M, h = dyn.equations(q, u)
        Q, power = self.hinges.forces(self.mode, q, u)
        F = Q - h
        ar = np.linalg.solve(P.T @ M @ P, P.T @ (F - M @ a0)) if self.nr else np.zeros(0)
        a = P @ ar + a0
        lam = M @ a - F
        for k, _ in self.map.drives:
            power[ACC_DRIVE] += lam[k] * u[k]
        return Point(q, u, a, lam, Q, power)

    def rhs(self, t, y):
        p = self.point(t, y)
        return np.concatenate([y[self.nr : 2 * self.nr], p.a[self.map.free], p.acc_rate])

    def at(self, t: float) -> Point:
        return self.point(t, self.dense(t))


def _event(fun, terminal: bool, direction: float):
    fun.terminal, fun.direction = terminal, direction
    return fun


def _events(seg: Segment):
    """Event functions of a segment and their tags (kind, joint)."""
    dyn, mode, th = seg.dyn, seg.mode, seg.dyn.theta_index

    def crossing(j, ref, direction):  # theta_j - ref through 0, terminal
        return _event(lambda t, y: seg.config(t, y)[0][th[j]] - ref, True, direction)

    evs, tags = [], []
    for j, jt in enumerate(dyn.mech.joints):
        if jt.lock_angle_rad is not None and j not in mode.frozen and j not in mode.contact:
            evs.append(crossing(j, jt.lock_angle_rad, 1.0))
            tags.append(("lock", j))
    for j, state in mode.contact.items():
        latch, lock = dyn.mech.joints[j].latch, dyn.mech.joints[j].lock_angle_rad
        hook = lock - latch.backlash_rad
        if state == "play":
            evs += [crossing(j, lock, 1.0), crossing(j, hook, -1.0)]
            tags += [("stop", j), ("hook", j)]
            continue
        if latch.backlash_rad == 0.0:  # stop and hook meet at theta_L
            new = "hook" if state == "stop" else "stop"
        else:
            new = "release"
        evs.append(crossing(j, lock, -1.0) if state == "stop" else crossing(j, hook, 1.0))
        tags.append((new, j))

        def rate_of_torque(t, y, j=j, latch=latch):
            p = seg.point(t, y)
            return -latch.stiffness_nm_per_rad * p.u[th[j]] - latch.damping_nms_per_rad * p.a[th[j]]

        evs.append(_event(rate_of_torque, False, 0.0))
        tags.append(("extremum", j))
    for j, sgn in mode.slide_sign.items():
        evs.append(_event(lambda t, y, j=j, s=sgn: s * seg.config(t, y)[1][th[j]], True, -1.0))
        tags.append(("stick", j))
    for j in mode.stuck:
        F = dyn.mech.joints[j].coulomb_friction_nm
        evs.append(_event(lambda t, y, j=j, F=F: abs(seg.point(t, y).lam[th[j]]) - F, True, 1.0))
        tags.append(("slip", j))
    return evs, tags


def project(dyn, hinges, mode: Mode, t: float, q, u):
    """The admissible velocities of `mode` closest to u in the kinetic metric (plastic
    impulse: P^T M (u+ - u-) = 0)."""
    seg = Segment(dyn, hinges, mode, t)
    q0, u0, _ = seg.map.offsets(t)
    P, M = seg.map.P, dyn.mass_matrix(q)
    r = np.linalg.solve(P.T @ M @ P, P.T @ M @ (u - u0)) if seg.nr else np.zeros(0)
    return P @ r + u0


def _resolve_friction(dyn, hinges, mode: Mode, t, q, u, just_stuck, force_slip, seg_dense):
    """Release stuck joints whose holding torque exceeds F (largest excess first); returns
    the new mode, events, time, q and u. `force_slip` is a joint whose slip event fired:
    the time moves on until its holding torque exceeds F (the root is located to
    round-off, its side is not)."""
    events = []
    th = dyn.theta_index
    if force_slip is not None:
        F = dyn.mech.joints[force_slip].coulomb_friction_nm
        dt = max(abs(t), 1.0) * 1e-14
        while abs(seg_dense.at(t).lam[th[force_slip]]) <= F:
            t += dt
            dt *= 2.0
            if dt > 1e-6:
                raise RuntimeError(f"joint {force_slip + 1}: its holding torque does not exceed F after t = {t}")
        p = seg_dense.at(t)
        q, u = p.q, p.u
    released = []
    for _ in range(2 * dyn.n + 1):
        lam = Segment(dyn, hinges, mode, t).point(t, _pack_state(dyn, hinges, mode, t, q, u)).lam
        over = {j: abs(lam[th[j]]) / dyn.mech.joints[j].coulomb_friction_nm for j in mode.stuck}
        j = force_slip if force_slip in mode.stuck else max(over, key=over.get, default=None)
        if j is None or (j != force_slip and over[j] <= 1.0):
            break
        mode.stuck.discard(j)
        del mode.frozen[j]
        mode.slide_sign[j] = -float(np.sign(lam[th[j]]))
        released.append(j)
        events.append(Event("reverse" if j == just_stuck else "slip", j + 1, t, q.copy(), u.copy(), u.copy()))
    if just_stuck is not None and just_stuck in mode.stuck:
        events.insert(0, Event("stick", just_stuck + 1, t, q.copy(), u.copy(), u.copy()))
    a = Segment(dyn, hinges, mode, t).point(t, _pack_state(dyn, hinges, mode, t, q, u)).a
    for j in released:
        if mode.slide_sign[j] * a[th[j]] <= 0.0:
            raise RuntimeError(f"joint {j + 1} at t = {t} s: no consistent slip direction (set-valued friction)")
    return mode, events, t, q, u


def _pack_state(dyn, hinges, mode, t, q, u):
    seg = Segment(dyn, hinges, mode, t)
    return seg.pack(u, np.zeros(N_ACC + dyn.n), q)


def _validate(dyn) -> None:
    mech, n = dyn.mech, dyn.n
    kin_joints: list[int] = []
    for lp in mech.cable_loops:
        i, j = lp.joints
        if not (1 <= i <= n and 1 <= j <= n and i != j):
            raise ValueError(f"cable loop joints = {lp.joints}: need two different joints in 1..{n}")
        if lp.stiffness_nm_per_rad is not None and not lp.stiffness_nm_per_rad > 0:
            raise ValueError(f"cable loop stiffness_nm_per_rad = {lp.stiffness_nm_per_rad}: must be > 0")
        if lp.stiffness_nm_per_rad is None:
            kin_joints += [i, j]
            ji, jj = mech.joints[i - 1], mech.joints[j - 1]
            if abs(jj.initial_rate_rad_s - lp.ratio * ji.initial_rate_rad_s) > 1e-12 or (
                abs(jj.initial_angle_rad - lp.ratio * ji.initial_angle_rad - lp.offset(mech.joints)) > 1e-12
            ):
                raise ValueError(f"kinematic cable loop {lp.joints}: initial angles / rates violate the coupling")
    if len(set(kin_joints)) != len(kin_joints):
        raise ValueError(f"kinematic cable loops share a joint: {kin_joints}")
    for no, jt in enumerate(mech.joints, start=1):
        if jt.lock_angle_rad is not None and not jt.initial_angle_rad < jt.lock_angle_rad:
            raise ValueError(f"joint {no} initial_angle_rad {jt.initial_angle_rad}: must be below its lock angle")
        if jt.latch is not None and (jt.lock_angle_rad is None or jt.drive is not None):
            raise ValueError(f"joint {no} latch: needs a lock angle and no drive")
        if jt.coulomb_friction_nm < 0 or jt.damping_nms_per_rad < 0:
            raise ValueError(f"joint {no} coulomb_friction_nm / damping_nms_per_rad: must be >= 0")
        if jt.coulomb_friction_nm > 0 and (jt.drive is not None or no in kin_joints):
            raise ValueError(f"joint {no} coulomb_friction_nm: not with a drive or a kinematic cable loop")
        if jt.drive is not None:
            if no in kin_joints:
                raise ValueError(f"joint {no} drive: not with a kinematic cable loop")
            th, w, _ = jt.drive(0.0)
            if abs(th - jt.initial_angle_rad) > 1e-12 or abs(w - jt.initial_rate_rad_s) > 1e-12:
                raise ValueError(f"joint {no} initial angle / rate ({jt.initial_angle_rad}, {jt.initial_rate_rad_s}):"
                                 f" differ from its drive at t = 0 ({th}, {w})")


def _transition(dyn, hinges, seg: Segment, tag, t, q, u):
    """Apply an event: the new mode, its events, and t, q, u after it."""
    kind, j = tag
    mode = seg.mode.copy()
    th, jt = dyn.theta_index, dyn.mech.joints[j]
    if kind == "lock" and jt.latch is None:
        q = q.copy()
        q[th[j]] = mode.frozen[j] = jt.lock_angle_rad
        mode.driving.discard(j)
        for lp in dyn.mech.cable_loops:  # a kinematic loop latches with its joint
            a, b = lp.joints[0] - 1, lp.joints[1] - 1
            if lp.stiffness_nm_per_rad is None and j in (a, b):
                off = lp.offset(dyn.mech.joints)
                q[th[a]] = mode.frozen[a] = (q[th[b]] - off) / lp.ratio if j == b else q[th[a]]
                q[th[b]] = mode.frozen[b] = lp.ratio * q[th[a]] + off
        u_new = project(dyn, hinges, mode, t, q, u)
        du = u_new - u
        impulse = dyn.mass_matrix(q) @ du
        work = sum(impulse[th[k]] * u[th[k]] for k in mode.driving)
        event = Event("lock", j + 1, t, q, u, u_new, float(0.5 * du @ impulse), impulse, float(impulse[th[j]]),
                      float(work))
        return mode, [event], t, q, u_new
    if kind == "lock":
        mode.contact[j] = "stop"
        return mode, [Event("engage", j + 1, t, q, u, u)], t, q, u
    if kind in ("stop", "hook", "release"):
        mode.contact[j] = "play" if kind == "release" else kind
        return mode, [Event(kind, j + 1, t, q, u, u)], t, q, u
    if kind == "stick":
        del mode.slide_sign[j]
        mode.stuck.add(j)
        mode.frozen[j] = q[th[j]]
        u = project(dyn, hinges, mode, t, q, u)
        mode, events, t, q, u = _resolve_friction(dyn, hinges, mode, t, q, u, j, None, None)
        return mode, events, t, q, project(dyn, hinges, mode, t, q, u)
    if kind == "slip":
        mode, events, t, q, u = _resolve_friction(dyn, hinges, mode, t, q, u, None, j, seg)
        return mode, events, t, q, u
    raise AssertionError(kind)


def run(dyn, t_end: float, stop_at_first_lock: bool, rtol: float, atol: float, method: str):
    """Integrate from 0 to t_end; returns a MechanismSolution."""
    _validate(dyn)
    hinges = Hinges(dyn)
    q, u = dyn.initial_state()
    mode = Mode(driving={j for j, jt in enumerate(dyn.mech.joints) if jt.drive is not None})
    for j, jt in enumerate(dyn.mech.joints):
        if jt.coulomb_friction_nm > 0:
            if jt.initial_rate_rad_s != 0.0:
                mode.slide_sign[j] = float(np.sign(jt.initial_rate_rad_s))
            else:
                mode.stuck.add(j)
                mode.frozen[j] = jt.initial_angle_rad
    mode, events, _, q, u = _resolve_friction(dyn, hinges, mode, 0.0, q, u, None, None, None)
    breaks = sorted({b for jt in dyn.mech.joints if jt.drive for b in jt.drive.breakpoints_s if 0 < b < t_end})
    segments, acc, t, same_instant = [], np.zeros(N_ACC + dyn.n), 0.0, 0
    while t < t_end:
        seg = Segment(dyn, hinges, mode, t)
        t_stop = min([b for b in breaks if b > t] + [t_end])
        evs, tags = _events(seg)
        sol = solve_ivp(seg.rhs, (t, t_stop), seg.pack(u, acc, q), method=method, rtol=rtol, atol=atol,
                        events=evs or None, dense_output=True)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at t = {sol.t[-1]} s: {sol.message}")
        seg.dense, seg.t1 = sol.sol, float(sol.t[-1])
        for (kind, j), te in zip(tags, sol.t_events or []):
            if kind == "extremum":
                seg.extrema += [(j, float(x)) for x in te]
        segments.append(seg)
        y_end = sol.y[:, -1]
        acc = y_end[2 * seg.nr :].copy()
        if sol.status != 1:
            q, u, _ = seg.config(seg.t1, y_end)
            t = seg.t1
            continue
        hit = min((te[0], k) for k, te in enumerate(sol.t_events) if len(te) and evs[k].terminal)[1]
        q, u, _ = seg.config(seg.t1, y_end)
        same_instant = same_instant + 1 if seg.t1 == seg.t0 else 0
        if same_instant > 10 * dyn.n:
            kind, j = tags[hit]
            raise RuntimeError(f"t = {seg.t1} s: endless events at one instant ({kind}, joint {j + 1})")
        mode, new_events, t, q, u = _transition(dyn, hinges, seg, tags[hit], seg.t1, q, u)
        seg.t1 = t
        events += new_events
        if stop_at_first_lock and tags[hit][0] == "lock":
            break
    return MechanismSolution(dyn, hinges, segments, events, t)


# ---------------------------------------------------------------------------
# The solution
# ---------------------------------------------------------------------------


class LatchLoad(NamedTuple):
    """A compliant latch's engagement time [s], peak |torque| [N m] and its time [s], and
    the energy its damper dissipated over the run [J]."""

    joint: int
    t_engage_s: float
    peak_torque_nm: float
    t_peak_s: float
    energy_dissipated_j: float


@dataclass(frozen=True)
class Trajectory:
    """Quantities at the sample times t_s (nt,): joint rows (n, nt), loop rows (loops, nt).

    drive_torque_nm is NaN where a joint is not driven; latch_torque_nm 0 where none acts;
    friction_torque_nm is -F sign(theta') sliding and the holding torque stuck. cable_loop_
    torque_nm is k e + c e' (or, kinematic, the tension torque the constraint carries).
    energy_residual_j = T + V + dissipated + lost at latches - drive work - (T + V)(0).
    Base columns are None without a base.
    """

    t_s: np.ndarray
    q: np.ndarray
    u: np.ndarray
    theta_rad: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray
    drive_torque_nm: np.ndarray
    latch_torque_nm: np.ndarray
    friction_torque_nm: np.ndarray
    cable_loop_torque_nm: np.ndarray
    kinetic_energy_j: np.ndarray
    potential_energy_j: np.ndarray
    work_drive_j: np.ndarray
    dissipated_j: np.ndarray
    latch_dissipated_j: np.ndarray
    lost_at_latches_j: np.ndarray
    energy_residual_j: np.ndarray
    linear_momentum_ns: np.ndarray
    angular_momentum_cm_nms: np.ndarray
    angular_momentum_origin_nms: np.ndarray
    base_x_m: np.ndarray | None
    base_y_m: np.ndarray | None
    base_attitude_rad: np.ndarray | None
    base_rate_rad_s: np.ndarray | None


class MechanismSolution:
    """Piecewise dense solution: `events`, `t_end_s` (the end reached), `sample(t)`,
    `lock_time(joint)`, `latch_load(joint)`."""

    def __init__(self, dyn, hinges, segments, events, t_end_s):
        self.dynamics, self.hinges, self.segments, self.events = dyn, hinges, segments, events
        self.t_end_s = float(t_end_s)
        self._starts = [s.t0 for s in segments]

    def segment(self, t: float) -> Segment:
        """The segment holding t (right-continuous: after an event at t)."""
        if not 0.0 <= t <= self.t_end_s:
            raise ValueError(f"t = {t} s: outside [0, {self.t_end_s}] s")
        return self.segments[max(bisect_right(self._starts, t) - 1, 0)]

    def point(self, t: float) -> Point:
        return self.segment(t).at(t)

    def lock_time(self, joint: int) -> float | None:
        """First lock or engagement of joint (1-based) [s], None if none."""
        return next((e.t_s for e in self.events if e.joint == joint and e.kind in ("lock", "engage")), None)

    def latch_load(self, joint: int) -> LatchLoad:
        j = joint - 1
        peak, t_peak = 0.0, float("nan")
        th = self.dynamics.theta_index[j]
        for seg in self.segments:
            if seg.mode.contact.get(j, "play") == "play":
                continue
            for t in [seg.t0, seg.t1] + [te for jj, te in seg.extrema if jj == j]:
                p = seg.at(t)
                tau = abs(self.hinges.latch_torque(j, seg.mode.contact[j], p.q[th], p.u[th]))
                if tau > peak:
                    peak, t_peak = tau, t
        last = self.segments[-1]
        e_diss = float(last.dense(last.t1)[2 * last.nr + N_ACC + j])
        t_eng = self.lock_time(joint)
        return LatchLoad(joint, float("nan") if t_eng is None else t_eng, float(peak), float(t_peak), e_diss)

    def sample(self, t_s) -> Trajectory:
        t_s = np.atleast_1d(np.asarray(t_s, float))
        dyn, hin, n = self.dynamics, self.hinges, self.dynamics.n
        th = dyn.theta_index
        cols: dict[str, list] = {k: [] for k in ("q", "u", "a", "drive", "latch", "fric", "loop", "T", "V", "acc",
                                                  "lost", "drive_impulse", "p", "h_cm", "h_o")}
        q_init, u_init = dyn.initial_state()
        e0 = 0.5 * u_init @ dyn.mass_matrix(q_init) @ u_init + hin.potential(self.segments[0].mode, q_init)
        for t in t_s:
            seg = self.segment(float(t))
            y = seg.dense(t)
            p = seg.point(float(t), y)
            cols["q"].append(p.q)
            cols["u"].append(p.u)
            cols["a"].append(p.a)
            drive, latch, fric = np.full(n, np.nan), np.zeros(n), np.zeros(n)
            for j in seg.mode.driving:
                drive[j] = p.lam[th[j]]
            for j, state in seg.mode.contact.items():
                latch[j] = hin.latch_torque(j, state, p.q[th[j]], p.u[th[j]])
            for j, sgn in seg.mode.slide_sign.items():
                fric[j] = -hin.F[j] * sgn
            for j in seg.mode.stuck:
                fric[j] = p.lam[th[j]]
            loops = []
            for lp in dyn.mech.cable_loops:
                if lp.stiffness_nm_per_rad is None:
                    loops.append(-p.lam[th[lp.joints[1] - 1]])
                else:
                    e, ed = hin.loop_stretch(hin.loops.index(lp), p.q[th], p.u[th])
                    loops.append(lp.stiffness_nm_per_rad * e + lp.damping_nms_per_rad * ed)
            cols["drive"].append(drive)
            cols["latch"].append(latch)
            cols["fric"].append(fric)
            cols["loop"].append(loops)
            cols["T"].append(0.5 * p.u @ dyn.mass_matrix(p.q) @ p.u)
            cols["V"].append(hin.potential(seg.mode, p.q))
            cols["acc"].append(y[2 * seg.nr :])
            past = [e for e in self.events if e.t_s <= seg.t0]
            cols["lost"].append(sum(e.energy_lost_j for e in past))
            cols["drive_impulse"].append(sum(e.drive_work_j for e in past))
            mom = dyn.momenta(p.q, p.u)
            cols["p"].append(mom.linear_ns)
            cols["h_cm"].append(mom.angular_about_cm_nms)
            cols["h_o"].append(mom.angular_about_origin_nms)
        c = {k: np.array(v, float).T for k, v in cols.items()}
        diss = c["acc"][ACC_DAMPER] + c["acc"][ACC_FRICTION] + c["acc"][ACC_LOOP] + np.sum(c["acc"][N_ACC:], 0)
        work_drive = c["acc"][ACC_DRIVE] + c["drive_impulse"]
        residual = c["T"] + c["V"] + diss + c["lost"] - work_drive - e0
        base = dyn.has_base
        return Trajectory(
            t_s, c["q"], c["u"], c["q"][th], c["u"][th], c["a"][th], c["drive"], c["latch"], c["fric"],
            c["loop"].reshape(len(dyn.mech.cable_loops), t_s.size), c["T"], c["V"], work_drive, diss,
            c["acc"][N_ACC:], c["lost"], residual, c["p"], c["h_cm"], c["h_o"],
            c["q"][0] if base else None, c["q"][1] if base else None, c["q"][2] if base else None,
            c["u"][2] if base else None,
        )
