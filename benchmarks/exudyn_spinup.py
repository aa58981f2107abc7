"""The spin-up beam (Kane, Ryan & Banerjee 1987) in Exudyn: a converged peer reference.

    pip install ".[bench]"                                  # brings exudyn
    python benchmarks/exudyn_spinup.py                      # convergence table, mesh x step, both Omega
    python benchmarks/exudyn_spinup.py --check              # against a modal model; model choices (32 el., dt 2.5e-3)
    python benchmarks/exudyn_spinup.py --write-reference    # benchmarks/data/spinup_exudyn.csv
    python benchmarks/exudyn_spinup.py --compare DIR        # a flexdeploy result directory against it

The beam: L = 10 m, E A = 2.8e7 N, E I = 1.4e4 N m^2, rho A = 1.2 kg/m, no gravity, no
tip mass, clamped to a hub whose rotation is prescribed,

    theta(t) = (Omega/T) (t^2/2 + (T/(2 pi))^2 (cos(2 pi t/T) - 1))   for t <= T,
    theta(t) = Omega (t - T/2)                                        afterwards,

T = 15 s, Omega = 4 and 6 rad/s, to 30 s.

The Exudyn model:

* ``ObjectBeamGeometricallyExact2D`` elements (the element of ``exudyn_peer.py``: axial,
  shear and bending, geometrically exact, linear interpolation of position and section
  rotation). It is a Timoshenko beam; it is made effectively Euler-Bernoulli with k G A =
  10 E A (shear deformation 30 times smaller than a solid section's) and rho J = rho A E I /
  E A (the section's own rotary inertia). ``--check`` measures what they change: going
  from a solid section's k G A = E A / 3 to 10 E A moves the tip deflection by under 1e-4 of
  its peak; dividing rho J by 100 moves it less. The element converges at second order in
  the element length (its one-point rule is the reason it does not lock) and stays robust
  under the large rotations (up to 135 rad here). ``ObjectANCFCable2D`` (an Euler-Bernoulli
  element) would need a rotating slope constraint at the hub, which no coordinate
  constraint expresses.
* The root node (x, y, phi) is held by three ``ObjectConnectorCoordinate`` constraints on
  the ground; the one on phi has an ``offsetUserFunction``, theta(t). There is no hub
  body: the drive torque is the torque on the beam's root section, minus that constraint's
  Lagrange multiplier. A hub of inertia J would add J theta''.
* Time integration: Exudyn's generalized-alpha with spectral radius 0.9 (light numerical
  damping), fixed step, full Newton (a fresh Jacobian every iteration; Exudyn's modified
  Newton needs 8 iterations a step here), absolute residual tolerance 1e-4 N (the default
  1e-10 lies below the rounding of the section forces once the hub has turned by tens of
  radians: Newton stalls on it, at 1.5e-5 N by 25 s with 8 elements; ``--check`` shows that
  1e-5 N changes nothing). The trapezoidal
  rule (Newmark, no numerical damping) runs away: its Newton iteration diverges at 20.9 s at
  Omega = 4 rad/s, 8 elements, dt 1e-2.
* ``v_tip(t) = (-sin theta, cos theta) . (r_tip - r_root)``: the tip's deflection in the hub
  frame (flexdeploy's ``tip_w_1_m``), at every step end; the drive torque is positive in
  the sense of theta (flexdeploy's ``drive_torque_1_nm``).

``--check`` integrates the first-order (linear in the deflection) model with geometric
stiffening, the model Kane et al. give, by modes: w(x, t) = sum phi_i(x) q_i(t) with the
clamped-free Euler-Bernoulli modes, in the hub frame,

    rho A (w'' + x theta'' - theta'^2 w) + E I w'''' - (N w')' = 0,
    N(x) = rho A theta'^2 (L^2 - x^2) / 2,

drive torque ``(rho A L^3 / 3 + rho J L) theta'' + int rho A x w'' dx``, by scipy's DOP853.
Without the term in N (no stiffening) the same model diverges as soon as theta' passes the
first bending frequency, 3.80 rad/s.

Not part of the test suite (CI does not install Exudyn).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from exudyn_common import HIDDEN_BODY, HIDDEN_CONNECTOR, simulation_settings, solver_counts

LENGTH_M = 10.0
AXIAL_STIFFNESS_N = 2.8e7
BENDING_STIFFNESS_NM2 = 1.4e4
MASS_PER_LENGTH_KG_M = 1.2
SHEAR_STIFFNESS_N = 10.0 * AXIAL_STIFFNESS_N
SECTION_INERTIA_KG_M = MASS_PER_LENGTH_KG_M * BENDING_STIFFNESS_NM2 / AXIAL_STIFFNESS_N
RAMP_S = 15.0
RATES_RAD_S = (4.0, 6.0)
END_S = 30.0
OUTPUT_EVERY_S = 0.05
SPECTRAL_RADIUS = 0.9
NEWTON_ABSOLUTE_TOLERANCE = 1e-4
REFERENCE_ELEMENTS = 64
REFERENCE_DT_S = 1.25e-3
CHECK_ELEMENTS = 32
CHECK_DT_S = 2.5e-3
REFERENCE_FILE = Path(__file__).resolve().parent / "data" / "spinup_exudyn.csv"
MESHES = (8, 16, 32, 64)
STEPS_S = (1e-2, 5e-3, 2.5e-3, 1.25e-3)


def hub_angle_rad(t: float, rate: float, ramp: float = RAMP_S) -> float:
    if t <= ramp:
        return rate / ramp * (t * t / 2 + (ramp / (2 * math.pi)) ** 2 * (math.cos(2 * math.pi * t / ramp) - 1))
    return rate * (t - ramp / 2)


def hub_rate_rad_s(t: float, rate: float, ramp: float = RAMP_S) -> float:
    if t <= ramp:
        return rate / ramp * (t - ramp / (2 * math.pi) * math.sin(2 * math.pi * t / ramp))
    return rate


def hub_acceleration_rad_s2(t: float, rate: float, ramp: float = RAMP_S) -> float:
    if t <= ramp:
        return rate / ramp * (1 - math.cos(2 * math.pi * t / ramp))
    return 0.0


class SpinupSeries(NamedTuple):
    """One run: ``t_s``, ``tip_w_m`` and ``drive_torque_nm`` on the output grid (every
    OUTPUT_EVERY_S from 0); the peaks of |tip w| and |drive torque| over every step end,
    with the time of the first."""

    t_s: np.ndarray
    tip_w_m: np.ndarray
    drive_torque_nm: np.ndarray
    peak_tip_w_m: float
    t_peak_s: float
    peak_torque_nm: float
    wall_s: float
    steps: int
    newton_per_step: float


def run_exudyn(n_el: int, dt: float, rate: float, rho: float = SPECTRAL_RADIUS,
               shear_stiffness: float = SHEAR_STIFFNESS_N, section_inertia: float = SECTION_INERTIA_KG_M,
               absolute_tolerance: float = NEWTON_ABSOLUTE_TOLERANCE, end_s: float = END_S) -> SpinupSeries:
    """The spin-up in Exudyn, ``n_el`` elements, fixed step ``dt`` (a divisor of the output
    interval), generalized-alpha with spectral radius ``rho``."""
    import exudyn as exu
    import exudyn.itemInterface as ei

    if abs(OUTPUT_EVERY_S / dt - round(OUTPUT_EVERY_S / dt)) > 1e-9:
        raise SystemExit(f"dt = {dt}: must divide the output interval {OUTPUT_EVERY_S} s")
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = LENGTH_M / n_el
    nodes = [mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[k * le, 0.0, 0.0])) for k in range(n_el + 1)]
    for k in range(n_el):
        mbs.AddObject(ei.ObjectBeamGeometricallyExact2D(
            nodeNumbers=[nodes[k], nodes[k + 1]], length=le, massPerLength=MASS_PER_LENGTH_KG_M,
            crossSectionInertia=section_inertia, bendingStiffness=BENDING_STIFFNESS_NM2,
            axialStiffness=AXIAL_STIFFNESS_N, shearStiffness=shear_stiffness, includeReferenceRotations=False,
            visualization=HIDDEN_BODY))
    ground = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()), coordinate=0))
    holds = []
    for c in range(3):
        m = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        drive = {"offsetUserFunction": lambda mbs, t, item, offset: hub_angle_rad(t, rate)} if c == 2 else {}
        holds.append(mbs.AddObject(ei.ObjectConnectorCoordinate(markerNumbers=[ground, m],
                                                                visualization=HIDDEN_CONNECTOR, **drive)))
    mbs.Assemble()
    i_root, i_tip = mbs.GetNodeODE2Index(nodes[0]), mbs.GetNodeODE2Index(nodes[-1])
    force = exu.OutputVariableType.Force
    rows = []  # Exudyn calls the post-step function for the initial state too

    def record(mbs, t):
        q = mbs.systemData.GetODE2Coordinates()
        th = hub_angle_rad(t, rate)
        dx, dy = LENGTH_M + q[i_tip] - q[i_root], q[i_tip + 1] - q[i_root + 1]
        rows.append((t, -math.sin(th) * dx + math.cos(th) * dy, -mbs.GetObjectOutput(holds[2], force)))
        return True

    mbs.SetPostStepUserFunction(record)
    ss = simulation_settings(dt, 0.0, end_s, rho, adaptive=False, full_newton=True,
                             absolute_tolerance=absolute_tolerance)
    t0 = time.perf_counter()
    mbs.SolveDynamic(ss, storeSolver=True)
    wall = time.perf_counter() - t0
    counts = solver_counts(mbs)
    a = np.array(rows)
    every = int(round(OUTPUT_EVERY_S / dt))
    grid = a[::every]
    if np.max(np.abs(grid[:, 0] - OUTPUT_EVERY_S * np.arange(len(grid)))) > 1e-9:
        raise RuntimeError("exudyn: step ends off the output grid")
    k = int(np.argmax(np.abs(a[:, 1])))
    return SpinupSeries(grid[:, 0], grid[:, 1], grid[:, 2], float(abs(a[k, 1])), float(a[k, 0]),
                        float(np.max(np.abs(a[:, 2]))), wall, counts.steps, counts.newton_iterations / counts.steps)


def _cantilever_modes(n_modes: int, x: np.ndarray):
    """Clamped-free Euler-Bernoulli modes on ``x`` (normalized: mean of phi^2 over the
    length is 1): ``(beta L, phi, phi')``, rows per mode."""
    from scipy.optimize import brentq

    roots = [brentq(lambda b: math.cos(b) * math.cosh(b) + 1, (i + 0.5) * math.pi - 1, (i + 0.5) * math.pi + 1)
             for i in range(n_modes)]
    phi, dphi = [], []
    for bl in roots:
        b = bl / LENGTH_M
        s = (math.cosh(bl) + math.cos(bl)) / (math.sinh(bl) + math.sin(bl))
        phi.append(np.cosh(b * x) - np.cos(b * x) - s * (np.sinh(b * x) - np.sin(b * x)))
        dphi.append(b * (np.sinh(b * x) + np.sin(b * x) - s * (np.cosh(b * x) - np.cos(b * x))))
    return np.array(roots), np.array(phi), np.array(dphi)


class ModalSeries(NamedTuple):
    t_s: np.ndarray
    tip_w_m: np.ndarray
    drive_torque_nm: np.ndarray
    diverged_at_s: float  # first time |tip w| exceeds the length (nan: never)


def run_modal(rate: float, n_modes: int = 6, stiffening: bool = True) -> ModalSeries:
    """The first-order model with (or without) geometric stiffening, by ``n_modes``
    clamped-free modes, on the output grid to END_S."""
    from scipy.integrate import solve_ivp

    xg, wg = np.polynomial.legendre.leggauss(400)
    x = 0.5 * LENGTH_M * (xg + 1)
    wq = 0.5 * LENGTH_M * wg
    roots, phi, dphi = _cantilever_modes(n_modes, x)
    rho_a = MASS_PER_LENGTH_KG_M
    mass = rho_a * (phi * wq) @ phi.T
    bending = np.diag(np.diag(mass) * (roots / LENGTH_M) ** 4 * BENDING_STIFFNESS_NM2 / rho_a)
    tension = rho_a * (LENGTH_M**2 - x**2) / 2  # N(x) / theta'^2
    geometric = (dphi * wq * tension) @ dphi.T if stiffening else np.zeros_like(mass)
    load = rho_a * (phi * wq) @ x  # int rho A x phi_i dx
    tip = np.array([p[-1] for p in _cantilever_modes(n_modes, np.array([LENGTH_M]))[1]])
    inv_mass = np.linalg.inv(mass)

    def accel(t, q):
        w1 = hub_rate_rad_s(t, rate)
        return inv_mass @ (-(bending + w1 * w1 * (geometric - mass)) @ q - hub_acceleration_rad_s2(t, rate) * load)

    def rhs(t, y):
        return np.concatenate([y[n_modes:], accel(t, y[:n_modes])])

    def runaway(t, y):
        return LENGTH_M - abs(tip @ y[:n_modes])

    runaway.terminal = True
    grid = OUTPUT_EVERY_S * np.arange(int(round(END_S / OUTPUT_EVERY_S)) + 1)
    sol = solve_ivp(rhs, (0.0, END_S), np.zeros(2 * n_modes), method="DOP853", t_eval=grid, events=runaway,
                    rtol=1e-10, atol=1e-12)
    q = sol.y[:n_modes]
    qdd = np.array([accel(t, q[:, k]) for k, t in enumerate(sol.t)]).T
    inertia = rho_a * LENGTH_M**3 / 3 + SECTION_INERTIA_KG_M * LENGTH_M
    torque = np.array([inertia * hub_acceleration_rad_s2(t, rate) for t in sol.t]) + load @ qdd
    gone = sol.t_events[0]
    return ModalSeries(sol.t, tip @ q, torque, float(gone[0]) if len(gone) else math.nan)


def _max_difference_pct(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    n = min(len(a), len(b))
    return 100.0 * float(np.max(np.abs(a[:n] - b[:n]))) / scale


def convergence(meshes, steps) -> None:
    """The table of peak |v_tip|, v_tip(30 s) and the peak drive torque for every mesh and
    step, with their differences from the finest run (and the largest difference over the
    run, in % of the peak)."""
    for rate in RATES_RAD_S:
        runs = {(n, dt): run_exudyn(n, dt, rate) for n in meshes for dt in steps}
        ref = runs[(meshes[-1], steps[-1])]
        print(f"\nOmega = {rate:g} rad/s; differences from {meshes[-1]} elements, dt {steps[-1]:g} s")
        print(f"{'elements':>8s} {'dt s':>8s} {'peak |v| m':>11s} {'t_peak s':>8s} {'v(30) mm':>9s} "
              f"{'d peak mm':>9s} {'d v(30) mm':>10s} {'max|dv| %pk':>11s} {'peak tau Nm':>11s} "
              f"{'max|dtau| %pk':>13s} {'wall s':>7s} {'Newton/step':>11s}")
        for (n, dt), r in runs.items():
            print(f"{n:8d} {dt:8.2e} {r.peak_tip_w_m:11.6f} {r.t_peak_s:8.3f} {1e3 * r.tip_w_m[-1]:9.4f} "
                  f"{1e3 * (r.peak_tip_w_m - ref.peak_tip_w_m):9.4f} {1e3 * (r.tip_w_m[-1] - ref.tip_w_m[-1]):10.4f} "
                  f"{_max_difference_pct(r.tip_w_m, ref.tip_w_m, ref.peak_tip_w_m):11.4f} {r.peak_torque_nm:11.4f} "
                  f"{_max_difference_pct(r.drive_torque_nm, ref.drive_torque_nm, ref.peak_torque_nm):13.4f} "
                  f"{r.wall_s:7.2f} {r.newton_per_step:11.2f}", flush=True)


def check(n_el: int, dt: float) -> None:
    """The Exudyn runs at ``n_el``, ``dt`` against the modal model (with and without
    stiffening), and the effect of the model choices (shear stiffness, section inertia,
    spectral radius)."""
    for rate in RATES_RAD_S:
        ex = run_exudyn(n_el, dt, rate)
        print(f"\nOmega = {rate:g} rad/s: exudyn {n_el} elements, dt {dt:g} s: peak |v| {ex.peak_tip_w_m:.6f} m "
              f"at {ex.t_peak_s:.2f} s, v(30) {1e3 * ex.tip_w_m[-1]:.4f} mm, peak drive torque "
              f"{ex.peak_torque_nm:.3f} N m")
        half = int(round(RAMP_S / 2 / OUTPUT_EVERY_S))
        rigid = (MASS_PER_LENGTH_KG_M * LENGTH_M**3 / 3) * hub_acceleration_rad_s2(RAMP_S / 2, rate)
        print(f"  drive torque at T/2: {ex.drive_torque_nm[half]:.3f} N m (rigid beam rho A L^3/3 theta'' = "
              f"{rigid:.3f} N m)")
        for n_modes in (4, 6, 8):
            m = run_modal(rate, n_modes)
            peak = float(np.max(np.abs(m.tip_w_m)))
            print(f"  modal, stiffening, {n_modes} modes: peak |v| {peak:.6f} m, v(30) {1e3 * m.tip_w_m[-1]:.4f} mm; "
                  f"exudyn - modal: max |dv| {_max_difference_pct(ex.tip_w_m, m.tip_w_m, ex.peak_tip_w_m):.3f} % "
                  f"of the peak, max |dtau| "
                  f"{_max_difference_pct(ex.drive_torque_nm, m.drive_torque_nm, ex.peak_torque_nm):.3f} % of the peak")
        m = run_modal(rate, 6, stiffening=False)
        print(f"  modal, no stiffening, 6 modes: |v_tip| passes L = {LENGTH_M:g} m at t = {m.diverged_at_s:.2f} s "
              f"(theta' passes 3.80 rad/s at {_rate_passes(3.798, rate):.2f} s)")
        for label, kw in (("k G A = E A / 3 (solid section)", {"shear_stiffness": AXIAL_STIFFNESS_N / 3}),
                          ("rho J / 100", {"section_inertia": SECTION_INERTIA_KG_M / 100}),
                          ("spectral radius 0.8", {"rho": 0.8}),
                          ("Newton absolute tolerance 1e-5 N", {"absolute_tolerance": 1e-5})):
            r = run_exudyn(n_el, dt, rate, **kw)
            dv = _max_difference_pct(r.tip_w_m, ex.tip_w_m, ex.peak_tip_w_m)
            dtau = _max_difference_pct(r.drive_torque_nm, ex.drive_torque_nm, ex.peak_torque_nm)
            print(f"  {label}: max |dv| {dv:.4f} % of the peak, max |dtau| {dtau:.4f} % of the peak", flush=True)


def _rate_passes(value: float, rate: float) -> float:
    from scipy.optimize import brentq

    return brentq(lambda t: hub_rate_rad_s(t, rate) - value, 0.0, RAMP_S) if rate > value else math.nan


COLUMNS = ("t_s", *[f"{name}_omega{rate:g}_{unit}" for rate in RATES_RAD_S
                    for name, unit in (("tip_w", "m"), ("drive_torque", "nm"))])


def write_reference(path: Path) -> None:
    """The converged runs (REFERENCE_ELEMENTS, REFERENCE_DT_S) of both rates on the output
    grid, with their difference from half the elements at twice the step; written to a
    temporary name beside ``path``, then renamed."""
    cols = []
    for rate in RATES_RAD_S:
        ref = run_exudyn(REFERENCE_ELEMENTS, REFERENCE_DT_S, rate)
        coarse = run_exudyn(REFERENCE_ELEMENTS // 2, 2 * REFERENCE_DT_S, rate)
        print(f"Omega = {rate:g} rad/s: peak |v| {ref.peak_tip_w_m:.6f} m, v(30) {1e3 * ref.tip_w_m[-1]:.4f} mm, "
              f"peak drive torque {ref.peak_torque_nm:.4f} N m; {REFERENCE_ELEMENTS // 2} elements at dt "
              f"{2 * REFERENCE_DT_S:g} s differ by at most "
              f"{_max_difference_pct(coarse.tip_w_m, ref.tip_w_m, ref.peak_tip_w_m):.4f} % (v), "
              f"{_max_difference_pct(coarse.drive_torque_nm, ref.drive_torque_nm, ref.peak_torque_nm):.4f} % (tau) "
              f"of the peak; {ref.wall_s:.1f} s", flush=True)
        cols += [ref.tip_w_m, ref.drive_torque_nm]
    header = [
        "Spin-up beam (Kane, Ryan & Banerjee 1987), Exudyn peer reference (benchmarks/exudyn_spinup.py "
        "--write-reference)",
        f"L {LENGTH_M:g} m, EA {AXIAL_STIFFNESS_N:g} N, EI {BENDING_STIFFNESS_NM2:g} N m^2, rho A "
        f"{MASS_PER_LENGTH_KG_M:g} kg/m, kGA {SHEAR_STIFFNESS_N:g} N, rho J {SECTION_INERTIA_KG_M:g} kg m; "
        f"spin-up ramp T {RAMP_S:g} s",
        f"{REFERENCE_ELEMENTS} ObjectBeamGeometricallyExact2D elements, generalized-alpha (spectral radius "
        f"{SPECTRAL_RADIUS:g}), dt {REFERENCE_DT_S:g} s; every {OUTPUT_EVERY_S:g} s",
        "tip_w: tip deflection in the hub frame [m]; drive_torque: torque on the beam's root, positive in the sense "
        "of theta, no hub inertia [N m]",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            for line in header:
                f.write(f"# {line}\n")
            f.write(",".join(COLUMNS) + "\n")
            t = OUTPUT_EVERY_S * np.arange(len(cols[0]))
            for k in range(len(t)):
                f.write(",".join([f"{t[k]:.2f}"] + [f"{c[k] + 0.0:.9g}" for c in cols]) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    print(f"wrote {path}")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """The columns of a CSV file with a header row, after any ``#`` comment lines."""
    lines = [line for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
    names = lines[0].strip().split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


def _fail(message: str) -> None:
    print(f"exudyn_spinup: {message}", file=sys.stderr)
    raise SystemExit(2)


def _rate_of(directory: Path) -> float:
    """Omega [rad/s] of the driven first joint in ``directory/config.toml``."""
    import tomllib

    try:
        joints = tomllib.loads((directory / "config.toml").read_text()).get("joints", [])
    except (OSError, tomllib.TOMLDecodeError) as exc:
        _fail(f"--compare {directory}: cannot read config.toml ({exc}); give --omega")
    rate = joints[0].get("drive_rate_deg_s") if joints else None
    if rate is None:
        _fail(f"--compare {directory}: config.toml has no joints.1.drive_rate_deg_s; give --omega")
    return math.radians(rate)


def compare(directory: Path, rate: float | None, reference: Path) -> None:
    """Peak and final tip deflection (and drive torque) of a flexdeploy result directory
    beside the reference, and the largest difference over the run in % of the reference's
    peak, on the reference's grid (the flexdeploy series interpolated linearly onto it)."""
    if not (directory / "timeseries.csv").is_file():
        _fail(f"--compare {directory}: no timeseries.csv there (a flexdeploy result directory is needed)")
    if not reference.is_file():
        _fail(f"--reference {reference}: no such file (write it with --write-reference)")
    rate = _rate_of(directory) if rate is None else rate
    match = [r for r in RATES_RAD_S if abs(r - rate) < 1e-9 * r]
    if not match:
        _fail(f"--omega = {rate:g} rad/s: the reference holds Omega = {', '.join(f'{r:g}' for r in RATES_RAD_S)} rad/s")
    tables = {}
    for key, path in (("reference", reference), ("flexdeploy", directory / "timeseries.csv")):
        try:
            tables[key] = read_csv(path)
        except (ValueError, IndexError) as exc:
            _fail(f"{path}: not a CSV table of numbers under a header row ({exc})")
    ref_cols, fx = tables["reference"], tables["flexdeploy"]
    if "tip_w_1_m" not in fx:
        _fail(f"--compare {directory}: timeseries.csv has no column tip_w_1_m")
    t_ref = ref_cols["t_s"]
    keep = t_ref <= fx["t_s"][-1] + 1e-12
    t = t_ref[keep]
    print(f"{directory} against {reference.name}, Omega = {match[0]:g} rad/s, 0 to {t[-1]:g} s")
    for label, col, ref_name, unit, scale in (
            ("tip deflection", "tip_w_1_m", f"tip_w_omega{match[0]:g}_m", "mm", 1e3),
            ("drive torque", "drive_torque_1_nm", f"drive_torque_omega{match[0]:g}_nm", "N m", 1.0)):
        if col not in fx:
            print(f"  {label}: timeseries.csv has no column {col}")
            continue
        r = ref_cols[ref_name][keep]
        y = np.interp(t, fx["t_s"], fx[col])
        peak_ref, peak_fx = float(np.max(np.abs(r))), float(np.max(np.abs(fx[col][fx["t_s"] <= t[-1] + 1e-12])))
        print(f"  {label}: peak |.| flexdeploy {scale * peak_fx:.4f} {unit}, peer {scale * peak_ref:.4f} {unit} "
              f"({100 * (peak_fx - peak_ref) / peak_ref:+.3f} %); at {t[-1]:g} s flexdeploy {scale * y[-1]:.4f} "
              f"{unit}, peer {scale * r[-1]:.4f} {unit}; largest difference over the run "
              f"{100 * float(np.max(np.abs(y - r))) / peak_ref:.3f} % of the peer's peak "
              f"(at t = {t[int(np.argmax(np.abs(y - r)))]:g} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = ap.add_mutually_exclusive_group()
    what.add_argument("--check", action="store_true", help="against a modal model; the model choices' effect")
    what.add_argument("--write-reference", action="store_true", help=f"write {REFERENCE_FILE.name}")
    what.add_argument("--compare", metavar="DIR", type=Path, help="a flexdeploy result directory against the reference")
    ap.add_argument("--omega", type=float, help="Omega [rad/s] of the run compared (default: from DIR/config.toml)")
    ap.add_argument("--reference", type=Path, default=REFERENCE_FILE, help="the reference file compared against")
    ap.add_argument("--elements", type=int, nargs="*", default=list(MESHES), help="meshes of the convergence table")
    ap.add_argument("--dt", type=float, nargs="*", default=list(STEPS_S), help="steps of the convergence table [s]")
    args = ap.parse_args()
    if args.compare is not None:
        compare(args.compare, args.omega, args.reference)
        return
    import exudyn

    print(f"spin-up beam, exudyn {exudyn.__version__}")
    t0 = time.perf_counter()
    if args.check:
        check(CHECK_ELEMENTS, CHECK_DT_S)
    elif args.write_reference:
        write_reference(REFERENCE_FILE)
    else:
        convergence(sorted(args.elements), sorted(args.dt, reverse=True))
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
