"""Sweep throughput: a serial loop in one process against ``flexdeploy.sweep`` on 1 and 2 workers.

    PYTHONPATH=src python benchmarks/sweep_benchmark.py [--cases 64] [--workers 1 2] [--tiny 200]
        [--reduced 500] [--reduced-set KEY=VALUE ...]

The cases are the paper benchmark, flexible (Timoshenko, 8 cubic elements a link, dt 1e-3,
5 s), on an 8 x 8 grid of joint 2's spring stiffness and joint 1's friction torque. The
serial loop builds each model with ``apply_overrides`` and ``model_from_dict`` and calls
``simulate`` (after one untimed run that loads the compiled kernels). Each sweep starts its
own LocalCluster. Printed per line: cases per minute over the cases alone (cluster start
and warm-up apart), the start-up, and the overhead per case beyond ``simulate``:

* in the worker: a case's wall time there minus its ``simulate`` time (model building,
  the row of results);
* in all: (time for the cases x workers / cases) minus the mean ``simulate`` time, which
  adds scheduling, transfer, the client's row writing and idle workers at the end.

``--reduced N`` adds the Monte Carlo example of docs/sweeps.md
(``examples/monte_carlo_tolerances.toml``) with ``samples = N``, at the mode-reduced setting
``--reduced-set`` (default: REDUCED, the setting docs/sweeps.md shows converged against the
full model), in the serial loop and on each number of workers, with the time 10,000 such
cases would take. ``--tiny N`` adds a sweep of N rigid runs of 0.05 s (milliseconds each), where the
overhead is most of the time. The machine's load average is printed: other processes on
the same cores slow every line.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # testkit, at the repository root

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # (before numba is imported; the workers inherit it)

import numpy as np  # noqa: E402

import flexdeploy  # noqa: E402
from flexdeploy.config import apply_overrides, model_from_dict, preset_dict  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REDUCED = ['model.reduction="modes"', "model.modes_per_link=6"]  # the example's dt and scheme
FLEX = {"title": "sweep benchmark", "base": "paper-natural", "mode": "grid", "parameters": [
    {"key": "joints.2.spring_stiffness_nm_per_rad", "start": 0.07, "stop": 0.084, "num": 8},
    {"key": "joints.1.torque_nm", "start": -0.042, "stop": -0.034, "num": 8}]}


def serial(sweep: dict) -> dict:
    from flexdeploy.sweep_file import read_sweep

    spec = read_sweep(sweep)
    base = spec.base_config
    flexdeploy.simulate(model_from_dict(base))  # loads the compiled kernels; not timed
    sims = []
    t0 = time.perf_counter()
    for values in spec.cases():
        result = flexdeploy.simulate(model_from_dict(apply_overrides(base, spec.overrides(values))))
        sims.append(result.summary["wall_s"])
    wall = time.perf_counter() - t0
    n = len(sims)
    overhead_ms = (wall / n - np.mean(sims)) * 1e3
    return {"label": "serial loop, one process", "workers": 1, "wall_s": wall, "startup_s": 0.0,
            "cases_per_minute": n / wall * 60, "simulate_s_mean": float(np.mean(sims)),
            "worker_overhead_ms": overhead_ms, "total_overhead_ms": overhead_ms}


def swept(sweep: dict, workers: int, label: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ds = flexdeploy.sweep(sweep, out=Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
        import json

        s = json.loads(ds.attrs["sweep_summary_json"])
    n = s["cases"]
    return {"label": label, "workers": workers, "wall_s": wall, "startup_s": s["startup_s"],
            "warm_up_s": s["warm_up_s"], "cases_per_minute": s["cases_per_minute"],
            "simulate_s_mean": s["simulate_s_mean"],
            "worker_overhead_ms": (s["case_wall_s_mean"] - s["simulate_s_mean"]) * 1e3,
            "total_overhead_ms": (s["cases_s"] * workers / n - s["simulate_s_mean"]) * 1e3,
            "failed": s["failed"]}


def monte_carlo(samples: int, overrides: list[str]) -> dict:
    """The docs' Monte Carlo example as a dict, ``samples`` cases, ``overrides`` in its ``set``."""
    import tomllib

    mc = tomllib.loads((ROOT / "examples" / "monte_carlo_tolerances.toml").read_text())
    return dict(mc, samples=samples, set=list(mc.get("set", [])) + list(overrides))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=64, help="flexible cases (a square grid; default 64)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--tiny", type=int, default=200, help="rigid 0.05 s cases for the overhead line (0: none)")
    ap.add_argument("--reduced", type=int, default=500,
                    help="cases of the Monte Carlo example at the reduced setting (0: none)")
    ap.add_argument("--reduced-set", nargs="+", default=REDUCED, metavar="KEY=VALUE",
                    help=f"the reduced setting (default: {' '.join(REDUCED)})")
    args = ap.parse_args()
    side = int(round(args.cases ** 0.5))
    flex = dict(FLEX, parameters=[dict(p, num=side) for p in FLEX["parameters"]])
    n = side * side
    lines = []
    if args.cases:
        lines.append(serial(flex))
        for w in args.workers:
            lines.append(swept(flex, w, f"sweep, {w} worker{'s' if w > 1 else ''}"))
    if args.reduced:
        mc = monte_carlo(args.reduced, args.reduced_set)
        what = f"{args.reduced} reduced Monte Carlo cases"
        lines.append({**serial(mc), "label": f"serial loop, {what}"})
        for w in args.workers:
            lines.append(swept(mc, w, f"sweep, {w} worker{'s' if w > 1 else ''}, {what}"))
    if args.tiny:
        tiny = {"base": "paper-natural", "set": ["model.beam_theory=rigid", "solver.t_end_s=0.05"],
                "mode": "grid", "parameters": [{"key": "joints.1.torque_nm", "start": -0.05, "stop": -0.03,
                                                "num": args.tiny}]}
        lines.append({**serial(tiny), "label": f"serial loop, {args.tiny} rigid 0.05 s cases"})
        for w in args.workers:
            lines.append(swept(tiny, w, f"sweep, {w} worker{'s' if w > 1 else ''}, {args.tiny} rigid 0.05 s cases"))
    nominal = preset_dict("paper-natural")
    print(f"\n{n if args.cases else 'no'} flexible cases of the paper benchmark ({nominal['model']['beam_theory']}, "
          f"{nominal['mesh']['elements_per_link']} elements/link, dt {nominal['solver']['dt_s']} s, "
          f"{nominal['solver']['t_end_s']} s); {os.cpu_count()} cores; load average before: {LOAD0}, "
          f"after: {os.getloadavg()[0]:.2f}")
    if args.reduced:
        print(f"reduced Monte Carlo cases: examples/monte_carlo_tolerances.toml with {' '.join(args.reduced_set)}")
    print()
    print("| run | workers | cases/min | 10,000 cases [min] | start-up + warm-up [s] | simulate per case [s] "
          "| overhead in the worker [ms/case] | overhead in all [ms/case] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in lines:
        start = f"{r['startup_s']:.2f}" if r["startup_s"] else "-"
        print(f"| {r['label']} | {r['workers']} | {r['cases_per_minute']:.0f} | {1e4 / r['cases_per_minute']:.1f} "
              f"| {start} | {r['simulate_s_mean']:.4f} "
              f"| {r['worker_overhead_ms']:.1f} | {r['total_overhead_ms']:.1f} | {r['wall_s']:.1f} |")


LOAD0 = f"{os.getloadavg()[0]:.2f}"

if __name__ == "__main__":
    main()
