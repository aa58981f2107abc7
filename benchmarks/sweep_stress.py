"""Sweeps under stress: the test suite's Monte Carlo sweep many times in a row, and sweeps
whose workers are killed, frozen and restarted while they run.

    PYTHONPATH=src python benchmarks/sweep_stress.py repeat [--runs 50] [--load 2]
    PYTHONPATH=src python benchmarks/sweep_stress.py disturb [--runs 12] [--load 2] [--every 1.0]

``repeat``: as the fixture ``mc_tables`` of tests/test_sweep_run.py does it, a 2-worker
LocalCluster client is open in this process, and each run is the 8-case rigid Monte Carlo
sweep on a 1-worker LocalCluster of its own, then on that 2-worker client.

``disturb``: each run is a 24-case rigid sweep (about 0.2 s a case) on a 2-worker
LocalCluster of the script's, while a thread, every ``--every`` seconds, in turn kills a
worker process holding a case (SIGKILL; the nanny starts a new one), freezes one for 15 s
(SIGSTOP, then SIGCONT), and restarts one (``Client.restart_workers``). The stall timeout is
4 s, so that a freeze at the end of a sweep is recovered (a worker counts as frozen after
10 s without a word to the scheduler).

Every run is watched: one that takes over ``--hang-s`` is a hang (every thread's stack is
printed and the script exits 3). Every table is compared, ``wall_s`` apart, with the
undisturbed one: the same cases run one after another in this process by ``run_case``,
without Dask. ``--load N`` keeps N other processes busy (``while True: pass``) for the whole
script, as a CI machine shared with other jobs. Printed: runs, seconds per run (median and
largest), recoveries, hangs, and tables that differ.
"""

from __future__ import annotations

import argparse
import csv
import faulthandler
import io
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # testkit, at the repository root

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # (before numba is imported; the workers inherit it)

import flexdeploy  # noqa: E402
from flexdeploy.sweep_file import read_sweep  # noqa: E402
from flexdeploy.sweep_table import csv_line, run_case, table_columns  # noqa: E402

MC = {"title": "tolerances", "set": ["model.beam_theory=rigid", "solver.t_end_s=3.5"], "mode": "monte-carlo",
      "samples": 8, "seed": 11, "parameters": [
          {"key": "joints.2.spring_stiffness_nm_per_rad", "distribution": "normal", "mean": 0.0768, "std": 0.00384},
          {"key": "joints.2.pre_rotation_deg", "distribution": "uniform", "low": 58.0, "high": 62.0}]}
SLOW = {"set": ["model.beam_theory=rigid", "solver.t_end_s=3.2", "solver.dt_s=1e-4"],
        "parameters": [{"key": "joints.1.torque_nm", "start": -0.04, "stop": -0.03, "num": 24}]}


def reference(sweep: dict) -> list[dict[str, str]]:
    """The undisturbed table: every case run here, one after another, no Dask."""
    spec = read_sweep(sweep)
    layout = table_columns(spec)
    lines = [csv_line(layout.header)]
    for c, values in enumerate(spec.cases()):
        row = run_case(c, spec.base_config, spec.overrides(values), layout.results)
        row.update(zip(spec.keys, values))
        lines.append(csv_line([row.get(k, "") for k in layout.header]))
    return _without_wall(list(csv.DictReader(io.StringIO("".join(lines)))))


def _without_wall(table):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in table]


def _table(out: Path) -> list[dict[str, str]]:
    with open(out / "cases.csv") as f:
        return _without_wall(list(csv.DictReader(f)))


class Watch:
    """A run that takes longer than ``hang_s`` is a hang: every stack, then exit 3."""

    def __init__(self, hang_s: float, what: str):
        self.done = threading.Event()
        self.hang_s, self.what = hang_s, what

    def __enter__(self):
        def watchdog():
            if not self.done.wait(self.hang_s):
                print(f"{self.what}: HANG after {self.hang_s:g} s", flush=True)
                faulthandler.dump_traceback(all_threads=True)
                os._exit(3)

        threading.Thread(target=watchdog, daemon=True).start()
        return self

    def __exit__(self, *exc):
        self.done.set()


