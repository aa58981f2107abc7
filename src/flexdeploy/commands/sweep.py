"""``flexdeploy sweep SWEEP.toml [--out DIR] [--workers N | --scheduler ADDRESS] [options]``.

Runs every case of a sweep file (grid, zip, monte-carlo, latin-hypercube; see
docs/sweeps.md) on Dask: a LocalCluster of N single-threaded worker processes (default: the
machine's cores), closed at the end, or the cluster behind ``--scheduler tcp://HOST:PORT``.
Writes DIR/cases.csv, sweep.nc, summary.json, sweep.toml (and cases/NNNN/ with
``--keep-series``). Exit codes: 0 the sweep ran (failed cases are recorded and counted); 2
bad input, one line, before anything is written (a bad sweep file, an address that is not
a Dask scheduler, no worker within --wait-workers, DIR in use by another sweep); 3 the
cluster failed mid-sweep (a lost scheduler): the cases done are kept, and the same command
resumes; 130 interrupted (Ctrl-C), likewise resumable.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ..model import ConfigError

DRY_RUN_SHOWN = 20  # cases listed by --dry-run (the first ones, and the last)


def _dry_run(args: argparse.Namespace) -> int:
    from ..sweep_run import plan

    p = plan(args.sweep_file, out=args.out, rerun_failed=args.rerun_failed, max_cases=args.max_cases)
    spec, n = p.spec, len(p.cases)
    print(f"flexdeploy sweep --dry-run: {spec.title or args.sweep_file} ({spec.mode}): {n} cases, "
          f"{len(p.todo)} to run into {args.out}" + (f" ({n - len(p.todo)} done already)" if len(p.todo) < n else ""))
    for note in spec.notes:
        print(f"  note: {note}")
    shown = p.todo if len(p.todo) <= DRY_RUN_SHOWN else p.todo[:DRY_RUN_SHOWN - 3] + p.todo[-3:]
    print("  " + "  ".join(["case", *spec.keys]))
    for i, c in enumerate(shown):
        if len(shown) < len(p.todo) and i == DRY_RUN_SHOWN - 3:
            print(f"  ... {len(p.todo) - len(shown)} more")
        print("  " + "  ".join([f"{c:4d}", *(f"{v:.6g}" if isinstance(v, float) else str(v) for v in p.cases[c])]))
    workers = args.workers or (None if args.scheduler else os.cpu_count() or 1)
    per = p.nominal_simulate_s
    total = per * len(p.todo)
    where = f"on {workers} worker{'s' if workers != 1 else ''}" if workers else "on one worker"
    estimate = total / workers if workers else total
    print(f"  one nominal run took {per:.3g} s here (status {p.nominal_status}): about {estimate / 60:.3g} min "
          f"{where} for the {len(p.todo)} cases, if each worker has a core and a case takes as long as the nominal")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep_file import read_sweep
    from ..sweep_run import SweepInterrupted, SweepStopped, sweep

    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", args.workers, "must be an integer >= 1")
    if args.workers is not None and args.scheduler is not None:
        raise ConfigError("--workers", args.workers,
                          "cannot be combined with --scheduler (the cluster has its own workers)")
    if args.dry_run:
        return _dry_run(args)
    spec = read_sweep(args.sweep_file, max_cases=args.max_cases)  # checked before any cluster starts
    out = Path(args.out)
    if not args.quiet:
        for note in spec.notes:
            print(f"flexdeploy sweep: note: {note}", file=sys.stderr)
    resume = " ".join(["flexdeploy", "sweep", *sys.argv[2:]]) if sys.argv[1:2] == ["sweep"] else None
    try:
        sweep(args.sweep_file, out=out, workers=args.workers, scheduler=args.scheduler, keep_series=args.keep_series,
              progress=None if not args.quiet else False, quiet=args.quiet, rerun_failed=args.rerun_failed,
              max_cases=args.max_cases, connect_timeout_s=args.connect_timeout, wait_workers_s=args.wait_workers,
              stall_timeout_s=args.stall_timeout, resume_command=resume)
    except SweepInterrupted as exc:
        print(f"flexdeploy sweep: {exc}", file=sys.stderr)
        return 130
    except SweepStopped as exc:
        print(f"flexdeploy sweep: {exc}", file=sys.stderr)
        return 3
    if not args.quiet:
        s = json.loads((out / "summary.json").read_text())
        rate = f", {s['cases_per_minute']:.0f} cases/min" if s.get("cases_per_minute") else ""
        recovered = f", {s['recoveries']} recover{'ies' if s['recoveries'] != 1 else 'y'}" if s["recoveries"] else ""
        print(f"flexdeploy sweep: {spec.title or args.sweep_file} ({spec.mode}): {s['cases']} cases, "
              f"{s['ok']} ok, {s['warning']} warning, {s['failed']} failed, {s['skipped']} already done; "
              f"{s['workers']} worker{'s' if s['workers'] != 1 else ''}, {s['wall_s']:.1f} s{rate}{recovered}")
        if s["failed"] or s["warning"]:
            print(f"  see the status and reason columns of {out / 'cases.csv'}"
                  + (" (--rerun-failed runs the failed cases again)" if s["failed"] else ""))
        print(f"  results in {out}/")
    return 0


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    return v


def register(sub) -> None:
    from ..sweep_file import MAX_CASES

    p = sub.add_parser("sweep", help="run a parameter sweep or Monte Carlo study on Dask",
                       description=__doc__.splitlines()[0])
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file (see docs/sweeps.md)")
    p.add_argument("--out", default="sweep", help="output directory (default: ./sweep)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="worker processes of the LocalCluster (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit to a running Dask scheduler, e.g. tcp://host:8786, instead of a LocalCluster")
    p.add_argument("--keep-series", action="store_true",
                   help="also write each case's full result directory into DIR/cases/NNNN/")
    p.add_argument("--dry-run", action="store_true",
                   help="list the cases and estimate the time from one nominal run; write nothing, start no cluster")
    p.add_argument("--rerun-failed", action="store_true", help="run the failed cases of DIR again (and any not run)")
    p.add_argument("--max-cases", type=int, default=MAX_CASES, metavar="N",
                   help=f"refuse a sweep of more cases (default: {MAX_CASES})")
    p.add_argument("--stall-timeout", type=_seconds, metavar="SECONDS",
                   help="when no case has completed for this long, ask the scheduler where the cases are and "
                        "recover them (default: 4 times the longest case so far, at least 60)")
    p.add_argument("--wait-workers", type=_seconds, default=300.0, metavar="SECONDS",
                   help="wait this long for a worker to join the cluster, then exit 2 (default: 300)")
    p.add_argument("--connect-timeout", type=_seconds, default=10.0, metavar="SECONDS",
                   help="for the scheduler at --scheduler to answer as a Dask scheduler (default: 10)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success, no progress")
    p.set_defaults(func=_cmd_sweep)
