"""Benchmark table: medians over repeats, one fresh process per case (not a timed test).

    python benchmarks/run_benchmarks.py            # paper case: 3 beam theories x dt 1e-3, 2.5e-4 x p1, p1+2s
    python benchmarks/run_benchmarks.py --quick    # two cases, one run each
    python benchmarks/run_benchmarks.py --cases "timoshenko p1 "   # names containing a substring
    python benchmarks/run_benchmarks.py --backend numpy   # the numpy reference path of Chain
    python benchmarks/run_benchmarks.py --cold     # also: JIT compile and cold-start times
    python benchmarks/run_benchmarks.py --scaling  # chains of 2-32 links (+ --cold)
    python benchmarks/run_benchmarks.py --memory   # memory vs t_end, in memory and streamed
    python benchmarks/run_benchmarks.py --compile-times   # compile time per kernel group, empty cache
    python benchmarks/run_benchmarks.py --against ../old  # this code against another checkout, alternating
    python benchmarks/run_benchmarks.py --against . --against-env FLEXDEPLOY_PLAIN_NUMBA=1  # the private option's worth

Every case runs in a fresh subprocess: one warm-up run of 20 steps (which pays the loading
of the compiled kernels), then ``--repeat`` timed runs; the row gives the medians, the
Newton iterations (linear solves) and Newton-matrix factorizations per step, and the
process's peak RSS (``ru_maxrss``; Python, numpy, numba and the loaded kernels are ~170 MB
of it). "cold s" is a second fresh process that imports flexdeploy, builds the case and
runs it once (numba cache filled). The paper cases use 8 cubic elements per link (98 DOFs);
"p1" stops at the lock, "p1+2s" runs 2 s past it.

``--cold`` times whole processes: 20 steps with an empty numba cache (compilation), the
same with the cache filled, ``import flexdeploy`` alone and ``flexdeploy run`` of the
default benchmark.

``--scaling`` runs accordion-folded chains of 2, 4, 8, 16 and 32 identical Timoshenko panels
(``testkit.chain_model``: 0.5 m x 4 mm panels, 4 cubic elements each, so
25 DOFs per link; dt 1e-3, 1 s) and fits ``us/step ~ DOFs^p`` (log-log least squares).

``--memory`` runs the paper case with every step kept to 5 s and to 20 s, in memory and
with ``output.stream = true``, each in a fresh subprocess, and prints the tracemalloc peak
of the run (numpy buffers included) and the process's peak RSS.

``--compile-times`` prints the compile time of each kernel group from an empty numba cache
(the entry points the default benchmark uses, compiled explicitly, callees first) and the
time to load them from the filled cache; see ``benchmarks/compile_times.py``.

``--against CHECKOUT`` times the cases (the paper cases and the 8- and 32-link chains, or
``--cases``) in this tree and in another checkout of flexdeploy (its ``src`` and its own
``benchmarks/run_benchmarks.py --case-child``, with a numba cache of its own), alternating
case by case over ``--rounds`` rounds (the order of the two flips every round), so that both
see the same minutes of a machine whose speed drifts; it prints the medians over the rounds
with their ranges, the Newton iterations and factorizations per step of both, and the
difference of the lock times.
``--against-env NAME=VALUE`` sets environment variables of the other tree's processes
(``--against . --against-env FLEXDEPLOY_PLAIN_NUMBA=1``: this code without its private
numba option).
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

import numpy as np  # noqa: E402

from flexdeploy import load_model, simulate  # noqa: E402
from flexdeploy.chain import Chain  # noqa: E402


def _paper_cases() -> dict[str, list[str]]:
    """name -> overrides of the embedded paper benchmark: every beam theory at both steps,
    phase 1 (stop at the lock) and phase 1 + 2 s after it; and Timoshenko phase 1 with the
    kept Newton matrix."""
    out = {}
    for theory in ("timoshenko", "euler-bernoulli", "rigid"):
        for dt in ("1e-3", "2.5e-4"):
            base = [f'model.beam_theory="{theory}"', f"solver.dt_s={dt}"]
            out[f"paper {theory} p1 dt={dt}"] = base + ["solver.stop_at_lock=true", "solver.t_end_s=3.5"]
            out[f"paper {theory} p1+2s dt={dt}"] = base + ["solver.t_end_s=4.92"]
    for dt in ("1e-3", "2.5e-4"):  # the opt-in modified Newton (solver.newton_matrix = "reuse")
        out[f"paper timoshenko p1 dt={dt} reuse"] = [f"solver.dt_s={dt}", "solver.stop_at_lock=true",
                                                      "solver.t_end_s=3.5", 'solver.newton_matrix="reuse"']
    return out


CASES = _paper_cases()
QUICK = ["paper timoshenko p1 dt=1e-3", "paper rigid p1 dt=1e-3"]


def _timed(model, repeat: int):
    """``(result, median wall time [s])`` of ``repeat`` runs of ``model``."""
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate(model)
        walls.append(time.perf_counter() - t0)
    return r, statistics.median(walls)


def _case_model(name: str, t_end: float | None = None):
    if name.startswith("chain "):
        return scaling_model(int(name.split()[1]), t_end=1.0 if t_end is None else t_end)
    over = CASES[name] + ([f"solver.t_end_s={t_end}"] if t_end is not None else [])
    return load_model(overrides=over)[0]


def case_child(name: str, repeat: int, backend: str) -> None:
    """Child process of the table: warm-up, ``repeat`` timed runs; prints one JSON line."""
    if backend != "numba":
        mock.patch("flexdeploy.simulate.Chain", functools.partial(Chain, backend=backend)).start()
    simulate(_case_model(name, t_end=5e-3))
    rss0 = _maxrss_mb()
    r, wall = _timed(_case_model(name), repeat)
    s = r.summary
    print(json.dumps({"dofs": s["n_dof"], "steps": s["steps"], "newton": s["newton_iterations"],
                      "it_per_step": s["newton_iterations_per_step"],
                      "fact_per_step": s.get("newton_matrix_factorizations", 0) / max(s["steps"], 1),
                      "us_per_step": 1e6 * wall / s["steps"], "wall_s": wall,
                      "lock_t_s": r.events[0]["t_s"] if r.events else float("nan"),
                      "maxrss_mb": _maxrss_mb(), "rss_growth_mb": _maxrss_mb() - rss0}))


def run_case(name: str, repeat: int, backend: str = "numba") -> dict:
    """One row of the table: a timed child process, and a second fresh process that runs
    the case once from ``import flexdeploy`` (cold start, numba cache filled)."""
    me = str(Path(__file__).resolve())
    out = subprocess.run([sys.executable, me, "--case-child", name, "--repeat", str(repeat), "--backend", backend],
                         check=True, capture_output=True, text=True).stdout
    row = json.loads(out.strip().splitlines()[-1])
    code = (f"import sys; sys.path.insert(0, {str(Path(me).parent)!r}); import run_benchmarks as rb; "
            f"rb.simulate(rb._case_model({name!r}))")
    row["cold_s"] = _process_s([sys.executable, "-c", code])
    return row


HEAD = (f"{'case':36s} {'DOFs':>5s} {'steps':>6s} {'it/step':>7s} {'fact/st':>7s} {'us/step':>8s} {'wall s':>7s} "
        f"{'cold s':>7s} {'peak MB':>8s} {'lock t s':>9s}")


def _line(name: str, row: dict) -> str:
    return (f"{name:36s} {row['dofs']:5d} {row['steps']:6d} {row['it_per_step']:7.2f} {row['fact_per_step']:7.2f} "
            f"{row['us_per_step']:8.1f} {row['wall_s']:7.2f} {row['cold_s']:7.2f} {row['maxrss_mb']:8.1f} "
            f"{row['lock_t_s']:9.5f}")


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


SCALING_LINKS = (2, 4, 8, 16, 32)


def scaling_model(n_links: int, t_end: float = 1.0):
    return testkit.chain_model(n_links, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=t_end)


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def scaling(repeat: int) -> None:
    print(f"scaling: Timoshenko chains, 4 cubic elements/link, dt 1e-3, 1 s; median of {repeat} run(s), "
          "one fresh process per case")
    print(HEAD)
    print("-" * len(HEAD))
    rows = []
    for n in SCALING_LINKS:
        name = f"chain {n} links 1 s"
        row = run_case(f"chain {n}", repeat)
        rows.append(row)
        print(_line(name, row), flush=True)
    x = np.log([r["dofs"] for r in rows])
    y = np.log([r["us_per_step"] for r in rows])
    p, _ = np.polyfit(x, y, 1)
    p4, _ = np.polyfit(x[1:], y[1:], 1)
    pairs = ", ".join(f"{math.log(b['us_per_step'] / a['us_per_step']) / math.log(b['dofs'] / a['dofs']):.2f}"
                      for a, b in zip(rows, rows[1:]))
    print(f"fitted exponent: us/step ~ DOFs^{p:.2f} (log-log least squares over {len(rows)} cases, "
          f"{SCALING_LINKS[0]} to {SCALING_LINKS[-1]} links; {p4:.2f} from {SCALING_LINKS[1]} links; "
          f"successive pairs: {pairs})")


def memory_case(t_end: float, stream: bool) -> None:
    """Child process of ``--memory``: the paper case to ``t_end``, every step kept, in
    memory or streamed (``output.stream``); prints one JSON line."""
    extra = ["output.every=1", f"output.stream={'true' if stream else 'false'}"]
    warm, _ = load_model(overrides=["solver.t_end_s=5e-3"] + extra)
    simulate(warm)
    rss0 = _maxrss_mb()
    model, _ = load_model(overrides=[f"solver.t_end_s={t_end}"] + extra)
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
    head = (f"{'case':32s} {'steps':>6s} {'rows':>6s} {'wall s':>7s} {'series MB':>9s} {'traced MB':>9s} "
            f"{'peak RSS MB':>11s} {'run +MB':>8s}")
    print("memory: paper case (Timoshenko, 8 cubic el./link, dt 1e-3), every step kept, one process each "
          "(tracemalloc on, so wall s is inflated)")
    print(head)
    print("-" * len(head))
    for stream in (False, True):
        for t_end in (5.0, 20.0):
            cmd = [sys.executable, me, "--memory-case", str(t_end)] + (["--stream"] if stream else [])
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            label = f"paper t_end={t_end:g} s {'streamed' if stream else 'in memory'}"
            print(f"{label:32s} {r['steps']:6d} {r['rows']:6d} {r['wall_s']:7.2f} {r['series_mb']:9.2f} "
                  f"{r['traced_peak_mb']:9.2f} {r['maxrss_mb']:11.1f} {r['rss_growth_mb']:8.1f}", flush=True)


def against(other: Path, names: list[str], repeat: int, rounds: int, other_env: dict[str, str]) -> None:
    """The ``--against`` table: this tree and ``other`` alternating (see the module notes);
    ``other_env``: environment variables of the other tree's processes only."""
    trees = {"this": (ROOT, testkit.use_source_keyed_numba_cache() or os.environ.get("NUMBA_CACHE_DIR")),
             "other": (other, Path(tempfile.mkdtemp(prefix="flexdeploy-against-")))}

    def child(tree: str, name: str) -> dict:
        root, cache = trees[tree]
        env = {**os.environ, "PYTHONPATH": str(root / "src"), "NUMBA_CACHE_DIR": str(cache),
               **(other_env if tree == "other" else {})}
        out = subprocess.run([sys.executable, str(root / "benchmarks" / "run_benchmarks.py"), "--case-child", name,
                              "--repeat", str(repeat), "--backend", "numba"], env=env, check=True,
                             capture_output=True, text=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    for tree in trees:  # compile (or load) each tree's kernels for every case first: not timed
        for name in names:
            child(tree, name)
    rows: dict[tuple[str, str], list[dict]] = {}
    for rnd in range(rounds):
        for name in names:
            for tree in (("other", "this") if rnd % 2 == 0 else ("this", "other")):
                rows.setdefault((name, tree), []).append(child(tree, name))
    env_text = " ".join(f"{k}={v}" for k, v in other_env.items())
    print(f"this tree against {other} {env_text}: us/step, median of {rounds} alternating processes (range), "
          f"each the median of {repeat} runs")
    head = (f"{'case':36s} {'DOFs':>5s} {'this':>22s} {'other':>22s} {'change':>7s}  {'it/step':>11s} "
            f"{'fact/step':>11s} {'|d lock t| s':>12s}")
    print(head)
    print("-" * len(head))
    for name in names:
        a = [r["us_per_step"] for r in rows[(name, "this")]]
        b = [r["us_per_step"] for r in rows[(name, "other")]]
        ra, rb = rows[(name, "this")][0], rows[(name, "other")][0]
        ma, mb = statistics.median(a), statistics.median(b)
        dlock = abs(ra["lock_t_s"] - rb["lock_t_s"])
        print(f"{name:36s} {ra['dofs']:5d} {ma:9.2f} ({min(a):.1f}-{max(a):.1f}) {mb:9.2f} ({min(b):.1f}-{max(b):.1f}) "
              f"{100 * (ma / mb - 1):+6.1f}%  {ra['it_per_step']:5.3f}/{rb['it_per_step']:5.3f} "
              f"{ra['fact_per_step']:5.3f}/{rb['fact_per_step']:5.3f} {dlock:12.1e}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--backend", choices=["numba", "numpy"], default="numba")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--cases", nargs="*", help="names (substrings) of the cases to run")
    ap.add_argument("--scaling", action="store_true", help="chains of 4-32 links instead of the paper cases")
    ap.add_argument("--memory", action="store_true", help="peak memory, paper case to 5 s and 20 s")
    ap.add_argument("--compile-times", action="store_true",
                    help="compile time of each kernel group from an empty numba cache")
    ap.add_argument("--against", type=Path, metavar="CHECKOUT",
                    help="time this tree against another checkout of flexdeploy, alternating")
    ap.add_argument("--rounds", type=int, default=3, help="with --against: alternating rounds")
    ap.add_argument("--against-env", nargs="*", default=[], metavar="NAME=VALUE",
                    help="with --against: environment of the other tree's processes (FLEXDEPLOY_PLAIN_NUMBA=1)")
    ap.add_argument("--case-child", help=argparse.SUPPRESS)
    ap.add_argument("--memory-case", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case_child:
        return case_child(args.case_child, args.repeat, args.backend)
    if args.memory_case:
        return memory_case(args.memory_case, args.stream)
    if args.compile_times:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import compile_times

        return compile_times.report()
    names = QUICK if args.quick else list(CASES)
    if args.cases:
        names = [n for n in names if any(c in n for c in args.cases)]
    repeat = 1 if args.quick else args.repeat
    if args.against:
        chains = [] if args.quick else [c for c in ("chain 8", "chain 32")
                                        if not args.cases or any(x in c for x in args.cases)]
        other_env = dict(kv.split("=", 1) for kv in args.against_env)
        return against(args.against.resolve(), names + chains, repeat, args.rounds, other_env)
    if args.cold or args.scaling:
        cold_start()
    if args.scaling or args.memory:
        if args.scaling:
            scaling(repeat)
        if args.memory:
            memory()
        return
    print(f"backend {args.backend}, median of {repeat} run(s) after a warm-up, one fresh process per case; "
          "cold s: a second fresh process, import to end of one run (numba cache filled)")
    print(HEAD)
    print("-" * len(HEAD))
    for name in names:
        print(_line(name, run_case(name, repeat, args.backend)), flush=True)


if __name__ == "__main__":
    main()
