"""Accuracy and speed of the component-mode reduction on the paper case (issue 5).

    python benchmarks/reduction_table.py [--modes 1,2,4,6,8] [--repeat 3] [--set solver.dt_s=2.5e-4 ...]

Full model: the embedded benchmark (8 cubic Timoshenko elements per link, 98 DOFs). For
each number of modes per link (plus the two static tip shapes): lock time error, link-1 and
link-2 tip-amplitude error over the 2 s after the lock, link-1 frequency, and the median
warm wall time per step and the speed-up. ``--set SECTION.KEY=VALUE`` (repeatable) applies
to the full and the reduced models alike (e.g. another time step).
"""

from __future__ import annotations

import argparse
import statistics
import time

from flexdeploy import load_model, simulate
from flexdeploy.analysis import after_lock, vibration


def measure(overrides: list[str], repeat: int) -> dict:
    model, _ = load_model(overrides=overrides)
    simulate(model)  # warm-up (compilation, caches)
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate(model)
        walls.append(time.perf_counter() - t0)
    ev = r.events[0]
    win = after_lock(r)
    v = [vibration(r.t[win], r[f"tip_w_{i}_m"][win]) for i in (1, 2)]
    return {"dofs": r.summary["n_dof"], "t": ev["t_s"], "a1": v[0].amplitude, "a2": v[1].amplitude,
            "f1": v[0].frequency_hz, "us": 1e6 * statistics.median(walls) / r.summary["steps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="1,2,4,6,8")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()
    full = measure(args.set, args.repeat)
    print(f"{'model':>14s} {'DOFs':>5s} {'lock t s':>10s} {'d lock s':>9s} {'amp1 err %':>10s} "
          f"{'amp2 err %':>10s} {'f1 Hz':>8s} {'us/step':>8s} {'speed-up':>8s}")
    print(f"{'full':>14s} {full['dofs']:5d} {full['t']:10.5f} {0:9.1e} {0:10.4f} {0:10.4f} {full['f1']:8.4f} "
          f"{full['us']:8.0f} {1:8.2f}")
    for n in [int(x) for x in args.modes.split(",")]:
        r = measure(args.set + ['model.reduction="modes"', f"model.modes_per_link={n}"], args.repeat)
        print(f"{f'{n} modes + 2':>14s} {r['dofs']:5d} {r['t']:10.5f} {r['t'] - full['t']:9.1e} "
              f"{100 * (r['a1'] - full['a1']) / full['a1']:10.4f} {100 * (r['a2'] - full['a2']) / full['a2']:10.4f} "
              f"{r['f1']:8.4f} {r['us']:8.0f} {full['us'] / r['us']:8.2f}", flush=True)


if __name__ == "__main__":
    main()
