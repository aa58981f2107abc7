"""Monte Carlo sweeps of the same draws against a reference sweep, percentile by percentile.

    python benchmarks/mc_percentiles.py REFERENCE_DIR OTHER_DIR [OTHER_DIR ...] [--resamples 2000]

Each DIR is the output of ``flexdeploy sweep`` of the same sweep file (the same cases) at
another setting, e.g. docs/sweeps.md's Monte Carlo example on the full model and with
``set = ['model.reduction="modes"', "model.modes_per_link=6"]``. For each result column it
prints the 5 %, 50 % and 95 % points of the reference, their sampling error (the standard
deviation of each percentile over bootstrap resamples of the reference's cases), and for
each other sweep its percentiles, their difference from the reference's over that error,
and the largest difference of a case.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

COLUMNS = [("lock_time_2_s", 1.0, "lock time, joint 2 [s]", 5), ("max_tip_w_1_m", 1e3, "peak |tip w|, link 1 [mm]", 3),
           ("max_tip_w_2_m", 1e3, "peak |tip w|, link 2 [mm]", 2),
           ("max_root_moment_1_nm", 1.0, "peak |root moment|, link 1 [N m]", 3),
           ("max_root_moment_2_nm", 1.0, "peak |root moment|, link 2 [N m]", 3)]
POINTS = [5, 50, 95]


def column(out: Path, name: str) -> np.ndarray:
    rows = sorted(csv.DictReader((out / "cases.csv").open()), key=lambda r: int(r["case"]))
    bad = [r["case"] for r in rows if r["status"] == "failed" or r[name] == ""]
    if bad:
        raise SystemExit(f"{out}: case {bad[0]} has no {name} ({len(bad)} such cases)")
    return np.array([float(r[name]) for r in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference", type=Path)
    ap.add_argument("others", type=Path, nargs="+")
    ap.add_argument("--resamples", type=int, default=2000)
    args = ap.parse_args()
    for name, scale, label, digits in COLUMNS:
        ref = column(args.reference, name) * scale
        boot = np.random.default_rng(0).integers(0, ref.size, size=(args.resamples, ref.size))
        se = np.std(np.percentile(ref[boot], POINTS, axis=1), axis=1)
        p_ref = np.percentile(ref, POINTS)

        def fmt(v, sign=""):
            return " / ".join(f"{x:{sign}.{digits}f}" for x in v)

        print(f"\n{label}: {args.reference} {fmt(p_ref)}, sampling error {fmt(se)}")
        for other in args.others:
            x = column(other, name) * scale
            if x.size != ref.size:
                raise SystemExit(f"{other}: {x.size} cases, the reference has {ref.size}")
            p = np.percentile(x, POINTS)
            print(f"  {other}: {fmt(p)}; diff / SE {' / '.join(f'{d:+.2f}' for d in (p - p_ref) / se)}; "
                  f"largest difference of a case {np.abs(x - ref).max():.{digits}f}")


if __name__ == "__main__":
    main()
