"""Side-by-side peer run: the paper case (phase 1) in flexdeploy and in Exudyn.

    pip install ".[bench]"                       # brings exudyn
    python benchmarks/exudyn_peer.py              # dt 1e-3 and 2.5e-4, median of 3 runs each
    python benchmarks/exudyn_peer.py --dt 1e-3 --repeat 5
    python benchmarks/exudyn_peer.py --phase2     # also 2 s after the latch, side by side
    python benchmarks/exudyn_peer.py --dt 1e-3 --set 'solver.newton_stop="estimate"'   # on flexdeploy's runs

The Exudyn model is built by ``exudyn_common.build_exudyn`` from ``flexdeploy.load_model()[0]``
(the embedded Table 1 benchmark, natural configuration), element by element:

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
from exudyn_common import (
    Watch,
    advance_to_lock,
    build_exudyn,
    phase1_results,
    set_initial,
    simulation_settings,
    solver_counts,
    tip_series,
)

import flexdeploy as fd
from flexdeploy import analysis


def run_exudyn(model, dt: float, n_el: int, t_max: float, watch_state: bool = True, rho: float | None = None):
    """``rho`` None: Newmark trapezoidal rule; else generalized-alpha with that spectral radius.
    Exudyn's adaptive step is left on (its default): at dt 1e-3 the undamped trapezoidal rule
    needs step reductions to converge (reported as the number of steps taken)."""

    peer = build_exudyn(model, n_el)
    watch = Watch(peer.mbs, model, peer.idx)
    if watch_state:
        peer.mbs.SetPreStepUserFunction(watch)
    t0 = time.perf_counter()
    peer.mbs.SolveDynamic(simulation_settings(dt, 0.0, t_max, rho), storeSolver=True)
    wall = time.perf_counter() - t0
    watch.counts = solver_counts(peer.mbs)
    return peer, watch, wall


class _Record:
    """preStepUserFunction: the state after every step, no stop."""

    def __init__(self):
        self.t, self.q, self.v = [], [], []

    def __call__(self, mbs, t):
        self.t.append(mbs.systemData.GetTime())
        self.q.append(mbs.systemData.GetODE2Coordinates())
        self.v.append(mbs.systemData.GetODE2Coordinates_t())
        return True


def run_exudyn_latched(model, dt: float, n_el: int, rho: float | None, after_s: float = 2.0) -> dict:
    """Phase 1 to the crossing, then the latch: restart from the step before the crossing,
    one step to the located lock time (:func:`exudyn_common.advance_to_lock`), switch on the
    latch constraint there (its offset the relative rotation reached, so that it holds the
    joint where it latched) and run ``after_s`` more. The velocity jump is left to Exudyn's
    index-3 solver (the constraint is enforced from the first step on; there is no momentum
    balance)."""
    peer = build_exudyn(model, n_el, latch="rigid")
    mbs, idx = peer.mbs, peer.idx
    t_wall = time.perf_counter()
    lock = advance_to_lock(model, peer, dt, rho)
    watch = lock.watch
    rel = lock.q[watch.i_root2] - lock.q[watch.i_tip1]
    mbs.SetObjectParameter(peer.latches[0], "offset", float(rel))
    mbs.SetObjectParameter(peer.latches[0], "activeConnector", True)
    set_initial(mbs, lock.q, lock.v)
    rec = _Record()
    mbs.SetPreStepUserFunction(rec)
    mbs.SolveDynamic(simulation_settings(dt, lock.t_lock_s, lock.t_lock_s + after_s, rho))
    wall = time.perf_counter() - t_wall
    T, Q = np.array(rec.t), np.array(rec.q)
    rel_after = Q[:, watch.i_root2] - Q[:, watch.i_tip1]
    th1 = Q[:, watch.i1] * model.joints[0].sense + math.radians(model.joints[0].initial_angle_deg)
    w = tip_series(model, idx, Q)
    vib = [analysis.vibration(T, w[i]) for i in range(len(model.links))]
    steps = lock.steps + len(T)
    return lock.phase1 | {"latch_hold_rad": float(np.max(np.abs(rel_after - rel))),
                          "theta1_after_deg": math.degrees(th1[-1]),
                          "t_end": float(T[-1]), "amp": [x.amplitude for x in vib],
                          "freq": [x.frequency_hz for x in vib],
                          "wall_s": wall, "steps": steps, "us_per_step": 1e6 * wall / steps}


def run_flexdeploy(dt: float, repeat: int, order: int = 3, extra: tuple[str, ...] = ()) -> dict:
    ov = [f"solver.dt_s={dt}", "solver.stop_at_lock=true", "solver.t_end_s=3.5", f"mesh.element_order={order}",
          *extra]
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
        peer, watch, wall = run_exudyn(model, dt, n_el, 3.5, rho=rho)
        walls.append(wall)
        res = phase1_results(model, peer.idx, watch)
    # the same number of steps without the Python callback: the C++ core alone
    t_stop = watch.t[-1] + dt
    for _ in range(repeat):
        _, w2, wall = run_exudyn(model, dt, n_el, t_stop, watch_state=False, rho=rho)
        walls_plain.append(wall)
    wall = statistics.median(walls)
    sd = peer.mbs.systemData
    n_coord = sd.ODE2Size() + sd.AEsize()
    return res | {"dofs": n_coord, "ode2": sd.ODE2Size(), "wall_s": wall,
                  "us_per_step": 1e6 * wall / res["steps"],
                  "us_per_step_plain": 1e6 * statistics.median(walls_plain) / w2.counts.steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, nargs="*", default=[1e-3, 2.5e-4])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--elements", type=int, default=8, help="elements per link (both codes)")
    ap.add_argument("--rho", type=float, nargs="*", default=[0.9],
                    help="also run Exudyn's generalized-alpha with these spectral radii (besides Newmark)")
    ap.add_argument("--phase2", action="store_true",
                    help="also 2 s after the latch: Exudyn's latch constraint switched on at the located crossing")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="an override of flexdeploy's runs (phase 1), e.g. 'solver.newton_stop=\"estimate\"'")
    args = ap.parse_args()
    import exudyn

    with_set = " with " + " ".join(args.set) if args.set else ""
    print(f"paper case phase 1 (Table 1, natural configuration), {args.elements} elements per link; "
          f"exudyn {exudyn.__version__}, flexdeploy {fd.__version__}{with_set}; median of {args.repeat} run(s)")
    for dt in args.dt:
        if args.elements != 8:
            raise SystemExit("flexdeploy side uses the embedded mesh (8 elements per link)")
        fx3 = run_flexdeploy(dt, args.repeat, order=3, extra=tuple(args.set))
        fx1 = run_flexdeploy(dt, args.repeat, order=1, extra=tuple(args.set))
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
