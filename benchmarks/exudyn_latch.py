"""The paper benchmark with a compliant (or welded) latch on joint 2 in Exudyn: latch loads.

    pip install ".[bench]"                                 # brings exudyn
    python benchmarks/exudyn_latch.py                      # compliant latch, 4/8/16/32 elements x 4 steps
    python benchmarks/exudyn_latch.py --welded             # the latch a rigid coordinate constraint
    python benchmarks/exudyn_latch.py --modes              # the latched structure's modes and the damping
    python benchmarks/exudyn_latch.py --rho-after 0        # after the engagement: spectral radius 0
    python benchmarks/exudyn_latch.py --strain-damping 1e-5   # beams with Kelvin-Voigt damping

The model is ``exudyn_common.build_exudyn`` of flexdeploy's default benchmark
(``paper_natural.toml``: ``ObjectBeamGeometricallyExact2D`` links, revolute joints,
coordinate springs, joint torques). Phase 1 runs to the first instant theta_2 rises to its
lock angle 0, located by cubic Hermite interpolation over the crossing step; one step from
the state before the crossing reaches that instant, where the latch engages:

* compliant (default): an ``ObjectConnectorCoordinateSpringDamper`` on the relative rotation
  of the joint, torque ``-k theta_2 - c theta_2'`` on theta_2 from then on (no backlash),
  k = 50 N m/rad;
* ``--welded``: an ``ObjectConnectorCoordinate`` holding the relative rotation reached
  (``exudyn_peer.py --phase2``); its Lagrange multiplier is the latch torque.

The damping c gives 10 % of critical damping to the latched structure's mode dominated by
the latch rotation (:func:`latched_modes`): the chain straight (theta_2 = 0), at rest,
linearized by Exudyn (``ComputeLinearizedSystem``), the joints' constraints eliminated by
their null space; the undamped modes phi_j, normalized to unit modal mass, with the
latch's relative rotation d_j in mode j; the mode with the largest share of its strain
energy in the latch spring, ``k d_j^2 / omega_j^2``. Its modal damping ratio with a damper c
is ``c d_j^2 / (2 omega_j)``, so ``c = 2 zeta omega_j / d_j^2``. ``--modes`` prints the modes,
and the damping ratios of the damped structure's complex eigenvalues, as a check.

Time integration: generalized-alpha, spectral radius 0.9 (Exudyn's trapezoidal rule does
not hold this model: ``exudyn_peer.py`` at dt 1e-3 gives a lock time 15 ms early with
theta_1 = 917 deg), full Newton, absolute tolerance 1e-6 (Exudyn's default 1e-10 lies below
the rounding of the axial forces: Newton stalls on it at 32 elements). Phase 1 with
Exudyn's adaptive step (the first steps from the fold need it on fine meshes); after the
engagement a fixed step and the accelerations carried on from the step to the engagement.
Exudyn's default there, accelerations computed afresh from the equations of motion, puts
the damper's torque ``c theta_2'`` on link 1's tip section, whose rotary inertia is that of
a sliver of beam (rho I h / 3, 3e-8 kg m^2 at 8 elements; the tip mass is a point mass),
and starts the run with an acceleration of order 1e8 rad/s^2: peaks of hundreds of N m.
In the exact solution that section's rate jumps to link 2's within a fraction of a
microsecond (its inertia over c), and the damper's torque at the engagement instant,
``c theta_2'`` with the rate of phase 1, is gone as fast: it is printed (``jump``), not
counted in the peaks, which are taken over the step ends after the engagement.

The joint rate theta_2' that the damper sees carries the undamped high-frequency content
of the beams (the rate at the engagement ranges over 90-220 deg/s across meshes and
steps), so the undamped benchmark's peaks scatter by a few % in dt and mesh.
``--strain-damping BETA`` gives the beams Kelvin-Voigt damping (BETA times each stiffness,
a damping ratio BETA omega / 2: 5e-5 on the latch mode at 1e-5 s, 0.03 at 1 kHz) to show
what the scatter is made of; it is not the benchmark.

Loads over that second, at every step end (``exudyn_common.element_end_moments``): the
latch torque ``|k theta_2 + c theta_2'|``; the bending moment at link 2's root and at link
1's tip (the sections at the latch) and at link 1's root (its hub); the largest |M(x)| over
each link. A section moment is the element's end moment ``E I kappa +- Q h / 2``; the
element's own ``E I kappa`` (one value per element, the moment at its midpoint) is printed
too. The equilibrium of link 1's tip node (a point mass) is checked: its end moment equals
the torque of joint 2's spring, torque and latch on it, to the printed residual.

The peer is geometrically exact and extensible; flexdeploy's beams are inextensible with
linear strains in floating frames. Not part of the test suite (CI does not install Exudyn).
"""

