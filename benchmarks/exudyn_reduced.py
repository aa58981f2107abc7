"""Equal accuracy, side by side: the mode-reduced flexdeploy model against Exudyn.

    pip install ".[bench]"                        # brings exudyn
    python benchmarks/exudyn_reduced.py           # 5 alternating rounds
    python benchmarks/exudyn_reduced.py --rounds 9 --elements 4
    python benchmarks/exudyn_reduced.py --set 'solver.newton_stop="estimate"'   # on every reduced run

The whole deployment of the paper benchmark to 4.9 s: phase 1, the latch of joint 2 at
2.92 s, and 2 s after it. Exudyn: ``ObjectBeamGeometricallyExact2D``, ``--elements`` a link
(4), h 1e-3, generalized-alpha with ``--rho`` (0.9; its Newmark rule stops in phase 2 at
4 elements), the latch a constraint switched on at the located crossing
(``exudyn_peer.run_exudyn_latched``); timed from building its model to the end. flexdeploy:
the reduced settings below (``model.reduction = "modes"``), each timed from
``load_model`` to the result of ``simulate`` (set-up included: the FE matrices and modes,
the layout, the first steps, the lock), after one warm-up run that loads the compiled
kernels. The two alternate, round by round; medians are printed.

Accuracy against the converged full flexdeploy model (8 cubic Timoshenko elements a link,
dt 1.25e-4): the lock time, and the tip amplitudes of links 1 and 2 over the 2 s after the
lock. A setting *meets the accuracy* with the lock within 1 ms and both amplitudes within 5 %.
Not a test (CI does not install Exudyn).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

from exudyn_peer import run_exudyn_latched  # noqa: E402

import flexdeploy as fd  # noqa: E402
from flexdeploy import analysis  # noqa: E402

SETTINGS = {
    "1 mode + 2, dt 4e-3, g-alpha": ["model.modes_per_link=1", "solver.dt_s=4e-3",
                                     'solver.scheme="generalized-alpha"'],
    "1 mode + 2, dt 8e-3, g-alpha": ["model.modes_per_link=1", "solver.dt_s=8e-3",
                                     'solver.scheme="generalized-alpha"'],
    "2 modes + 2, dt 1e-2, g-alpha": ["model.modes_per_link=2", "solver.dt_s=1e-2",
                                      'solver.scheme="generalized-alpha"'],
    "2 modes + 2, dt 1e-2, Newmark": ["model.modes_per_link=2", "solver.dt_s=1e-2"],
    "6 modes + 2, dt 1e-3, Newmark": ["model.modes_per_link=6"],
}
T_END = 4.9


def flexdeploy_run(overrides: list[str]) -> tuple[float, dict]:
    t0 = time.perf_counter()
    r = fd.simulate(fd.load_model(overrides=overrides + [f"solver.t_end_s={T_END}"])[0])
    wall = time.perf_counter() - t0
    win = analysis.after_lock(r)
    amps = [analysis.vibration(r.t[win], r[f"tip_w_{i}_m"][win]).amplitude for i in (1, 2)]
    return wall, {"lock_t_s": r.events[0]["t_s"], "amp": amps, "steps": r.summary["steps"]}


def errors(res: dict, ref: dict) -> tuple[float, list[float]]:
    return res["lock_t_s"] - ref["lock_t_s"], [100 * (a - b) / b for a, b in zip(res["amp"], ref["amp"])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--elements", type=int, default=4, help="Exudyn's elements per link")
    ap.add_argument("--rho", type=float, default=0.9, help="Exudyn's generalized-alpha spectral radius")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="an override of the reduced runs, e.g. 'solver.newton_stop=\"estimate\"'")
    args = ap.parse_args()
    import exudyn

    _, ref = flexdeploy_run(["solver.dt_s=1.25e-4"])
    reduced = {name: ['model.reduction="modes"', *ov, *args.set] for name, ov in SETTINGS.items()}
    for ov in reduced.values():
        flexdeploy_run(ov)  # warm-up: the compiled kernels of each setting loaded
    model = fd.load_model(overrides=["solver.dt_s=1e-3"])[0]
    walls: dict[str, list[float]] = {"exudyn": [], **{k: [] for k in reduced}}
    results: dict[str, dict] = {}
    for rnd in range(args.rounds):
        order = ["exudyn", *reduced] if rnd % 2 == 0 else [*reduced, "exudyn"]
        for name in order:
            if name == "exudyn":
                t0 = time.perf_counter()
                results[name] = run_exudyn_latched(model, 1e-3, args.elements, args.rho)
                walls[name].append(time.perf_counter() - t0)
            else:
                wall, results[name] = flexdeploy_run(reduced[name])
                walls[name].append(wall)
    peer = statistics.median(walls["exudyn"])
    print(f"paper benchmark to {T_END} s (latch included); exudyn {exudyn.__version__} ({args.elements} GE2D "
          f"elements a link, h 1e-3, generalized-alpha {args.rho:g}), flexdeploy {fd.__version__}; medians of "
          f"{args.rounds} alternating rounds; load average {os.getloadavg()[0]:.2f}"
          f"{'; reduced runs with ' + ' '.join(args.set) if args.set else ''}")
    print(f"converged full model (dt 1.25e-4): lock {ref['lock_t_s']:.5f} s, amplitudes "
          f"{1e3 * ref['amp'][0]:.3f}, {1e3 * ref['amp'][1]:.3f} mm")
    print(f"{'':32s} {'steps':>6s} {'run ms':>8s} {'x faster':>8s} {'lock err s':>10s} {'amp errs %':>15s}  meets")
    for name in walls:
        dt_lock, amp = errors(results[name], ref)
        ok = abs(dt_lock) <= 1e-3 and all(abs(a) <= 5 for a in amp)
        w = statistics.median(walls[name])
        print(f"{name:32s} {results[name]['steps']:6d} {1e3 * w:8.1f} {peer / w:8.1f} {dt_lock:+10.1e} "
              f"{amp[0]:+7.2f} {amp[1]:+7.2f}  {'yes' if ok else 'no'}")


if __name__ == "__main__":
    main()
