"""``flexdeploy plot RESULT_DIR [RESULT_DIR ...] [--what KIND|all] [--out DIR] [--format png|svg]``.

Writes ``DIR/<kind>.<format>`` (default ``DIR``: ``figures/`` inside the first result
directory). On a sweep directory (``flexdeploy sweep``) it writes the sweep's figures
instead (results against each parameter, heat maps, distributions; flexdeploy.sweep_plots).
Several result directories are overlaid, labelled by ``--label`` or by their
directory names. Everything is rendered before any file is moved into place.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..model import ConfigError
from ._common import check_writable_dir, load_result_dir

WHAT = ("angles", "rates", "tips", "energy", "events", "all")


def _labels(dirs: list[str], given: list[str] | None) -> list[str]:
    if given:
        if len(given) != len(dirs):
            raise ConfigError("--label", ",".join(given),
                              f"give one --label per RESULT_DIR ({len(dirs)} directories, {len(given)} labels)")
        return given
    names = [Path(d).resolve().name or str(d) for d in dirs]
    if len(set(names)) < len(names):
        names = [str(d) for d in dirs]
    return names


def _cmd_plot(args: argparse.Namespace) -> int:
    from ..plotting import save_figures
    from ..sweep_plots import is_sweep_dir

    if args.dpi < 20 or args.dpi > 2000:
        raise ConfigError("--dpi", args.dpi, "must be an integer from 20 to 2000")
    if any(is_sweep_dir(d) for d in args.result_dirs):
        return _plot_sweep(args)
    labels = _labels(args.result_dirs, args.label)
    out = Path(args.out) if args.out else Path(args.result_dirs[0]) / "figures"
    results = [load_result_dir(d) for d in args.result_dirs]
    check_writable_dir("--out", out)
    written = save_figures(results, args.what, out, args.format, labels=labels, dpi=args.dpi)
    if not args.quiet:
        for p in written:
            print(p)
    return 0


def _plot_sweep(args: argparse.Namespace) -> int:
    """A sweep directory (written by flexdeploy sweep): its own figures (flexdeploy.sweep_plots)."""
    from ..sweep_plots import save_sweep_figures
    from ..sweep_table import PartialSweepWarning

    if len(args.result_dirs) != 1:
        raise ConfigError("RESULT_DIR", " ".join(args.result_dirs), "a sweep directory is plotted on its own "
                          "(give one sweep directory)")
    if args.what != "all" or args.label:
        opt = "--what" if args.what != "all" else "--label"
        raise ConfigError(opt, args.what if opt == "--what" else args.label[0],
                          "applies to result directories, not to a sweep directory")
    d = Path(args.result_dirs[0])
    out = Path(args.out) if args.out else d / "figures"
    check_writable_dir("--out", out)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PartialSweepWarning)
        written = save_sweep_figures(d, out, args.format, dpi=args.dpi)
    for note in dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, PartialSweepWarning)):
        print(f"flexdeploy plot: note: {note}", file=sys.stderr)
    for p in written:
        if not args.quiet:
            print(p)
    return 0


def register(sub) -> None:
    p = sub.add_parser("plot", help="figures of one or several result directories (overlaid)",
                       description=__doc__.splitlines()[0])
    p.add_argument("result_dirs", nargs="+", metavar="RESULT_DIR",
                   help="directory written by flexdeploy run (or one sweep directory)")
    p.add_argument("--what", choices=WHAT, default="all", help="which figure (default: all)")
    p.add_argument("--out", help="output directory (default: RESULT_DIR/figures of the first directory)")
    p.add_argument("--format", choices=("png", "svg"), default="png", help="file format (default: png)")
    p.add_argument("--label", action="append", metavar="TEXT", help="legend label, once per RESULT_DIR")
    p.add_argument("--dpi", type=int, default=200, help="resolution of PNG files (default: 200)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_plot)