class Tally:
    def __init__(self):
        self.seconds: list[float] = []
        self.recoveries = 0
        self.differ: list[str] = []
        self.disturbances: dict[str, int] = {}
        self.kinds: dict[str, list[float]] = {}

    def add(self, name: str, out: Path, seconds: float, ref, kind: str) -> None:
        self.seconds.append(seconds)
        self.kinds.setdefault(kind, []).append(seconds)
        s = json.loads((out / "summary.json").read_text())
        self.recoveries += s["recoveries"]
        if _table(out) != ref:
            self.differ.append(name)
        print(f"{name}: {seconds:.1f} s, {s['recoveries']} recoveries, "
              f"{'the same table' if _table(out) == ref else 'A DIFFERENT TABLE'}", flush=True)

    def report(self, what: str) -> None:
        print(f"\n{what}: {len(self.seconds)} sweeps, 0 hangs, {self.recoveries} recoveries, "
              f"{len(self.differ)} tables differ from the undisturbed one {self.differ or ''}"
              + (f"; disturbances {self.disturbances}" if self.disturbances else ""))
        for kind, secs in self.kinds.items():
            print(f"  {kind}: {len(secs)} sweeps, {statistics.median(secs):.1f} s median, {max(secs):.1f} s largest")


def repeat(runs: int, hang_s: float, tmp: Path) -> None:
    ref = reference(MC)
    tally = Tally()
    with testkit.local_cluster(2) as client2:
        for i in range(runs):
            for kind, options in (("1 worker (its own LocalCluster)", {"workers": 1}),
                                  ("2 workers (the client kept open)", {"client": client2})):
                name = f"run {i}, {kind}"
                out = tmp / f"run_{i}_{len(options)}_{'client' in options}"
                t0 = time.perf_counter()
                with Watch(hang_s, name):
                    flexdeploy.sweep(MC, out=out, quiet=True, **options)
                tally.add(name, out, time.perf_counter() - t0, ref, kind)
    tally.report("repeat")


def disturb(runs: int, hang_s: float, every_s: float, tmp: Path) -> None:
    ref = reference(SLOW)
    tally = Tally()
    for i in range(runs):
        with testkit.local_cluster(2) as client:
            stop = threading.Event()
            out = tmp / f"disturbed_{i}"
            thread = threading.Thread(target=_disturber, args=(client, stop, every_s, out, tally.disturbances))
            t0 = time.perf_counter()
            thread.start()
            try:
                with Watch(hang_s, f"disturbed run {i}"):
                    flexdeploy.sweep(SLOW, out=out, client=client, quiet=True, stall_timeout_s=4.0)
            finally:
                stop.set()
                thread.join()
            tally.add(f"disturbed run {i}", out, time.perf_counter() - t0, ref, "2 workers, disturbed")
    tally.report("disturb")


def _disturber(client, stop: threading.Event, every_s: float, out: Path, counts: dict[str, int]) -> None:
    """Kill, freeze or restart a worker that holds a case, in turn, every ``every_s``."""
    actions = ["kill", "freeze", "restart"]
    k = random.Random(len(str(out))).randrange(3)
    while not stop.wait(every_s):
        if not (out / "cases.csv").exists():
            continue
        try:
            busy = [w for w, tasks in client.processing().items() if tasks]
            pids = client.run(os.getpid, workers=busy) if busy else {}
        except Exception:  # a worker going or coming: next time
            continue
        if not pids:
            continue
        worker, pid = next(iter(pids.items()))
        action = actions[k % 3]
        k += 1
        try:
            if action == "kill":
                os.kill(pid, signal.SIGKILL)
            elif action == "freeze":
                os.kill(pid, signal.SIGSTOP)
                stop.wait(15.0)
                os.kill(pid, signal.SIGCONT)
            else:
                client.restart_workers([worker], timeout=60)
        except Exception:  # the worker was gone already
            continue
        counts[action] = counts.get(action, 0) + 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("repeat", "disturb"))
    ap.add_argument("--runs", type=int, default=None, help="sweeps (repeat: 50 pairs; disturb: 12)")
    ap.add_argument("--load", type=int, default=0, help="busy processes beside the sweeps (default: none)")
    ap.add_argument("--every", type=float, default=1.0, help="disturb: seconds between disturbances")
    ap.add_argument("--hang-s", type=float, default=240.0, help="a run longer than this is a hang")
    args = ap.parse_args()
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    print(f"{args.mode}: load average {os.getloadavg()[0]:.2f}, {args.load} busy processes beside", flush=True)
    try:
        with tempfile.TemporaryDirectory(prefix="sweep_stress_") as tmp:
            if args.mode == "repeat":
                repeat(args.runs or 50, args.hang_s, Path(tmp))
            else:
                disturb(args.runs or 12, args.hang_s, args.every, Path(tmp))
    finally:
        for p in load:
            p.kill()
            p.wait()
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
