"""``flexdeploy animate RESULT_DIR [--out deploy.gif|deploy.mp4] [--exaggerate K] [--fps N] [--speed S]``.

Renders the deforming chain (see :mod:`flexdeploy.animate`); the default output is
``deploy.gif`` inside RESULT_DIR. A progress bar is shown on a terminal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import check_writable_file, load_result_dir


def _factor(text: str) -> float | str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        from ..model import ConfigError

        raise ConfigError("--exaggerate", text, 'must be a number >= 0 or "auto"') from None


def _cmd_animate(args: argparse.Namespace) -> int:
    from ..animate import check_arguments, render

    out = Path(args.out) if args.out else Path(args.result_dir) / "deploy.gif"
    args.exaggerate = _factor(args.exaggerate)
    check_arguments(out, args.exaggerate, args.fps, args.speed)
    result = load_result_dir(args.result_dir, need_q=True)
    check_writable_file("--out", out)
    progress = not args.quiet and sys.stderr.isatty()
    render(result, out, exaggerate=args.exaggerate, fps=args.fps, speed=args.speed, dpi=args.dpi,
           progress=progress)
    if not args.quiet:
        print(out)
    return 0


def register(sub) -> None:
    p = sub.add_parser("animate", help="animation (GIF or MP4) of the deforming chain",
                       description=__doc__.splitlines()[0])
    p.add_argument("result_dir", metavar="RESULT_DIR", help="directory written by flexdeploy run")
    p.add_argument("--out", help="output file, .gif or .mp4 (default: RESULT_DIR/deploy.gif)")
    p.add_argument("--exaggerate", default="auto", metavar="K",
                   help='scale of the transverse deflection, the links keep their length (1 = true scale; '
                        'default "auto": a round factor that draws the largest tip deflection at about '
                        "10 %% of its link)")
    p.add_argument("--fps", type=float, default=25.0, metavar="N", help="frames per second (default: 25)")
    p.add_argument("--speed", type=float, default=1.0, metavar="S",
                   help="simulated seconds per second of video (default: 1)")
    p.add_argument("--dpi", type=int, default=100, help="resolution (default: 100, i.e. 640 px wide)")
    p.add_argument("--quiet", action="store_true", help="print nothing, no progress bar")
    p.set_defaults(func=_cmd_animate)
