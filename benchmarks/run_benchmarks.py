"""Benchmark table: median wall time over repeats, steps, Newton iterations, us per step.

    python benchmarks/run_benchmarks.py            # the paper case, 8 cubic elements per link
    python benchmarks/run_benchmarks.py --quick    # fewer repeats, coarse cases only

Each case is simulated ``--repeat`` times in this process (the first run also pays any
one-off set-up); the table reports medians. Not a test: nothing here can fail on a slow
machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

from flexdeploy import load_model, simulate

CASES = {
    # name: overrides of the embedded paper benchmark
    "paper timoshenko p1 dt=1e-3": ["solver.dt_s=1e-3", "solver.stop_at_lock=true", "solver.t_end_s=3.5"],
    "paper timoshenko p1 dt=2.5e-4": ["solver.dt_s=2.5e-4", "solver.stop_at_lock=true", "solver.t_end_s=3.5"],
    "paper timoshenko p1+2s dt=1e-3": ["solver.dt_s=1e-3", "solver.t_end_s=4.92"],
    "paper euler-bernoulli p1 dt=1e-3": ['model.beam_theory="euler-bernoulli"', "solver.dt_s=1e-3",
                                         "solver.stop_at_lock=true", "solver.t_end_s=3.5"],
    "paper rigid p1 dt=1e-3": ['model.beam_theory="rigid"', "solver.dt_s=1e-3", "solver.stop_at_lock=true",
                               "solver.t_end_s=3.5"],
}
QUICK = ["paper timoshenko p1 dt=1e-3", "paper rigid p1 dt=1e-3"]


def run_case(overrides: list[str], repeat: int) -> dict:
    model, _ = load_model(overrides=overrides)
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate(model)
        walls.append(time.perf_counter() - t0)
    s = r.summary
    wall = statistics.median(walls)
    return {"dofs": s["n_dof"], "steps": s["steps"], "newton": s["newton_iterations"],
            "it_per_step": s["newton_iterations_per_step"], "us_per_step": 1e6 * wall / s["steps"],
            "wall_s": wall, "lock_t_s": r.events[0]["t_s"] if r.events else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    names = QUICK if args.quick else list(CASES)
    repeat = 1 if args.quick else args.repeat
    head = (f"{'case':36s} {'DOFs':>5s} {'steps':>6s} {'Newton':>7s} {'it/step':>7s} {'us/step':>8s} "
            f"{'wall s':>7s} {'lock t s':>9s}")
    print(f"median of {repeat} run(s)")
    print(head)
    print("-" * len(head))
    for name in names:
        row = run_case(CASES[name], repeat)
        print(f"{name:36s} {row['dofs']:5d} {row['steps']:6d} {row['newton']:7d} {row['it_per_step']:7.2f} "
              f"{row['us_per_step']:8.0f} {row['wall_s']:7.2f} {row['lock_t_s']:9.5f}", flush=True)


if __name__ == "__main__":
    main()
