"""``flexdeploy sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--keep-series]``.

Runs every case of a sweep file (grid, zip, monte-carlo, latin-hypercube; see
docs/sweeps.md) on Dask: a LocalCluster of N single-threaded worker processes (default: the
machine's cores), closed at the end, or the cluster behind ``--scheduler tcp://HOST:PORT``.
Writes DIR/cases.csv, sweep.nc, summary.json, sweep.toml (and cases/NNNN/ with
``--keep-series``). A bad sweep file exits 2 with one line before any case runs; failed
cases are recorded and counted, and the sweep exits 0.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..model import ConfigError


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep_file import read_sweep
    from ..sweep_run import sweep

    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", args.workers, "must be an integer >= 1")
    if args.workers is not None and args.scheduler is not None:
        raise ConfigError("--workers", args.workers,
                          "cannot be combined with --scheduler (the cluster has its own workers)")
    spec = read_sweep(args.sweep_file)  # checked before any cluster starts
    out = Path(args.out)
    progress = not args.quiet and sys.stderr.isatty()
    sweep(args.sweep_file, out=out, workers=args.workers, scheduler=args.scheduler,
          keep_series=args.keep_series, progress=progress)
    if not args.quiet:
        s = json.loads((out / "summary.json").read_text())
        rate = f", {s['cases_per_minute']:.0f} cases/min" if s.get("cases_per_minute") else ""
        print(f"flexdeploy sweep: {spec.title or args.sweep_file} ({spec.mode}): {s['cases']} cases, "
              f"{s['ok']} ok, {s['failed']} failed, {s['skipped']} already done; "
              f"{s['workers']} worker{'s' if s['workers'] != 1 else ''}, "
              f"{s['wall_s']:.1f} s{rate}")
        if s["failed"]:
            print(f"  {s['failed']} case(s) failed: see the status and error columns of {out / 'cases.csv'}")
        print(f"  results in {out}/")
    return 0


def register(sub) -> None:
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
    p.add_argument("--quiet", action="store_true", help="print nothing on success, no progress bar")
    p.set_defaults(func=_cmd_sweep)
