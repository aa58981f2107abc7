"""Benchmark table: median wall time over repeats, steps, Newton iterations, us per step.

    python benchmarks/run_benchmarks.py            # the paper case, 8 cubic elements per link
    python benchmarks/run_benchmarks.py --quick    # fewer repeats, coarse cases only
    python benchmarks/run_benchmarks.py --backend numpy   # the numpy reference path of Chain
    python benchmarks/run_benchmarks.py --cold     # also: JIT compile and cold-start times
    python benchmarks/run_benchmarks.py --scaling  # chains of 4-32 links, one subprocess per case (+ --cold)
    python benchmarks/run_benchmarks.py --memory   # peak memory vs t_end (paper case, 5 s and 20 s)

Each case is simulated ``--repeat`` times in this process after one warm-up run of 20
steps (which pays the loading of the compiled kernels); the table reports medians. Not a
test: nothing here can fail on a slow machine. ``--cold`` times whole processes: the
paper case for 20 steps with an empty numba cache (compilation), the same with the cache
filled, and ``flexdeploy run`` of the default benchmark.

``--scaling`` runs accordion-folded chains of 4, 8, 16 and 32 identical Timoshenko panels
(``tests/conftest.py``'s ``chain_model``: 0.5 m x 4 mm panels, 4 cubic elements each, so
25 DOFs per link; dt 1e-3, 1 s) each in a fresh subprocess (warm-up, then ``--repeat``
timed runs); peak memory is that process's ``ru_maxrss`` and its growth over the run
(maxrss after the timed runs minus maxrss after the warm-up); cold start is a second fresh
process that imports flexdeploy and runs the case once (numba cache filled). The exponent
``p`` of ``us/step ~ DOFs^p`` is a log-log least-squares fit over the four cases.

``--memory`` runs the paper case (``output.every = 100``) to 5 s and to 20 s, each in a
fresh subprocess, and prints its peak RSS and the tracemalloc peak of the run (numpy
buffers; the compiled kernels' scratch arrays are not traced but are per call, not per step).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from unittest import mock

import numpy as np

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


def _timed(model, repeat: int):
    """``(result, median wall time [s])`` of ``repeat`` runs of ``model``."""
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate(model)
        walls.append(time.perf_counter() - t0)
    return r, statistics.median(walls)


def run_case(overrides: list[str], repeat: int) -> dict:
    model, _ = load_model(overrides=overrides)
    warm, _ = load_model(overrides=overrides + ["solver.t_end_s=5e-3", "solver.dt_s=2.5e-4"])
    simulate(warm)
    r, wall = _timed(model, repeat)
    s = r.summary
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


SCALING_LINKS = (4, 8, 16, 32)
TESTS = Path(__file__).resolve().parent.parent / "tests"


def scaling_model(n_links: int, t_end: float = 1.0):
    sys.path.insert(0, str(TESTS))
    from conftest import chain_model

    return chain_model(n_links, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=t_end)


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def scaling_case(n_links: int, repeat: int) -> None:
    """Child process of ``--scaling``: one chain, warm-up, timed runs; prints one JSON line."""
    simulate(scaling_model(n_links, t_end=5e-3))
    rss0 = _maxrss_mb()
    r, wall = _timed(scaling_model(n_links), repeat)
    s = r.summary
    rss = _maxrss_mb()
    print(json.dumps({"links": n_links, "dofs": s["n_dof"], "steps": s["steps"],
                      "it_per_step": s["newton_iterations_per_step"], "us_per_step": 1e6 * wall / s["steps"],
                      "wall_s": wall, "locks": len(r.events), "maxrss_mb": rss, "rss_growth_mb": rss - rss0}))


def scaling(repeat: int) -> None:
    me = str(Path(__file__).resolve())
    rows = []
    head = (f"{'case':24s} {'DOFs':>5s} {'steps':>6s} {'it/step':>7s} {'us/step':>8s} {'wall s':>7s} "
            f"{'cold s':>7s} {'peak MB':>8s} {'run +MB':>8s} {'locks':>5s}")
    print(f"scaling: Timoshenko chains, 4 cubic elements/link, dt 1e-3, 1 s; median of {repeat} run(s), "
          "one fresh process per case")
    print(head)
    print("-" * len(head))
    for n in SCALING_LINKS:
        out = subprocess.run([sys.executable, me, "--scaling-case", str(n), "--repeat", str(repeat)],
                             check=True, capture_output=True, text=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        code = (f"import sys, time; t0 = time.perf_counter(); sys.path.insert(0, {str(TESTS)!r}); "
                "import flexdeploy as fd; from conftest import chain_model; "
                f"fd.simulate(chain_model({n}, theory='timoshenko', n_el=4, order=3, dt=1e-3, t_end=1.0))")
        row["cold_s"] = _process_s([sys.executable, "-c", code])
        rows.append(row)
        print(f"{f'chain {n} links 1 s':24s} {row['dofs']:5d} {row['steps']:6d} {row['it_per_step']:7.2f} "
              f"{row['us_per_step']:8.0f} {row['wall_s']:7.2f} {row['cold_s']:7.2f} {row['maxrss_mb']:8.1f} "
              f"{row['rss_growth_mb']:8.1f} {row['locks']:5d}", flush=True)
    x = np.log([r["dofs"] for r in rows])
    y = np.log([r["us_per_step"] for r in rows])
    p, _ = np.polyfit(x, y, 1)
    pairs = ", ".join(f"{math.log(b['us_per_step'] / a['us_per_step']) / math.log(b['dofs'] / a['dofs']):.2f}"
                      for a, b in zip(rows, rows[1:]))
    print(f"fitted exponent: us/step ~ DOFs^{p:.2f} (log-log least squares over {len(rows)} cases; "
          f"successive pairs: {pairs})")


def memory_case(t_end: float) -> None:
    """Child process of ``--memory``: the paper case to ``t_end``; prints one JSON line."""
    warm, _ = load_model(overrides=["solver.t_end_s=5e-3"])
    simulate(warm)
    rss0 = _maxrss_mb()
    model, _ = load_model(overrides=[f"solver.t_end_s={t_end}", "output.every=100"])
    tracemalloc.start()
    t0 = time.perf_counter()
    r = simulate(model)
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = _maxrss_mb()
    print(json.dumps({"t_end": t_end, "steps": r.summary["steps"], "rows": len(r.t), "wall_s": wall,
                      "traced_peak_mb": peak / 2**20, "maxrss_mb": rss, "rss_growth_mb": rss - rss0,
                      "series_mb": (sum(c.nbytes for c in r.columns.values()) + r.q.nbytes + r.qd.nbytes) / 2**20}))


def memory() -> None:
    me = str(Path(__file__).resolve())
    head = (f"{'case':32s} {'steps':>6s} {'rows':>5s} {'wall s':>7s} {'series MB':>9s} {'traced MB':>9s} "
            f"{'peak RSS MB':>11s} {'run +MB':>8s}")
    print("memory: paper case (Timoshenko, 8 cubic el./link, dt 1e-3), output.every = 100, one process each "
          "(tracemalloc on, so wall s is inflated)")
    print(head)
    print("-" * len(head))
    for t_end in (5.0, 20.0):
        out = subprocess.run([sys.executable, me, "--memory-case", str(t_end)],
                             check=True, capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        print(f"{f'paper t_end={t_end:g} s':32s} {r['steps']:6d} {r['rows']:5d} {r['wall_s']:7.2f} "
              f"{r['series_mb']:9.3f} {r['traced_peak_mb']:9.2f} {r['maxrss_mb']:11.1f} {r['rss_growth_mb']:8.1f}",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--backend", choices=["numba", "numpy"], default="numba")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--cases", nargs="*", help="names (substrings) of the cases to run")
    ap.add_argument("--scaling", action="store_true", help="chains of 4-32 links instead of the paper cases")
    ap.add_argument("--memory", action="store_true", help="peak memory, paper case to 5 s and 20 s")
    ap.add_argument("--scaling-case", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--memory-case", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scaling_case:
        return scaling_case(args.scaling_case, args.repeat)
    if args.memory_case:
        return memory_case(args.memory_case)
    if args.backend != "numba":
        mock.patch("flexdeploy.simulate.Chain", functools.partial(Chain, backend=args.backend)).start()
    names = QUICK if args.quick else list(CASES)
    if args.cases:
        names = [n for n in names if any(c in n for c in args.cases)]
    repeat = 1 if args.quick else args.repeat
    if args.cold or args.scaling:
        cold_start()
    if args.scaling or args.memory:
        if args.scaling:
            scaling(repeat)
        if args.memory:
            memory()
        return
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