from __future__ import annotations

import argparse
import math
import time
from typing import NamedTuple

import numpy as np
from exudyn_common import (
    LatchSpring,
    PeerModel,
    advance_to_lock,
    build_exudyn,
    element_end_moments,
    set_initial,
    simulation_settings,
)

import flexdeploy as fd

LATCH_STIFFNESS_NM_PER_RAD = 50.0
DAMPING_RATIO = 0.10
AFTER_S = 1.0
#: the equilibrium of link 1's tip node is checked from this long after the engagement on:
#: generalized-alpha balances the forces inside the step, not at its end, and the first
#: steps carry the damper's fast transient
EQUILIBRIUM_AFTER_S = 0.01
SPECTRAL_RADIUS = 0.9
#: Newton's absolute tolerance (Exudyn's default 1e-10 lies below the rounding of the axial
#: forces, E A / h ~ 1e8 N/m: Newton stalls at 1e-7)
NEWTON_ABSOLUTE_TOLERANCE = 1e-6
#: the solver settings of phase 1: full Newton, that tolerance, Exudyn's adaptive step (the
#: first steps from the fold need it on fine meshes: the hinge springs' torques meet link 1's
#: tip section, whose rotary inertia is a sliver's); after the engagement: a fixed step
PHASE1 = {"full_newton": True, "absolute_tolerance": NEWTON_ABSOLUTE_TOLERANCE}
FIXED_STEP = PHASE1 | {"adaptive": False}
MESHES = (4, 8, 16, 32)
STEPS_S = (1e-3, 5e-4, 2.5e-4, 1.25e-4)


class Mode(NamedTuple):
    frequency_hz: float
    latch_rotation: float  # d_j: relative rotation of the latch, unit modal mass
    latch_energy_share: float  # k d_j^2 / omega_j^2


class LatchedModes(NamedTuple):
    """The undamped modes of the latched, straight structure (lowest first), the index of
    the latch mode, the damping c for DAMPING_RATIO on it, and the damping ratios of the
    structure with that damper (complex eigenvalues, matched to the undamped modes)."""

    modes: list[Mode]
    latch_mode: int
    damping_nms_per_rad: float
    damped_ratios: list[float]


def _straight_model():
    """The benchmark with joint 2 straight at the start: theta_2(0) = -1e-9 deg, as
    flexdeploy requires a start below the lock angle, 0."""
    model, _ = fd.load_model()
    if model.joints[1].lock_angle_deg != 0.0:
        raise SystemExit("exudyn_latch: the benchmark's lock angle of joint 2 must be 0")
    return fd.load_model(overrides=["joints.2.initial_angle_deg=-1e-9"])[0]


def _reduced_system(peer: PeerModel):
    """``(Z, M, K, D)``: the linearized system in the null space ``Z`` (rows) of the
    constraints; ``Z.T @ y`` maps back to the ODE2 coordinates."""
    from scipy.linalg import null_space

    M, K, D, C = peer.mbs.ComputeLinearizedSystem(returnConstraintJacobian=True)[:4]
    Z = null_space(np.asarray(C).T).T  # C: d(constraints)/dq transposed (ODE2 rows)
    sym = lambda A: 0.5 * (A + A.T)  # noqa: E731 - the numerical Jacobian is symmetric to rounding
    return Z, Z @ sym(M) @ Z.T, Z @ sym(K) @ Z.T, Z @ sym(D) @ Z.T


