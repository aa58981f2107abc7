"""Benchmark table: median wall time over repeats, steps, Newton iterations, us per step.

    python benchmarks/run_benchmarks.py            # the paper case, 8 cubic elements per link
    python benchmarks/run_benchmarks.py --quick    # fewer repeats, coarse cases only
    python benchmarks/run_benchmarks.py --backend numpy   # the numpy reference path of Chain
    python benchmarks/run_benchmarks.py --cold     # also: JIT compile and cold-start times

Each case is simulated ``--repeat`` times in this process after one warm-up run of 20
steps (which pays the loading of the compiled kernels); the table reports medians. Not a
test: nothing here can fail on a slow machine. ``--cold`` times whole processes: the
paper case for 20 steps with an empty numba cache (compilation), the same with the cache
filled, and ``flexdeploy run`` of the default benchmark.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import subprocess
import sys
import tempfile
import time
from unittest import mock

from flexdeploy import load_model, simulate
from flexdeploy.chain import Chain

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
    warm, _ = load_model(overrides=overrides + ["solver.t_end_s=5e-3", "solver.dt_s=2.5e-4"])
    simulate(warm)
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


def _process_s(code: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(code, check=True, capture_output=True, env={**os.environ, **(env or {})})
    return time.perf_counter() - t0


def cold_start() -> None:
    short = ("import flexdeploy as fd; m, _ = fd.load_model(overrides=['solver.t_end_s=5e-3', "
             "'solver.dt_s=2.5e-4']); fd.simulate(m)")
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = {"NUMBA_CACHE_DIR": cache}
        t_compile = _process_s([sys.executable, "-c", short], env)
        t_cached = _process_s([sys.executable, "-c", short], env)
        t_import = _process_s([sys.executable, "-c", "import flexdeploy"], env)
        t_run = _process_s([sys.executable, "-m", "flexdeploy.cli", "run", "--out", out], env)
    print(f"whole process, 20 steps, empty numba cache (compiles): {t_compile:6.2f} s")
    print(f"whole process, 20 steps, numba cache filled:           {t_cached:6.2f} s")
    print(f"whole process, import flexdeploy only:                 {t_import:6.2f} s")
    print(f"whole process, flexdeploy run (default, 5000 steps):   {t_run:6.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--backend", choices=["numba", "numpy"], default="numba")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--cases", nargs="*", help="names (substrings) of the cases to run")
    args = ap.parse_args()
    if args.backend != "numba":
        mock.patch("flexdeploy.simulate.Chain", functools.partial(Chain, backend=args.backend)).start()
    names = QUICK if args.quick else list(CASES)
    if args.cases:
        names = [n for n in names if any(c in n for c in args.cases)]
    repeat = 1 if args.quick else args.repeat
    if args.cold:
        cold_start()
    head = (f"{'case':36s} {'DOFs':>5s} {'steps':>6s} {'Newton':>7s} {'it/step':>7s} {'us/step':>8s} "
            f"{'wall s':>7s} {'lock t s':>9s}")
    print(f"backend {args.backend}, median of {repeat} run(s)")
    print(head)
    print("-" * len(head))
    for name in names:
        row = run_case(CASES[name], repeat)
        print(f"{name:36s} {row['dofs']:5d} {row['steps']:6d} {row['newton']:7d} {row['it_per_step']:7.2f} "
              f"{row['us_per_step']:8.0f} {row['wall_s']:7.2f} {row['lock_t_s']:9.5f}", flush=True)


if __name__ == "__main__":
    main()
