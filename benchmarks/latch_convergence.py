"""Latch loads of the paper benchmark with a compliant latch, in mesh and step.

    python benchmarks/latch_convergence.py                      # k = 50 N m/rad, 10 % damping
    python benchmarks/latch_convergence.py --elements 8 16 32 --dt 1e-3 5e-4 2.5e-4 1.25e-4
    python benchmarks/latch_convergence.py --plastic            # the plastic latch's peak moments
    python benchmarks/latch_convergence.py --scheme generalized-alpha --set model.rayleigh_stiffness_s=1e-5

The benchmark (Timoshenko, cubic elements) with joint 2's latch compliant: ``k`` N m/rad and
the damping that gives the latched mode ``--zeta`` of critical (``modes.latch_damping_for``
on the deployed structure of the finest mesh, with the ``--set`` overrides; the same damping
for every mesh). Printed per
mesh and step, over the first second after the engagement: the peak latch torque, the peak
moments at the latched hinge (link 2's root, link 1's tip), the largest ``|M(x)|`` along each
link with its place ``x/l``, and link 1's root moment at its hub. ``--plastic``: the plastic
latch instead (its peak moments over the second after the lock). Not a test.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

import numpy as np  # noqa: E402

from flexdeploy import load_model, modes, simulate  # noqa: E402
from flexdeploy.chain import Chain  # noqa: E402


def latch_damping(k: float, zeta: float, elements: int, overrides: list[str]) -> float:
    """The latch damping for ``zeta`` of critical on the deployed benchmark's latched mode
    (with ``overrides``)."""
    model = load_model(overrides=[*overrides, f"mesh.elements_per_link={elements}", 'joints.2.latch="compliant"',
                                  f"joints.2.latch_stiffness_nm_per_rad={k}"])[0]
    q, latched = modes.deployed(model)
    return modes.latch_damping_for(model, q, latched, 2, zeta)


def loads(overrides: list[str], window_s: float = 1.0) -> dict[str, float]:
    """The peak loads of one run over ``window_s`` after its latch (0 for a missing quantity)."""
    model = load_model(overrides=overrides)[0]
    t_latch = simulate(model.replace(solver=replace(model.solver, stop_at_lock=True))).events[0]["t_s"]
    model = model.replace(solver=replace(model.solver, t_end_s=t_latch + window_s))
    r = simulate(model)
    after = r.t >= t_latch
    out = {"t_latch": t_latch, "status": r.summary["status"]}
    out["latch"] = float(np.max(np.abs(r["latch_torque_2_nm"][after])))
    out["root_2"] = float(np.max(np.abs(r["root_moment_2_nm"][after])))
    out["tip_1"] = float(np.max(np.abs(r["tip_moment_1_nm"][after])))
    out["root_1"] = float(np.max(np.abs(r["root_moment_1_nm"][after])))
    ch = Chain(model, backend="numpy")
    for i, M in enumerate(ch.bending_moments(r.q[after])):
        r_, s = np.unravel_index(int(np.argmax(np.abs(M))), M.shape)
        out[f"max_{i + 1}"] = float(abs(M[r_, s]))
        out[f"x_{i + 1}"] = float(ch.fe[i].moment_x[s] / ch.fe[i].length)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=float, default=50.0, help="latch stiffness [N m/rad]")
    ap.add_argument("--zeta", type=float, default=0.1, help="damping ratio of the latched mode")
    ap.add_argument("--elements", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3, 5e-4, 2.5e-4, 1.25e-4])
    ap.add_argument("--scheme", default="newmark")
    ap.add_argument("--plastic", action="store_true", help="the plastic latch instead")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="more overrides of the benchmark, e.g. model.rayleigh_stiffness_s=1e-5")
    args = ap.parse_args()
    base = [f'solver.scheme="{args.scheme}"', *args.set]
    if not args.plastic:
        c = latch_damping(args.k, args.zeta, max(args.elements), args.set)
        print(f"k = {args.k:g} N m/rad, c = {c:.6g} N m s/rad ({args.zeta:g} of critical on the latched mode, "
              f"{max(args.elements)} elements)")
        base += ['joints.2.latch="compliant"', f"joints.2.latch_stiffness_nm_per_rad={args.k}",
                 f"joints.2.latch_damping_nms_per_rad={c}"]
    head = ("elements", "dt", "latch", "link2 root", "link1 tip", "max |M| 1 (x/l)", "max |M| 2 (x/l)", "link1 root",
            "status")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for n in args.elements:
        for dt in args.dt:
            v = loads(base + [f"mesh.elements_per_link={n}", f"solver.dt_s={dt}"])
            latch = "-" if args.plastic else f"{v['latch']:.4f}"
            print(f"| {n} | {dt:g} | {latch} | {v['root_2']:.4f} | {v['tip_1']:.4f} | {v['max_1']:.4f} "
                  f"({v['x_1']:.3f}) | {v['max_2']:.4f} ({v['x_2']:.3f}) | {v['root_1']:.4f} | {v['status']} |",
                  flush=True)


if __name__ == "__main__":
    main()