def latched_modes(n_el: int, k: float = LATCH_STIFFNESS_NM_PER_RAD, zeta: float = DAMPING_RATIO) -> LatchedModes:
    """Modes of the latched straight chain (see the module docstring)."""
    from scipy.linalg import eig, eigh

    straight = _straight_model()

    def system(c):
        peer = build_exudyn(straight, n_el, latch=LatchSpring(k, c), latch_active=True)
        return peer, _reduced_system(peer)

    peer, (Z, M, K, _) = system(0.0)
    w2, Y = eigh(K, M)
    i_tip1, i_root2 = peer.idx[0][-1] + 2, peer.idx[1][0] + 2
    phi = Z.T @ Y
    d = phi[i_root2] - phi[i_tip1]
    omega = np.sqrt(np.abs(w2))
    share = np.where(omega > 0, k * d**2 / np.maximum(w2, 1e-300), 0.0)
    modes = [Mode(float(om / (2 * math.pi)), float(dj), float(s)) for om, dj, s in zip(omega, d, share)]
    j = int(np.argmax(share))
    c = 2 * zeta * omega[j] / d[j] ** 2
    # check: the damped structure's eigenvalues, each matched to the undamped mode it is closest to
    _, (_, _, _, Dc) = system(c)
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, Dc)]])
    lam, X = eig(A)
    upper = lam.imag > 1e-9
    lam, X = lam[upper], X[:n, upper]
    ratios = []
    for jj in range(min(8, n)):
        mac = np.abs(Y[:, jj] @ M @ X) ** 2 / np.real(np.einsum("ij,ik,kj->j", X.conj(), M, X))
        best = int(np.argmax(mac))
        ratios.append(float(-lam[best].real / abs(lam[best])))
    return LatchedModes(modes, j, float(c), ratios)


class Peak(NamedTuple):
    value_nm: float
    t_s: float  # after the engagement
    x_over_l: float


class LatchLoads(NamedTuple):
    """Peaks over AFTER_S from the engagement (``t_engage_s``, where joint 2's rate is
    ``rate_engage_deg_s``); ``latch_spring``: the spring's part ``k |theta_2|`` (nan for a
    welded latch); section moments from the elements' end moments, ``*_element`` the end
    element's own E I kappa; ``tip_equilibrium_nm``: from EQUILIBRIUM_AFTER_S on."""

    t_engage_s: float
    rate_engage_deg_s: float
    engage_torque_nm: float
    latch_torque: Peak
    latch_spring: Peak
    link2_root: Peak
    link1_tip: Peak
    link1_root: Peak
    link2_root_element: Peak
    link1_tip_element: Peak
    max_along: list[Peak]  # per link
    tip_equilibrium_nm: float  # max |M(link 1 tip) - joint 2's torques on that node|
    steps_before: int  # to the engagement
    steps_after: int
    wall_s: float


def _peak(series: np.ndarray, t: np.ndarray, t0: float, x_over_l: float = math.nan) -> Peak:
    k = int(np.argmax(np.abs(series)))
    return Peak(float(abs(series[k])), float(t[k] - t0), x_over_l)


def run_latch(model, n_el: int, dt: float, latch: str | LatchSpring, rho: float = SPECTRAL_RADIUS,
              rho_after: float | None = None, zero_accelerations: bool = False,
              strain_damping_s: float = 0.0) -> LatchLoads:
    """Phase 1, the engagement at the located lock instant, AFTER_S with the latch."""
    import exudyn as exu
    import exudyn.solver

    exudyn.solver.solverCheckMemoryAllocationsThreshold = 2**62  # the recording below allocates at every step
    peer = build_exudyn(model, n_el, latch=latch, strain_damping_s=strain_damping_s)
    mbs = peer.mbs
    t_wall = time.perf_counter()
    lock = advance_to_lock(model, peer, dt, rho, **PHASE1)
    watch = lock.watch
    latch_obj = peer.latches[0]
    if latch == "rigid":  # hold the relative rotation reached
        mbs.SetObjectParameter(latch_obj, "offset", float(lock.q[watch.i_root2] - lock.q[watch.i_tip1]))
    mbs.SetObjectParameter(latch_obj, "activeConnector", True)
    set_initial(mbs, lock.q, lock.v, 0 * lock.a if zero_accelerations else lock.a)
    force = exu.OutputVariableType.Force
    j2 = model.joints[1]
    spring2 = peer.springs[1]
    torque_on_tip = -j2.sense * j2.torque_nm  # joint 2's torque load on link 1's tip rotation
    rest = mbs.GetObjectParameter(latch_obj, "offset")
    k_latch = latch.stiffness_nm_per_rad if latch != "rigid" else math.nan
    t_rows, latch_rows, spring_rows, hinge_rows, moment_rows = [], [], [], [], []

    def record(mbs, t):
        t_rows.append(t)
        f_latch = mbs.GetObjectOutput(latch_obj, force)
        latch_rows.append(f_latch)
        spring_rows.append(k_latch * (mbs.GetObjectOutput(latch_obj, exu.OutputVariableType.Displacement) - rest))
        # generalized force of the coordinate connectors on their first marker (link 1's tip rotation)
        f_spring = mbs.GetObjectOutput(spring2, force) if spring2 is not None else 0.0
        hinge_rows.append(f_latch + f_spring + torque_on_tip)
        moment_rows.append([element_end_moments(mbs, els, lk.length_m) for els, lk in zip(peer.elements, model.links)])
        return True

    mbs.SetPostStepUserFunction(record)
    after = simulation_settings(dt, lock.t_lock_s, lock.t_lock_s + AFTER_S, rho if rho_after is None else rho_after,
                                initial_accelerations=False, **FIXED_STEP)
    mbs.SolveDynamic(after, storeSolver=True)
    wall = time.perf_counter() - t_wall
    steps_after = mbs.sys["dynamicSolver"].it.currentStepIndex
    # row 0: the state at the engagement instant (recorded before the first step)
    te = lock.t_lock_s
    engage_torque = latch_rows[0] if latch != "rigid" else math.nan  # a constraint has no force before its first step
    t = np.array(t_rows[1:])
    latch_rows, spring_rows, hinge_rows = latch_rows[1:], spring_rows[1:], hinge_rows[1:]
    mom = [np.array([row[i] for row in moment_rows[1:]]) for i in range(len(model.links))]  # (steps, n_el, 3)
    along = []
    for m in mom:
        ends = m[:, :, [0, 2]]  # (steps, n_el, 2): root and tip end of every element
        s, e, side = np.unravel_index(int(np.argmax(np.abs(ends))), ends.shape)
        along.append(Peak(float(abs(ends[s, e, side])), float(t[s] - te), (e + side) / n_el))
    tip1 = mom[0][:, -1, 2]
    settled = t >= te + EQUILIBRIUM_AFTER_S
    rate = math.degrees(watch.s2 * (lock.v[watch.i_root2] - lock.v[watch.i_tip1]))
    return LatchLoads(
        t_engage_s=te, rate_engage_deg_s=rate, engage_torque_nm=float(engage_torque),
        latch_torque=_peak(np.array(latch_rows), t, te), latch_spring=_peak(np.array(spring_rows), t, te),
        link2_root=_peak(mom[1][:, 0, 0], t, te, 0.0), link1_tip=_peak(tip1, t, te, 1.0),
        link1_root=_peak(mom[0][:, 0, 0], t, te, 0.0), link2_root_element=_peak(mom[1][:, 0, 1], t, te, 0.5 / n_el),
        link1_tip_element=_peak(mom[0][:, -1, 1], t, te, 1 - 0.5 / n_el),
        max_along=along, tip_equilibrium_nm=float(np.max(np.abs(tip1 - np.array(hinge_rows))[settled])),
        steps_before=lock.steps, steps_after=steps_after, wall_s=wall)


def print_modes(n_el: int) -> LatchedModes:
    lm = latched_modes(n_el)
    print(f"latched straight structure, {n_el} elements per link, latch k = {LATCH_STIFFNESS_NM_PER_RAD:g} N m/rad")
    print(f"{'mode':>4s} {'f Hz':>9s} {'d_j rad':>10s} {'latch share':>11s} {'zeta with c':>11s}")
    for j, m in enumerate(lm.modes[:8]):
        mark = "  <- latch mode" if j == lm.latch_mode else ""
        print(f"{j + 1:4d} {m.frequency_hz:9.4f} {m.latch_rotation:10.4f} {m.latch_energy_share:11.4f} "
              f"{lm.damped_ratios[j]:11.4f}{mark}")
    lat = lm.modes[lm.latch_mode]
    print(f"latch mode {lm.latch_mode + 1}: f = {lat.frequency_hz:.4f} Hz (period {1 / lat.frequency_hz:.4f} s), "
          f"{100 * lat.latch_energy_share:.1f} % of its strain energy in the latch; c = 2 zeta omega / d^2 = "
          f"{lm.damping_nms_per_rad:.5f} N m s/rad for zeta = {DAMPING_RATIO:g}", flush=True)
    return lm


def _pct(a: float, b: float) -> str:
    return f"{100 * (a - b) / b:+.2f}" if math.isfinite(a) and math.isfinite(b) else "-"


def table(meshes, steps, latch_of, title: str, rho_after: float | None = None, strain_damping_s: float = 0.0) -> None:
    """Run every mesh and step, printing each row as it completes, then the differences
    from the finest run."""
    model, _ = fd.load_model()
    print(f"\n{title}; peaks over {AFTER_S:g} s after the engagement [N m] (time after it [ms]; x/l)")
    print(f"{'el':>3s} {'dt s':>8s} {'t_eng s':>8s} {'rate deg/s':>10s} {'jump':>7s} {'latch':>15s} "
          f"{'k|theta_2|':>15s} {'link 2 root':>15s} {'link 1 tip':>15s} {'max along 1':>21s} {'max along 2':>21s} "
          f"{'link 1 root':>15s} {'EIk 2 root':>10s} {'EIk 1 tip':>9s} {'equil.':>8s} {'steps':>12s} {'wall s':>6s}",
          flush=True)
    runs = {}
    for n in meshes:
        latch = latch_of(n)
        for dt in steps:
            r = runs[(n, dt)] = run_latch(model, n, dt, latch, rho_after=rho_after, strain_damping_s=strain_damping_s)
            cells = [f"{n:3d} {dt:8.2e} {r.t_engage_s:8.5f} {r.rate_engage_deg_s:10.2f} {abs(r.engage_torque_nm):7.3f}"]
            for p in (r.latch_torque, r.latch_spring, r.link2_root, r.link1_tip):
                cells.append(f"{p.value_nm:7.4f} ({1e3 * p.t_s:5.1f})" if math.isfinite(p.value_nm) else f"{'-':>15s}")
            for p in r.max_along:
                cells.append(f"{p.value_nm:7.4f} ({1e3 * p.t_s:5.1f}; {p.x_over_l:4.2f})")
            cells.append(f"{r.link1_root.value_nm:7.4f} ({1e3 * r.link1_root.t_s:5.1f})")
            cells.append(f"{r.link2_root_element.value_nm:10.4f} {r.link1_tip_element.value_nm:9.4f}")
            cells.append(f"{r.tip_equilibrium_nm:8.1e} {r.steps_before:6d}+{r.steps_after:<5d} {r.wall_s:6.1f}")
            print(" ".join(cells), flush=True)
    ref = runs[(meshes[-1], steps[-1])]
    print(f"\ndifferences in % from {meshes[-1]} elements, dt {steps[-1]:g} s")
    names = ("latch", "k|th2|", "2 root", "1 tip", "along 1", "along 2", "1 root", "EIk 2r", "EIk 1t")
    print(f"{'el':>3s} {'dt s':>8s} " + " ".join(f"{x:>7s}" for x in names))
    for (n, dt), r in runs.items():
        pairs = [(r.latch_torque, ref.latch_torque), (r.latch_spring, ref.latch_spring), (r.link2_root, ref.link2_root),
                 (r.link1_tip, ref.link1_tip), (r.max_along[0], ref.max_along[0]), (r.max_along[1], ref.max_along[1]),
                 (r.link1_root, ref.link1_root), (r.link2_root_element, ref.link2_root_element),
                 (r.link1_tip_element, ref.link1_tip_element)]
        print(f"{n:3d} {dt:8.2e} " + " ".join(f"{_pct(a.value_nm, b.value_nm):>7s}" for a, b in pairs), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--welded", action="store_true", help="the latch a rigid coordinate constraint")
    ap.add_argument("--modes", action="store_true", help="only the latched structure's modes and the damping c")
    ap.add_argument("--elements", type=int, nargs="*", default=list(MESHES), help="elements per link")
    ap.add_argument("--dt", type=float, nargs="*", default=list(STEPS_S), help="steps [s]")
    ap.add_argument("--rho-after", type=float, help="spectral radius after the engagement (default: as before)")
    ap.add_argument("--strain-damping", type=float, default=0.0, metavar="BETA",
                    help="viscous damping of the beams' strains, BETA [s] times their stiffness (default 0)")
    ap.add_argument("--damping-mesh", type=int, default=32, help="elements per link of the modes that give c")
    args = ap.parse_args()
    import exudyn

    print(f"paper benchmark, latch on joint 2; exudyn {exudyn.__version__}, flexdeploy {fd.__version__}")
    t0 = time.perf_counter()
    meshes, steps = sorted(args.elements), sorted(args.dt, reverse=True)
    beams = f"; beams' strain damping {args.strain_damping:g} s" if args.strain_damping else ""
    if args.modes:
        for n in meshes:
            print_modes(n)
            print()
    elif args.welded:
        table(meshes, steps, lambda n: "rigid", f"welded latch (rigid coordinate constraint){beams}", args.rho_after,
              args.strain_damping)
    else:
        c = print_modes(args.damping_mesh).damping_nms_per_rad
        spring = LatchSpring(LATCH_STIFFNESS_NM_PER_RAD, c)
        table(meshes, steps, lambda n: spring,
              f"compliant latch, k = {LATCH_STIFFNESS_NM_PER_RAD:g} N m/rad, c = {c:.5f} N m s/rad{beams}",
              args.rho_after, args.strain_damping)
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
