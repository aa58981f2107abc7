"""``flexdeploy paper [--out DIR] [--quick]``: reproduce the paper's §3 (Figs. 3-13, numbers)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import check_writable_dir


def _cmd(args: argparse.Namespace) -> int:
    from ..paper import run_paper

    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    if args.docs:
        from ..paper import write_docs

        check_writable_dir("--docs", Path(args.docs))
        say(f"wrote {write_docs(args.docs, quick=args.quick, progress=say)}")
        return 0
    out = Path(args.out)
    check_writable_dir("--out", out)
    say(f"flexdeploy paper: {'quick' if args.quick else 'full'} reproduction into {out}/")
    run_paper(out, quick=args.quick, progress=say)
    say((out / "summary.md").read_text())
    if args.studies:
        from ..paper import convergence_study, shear_study

        conv = convergence_study(args.quick, progress=say)
        (out / "convergence.md").write_text(conv)
        say(conv)
        shear = shear_study(args.quick, progress=say)
        (out / "shear.md").write_text(shear)
        say(shear)
    return 0


def register(sub) -> None:
    p = sub.add_parser("paper", help="reproduce Na & Kim (2006) section 3: Figs. 3-13, summary.md, report.html")
    p.add_argument("--out", default="paper", help="output directory (default: ./paper)")
    p.add_argument("--quick", action="store_true", help="coarse mesh and step (for tests)")
    p.add_argument("--studies", action="store_true",
                   help="also the convergence study (mesh, step) and the shear study (convergence.md, shear.md)")
    p.add_argument("--docs", metavar="DIR",
                   help="regenerate DIR/paper.md and DIR/paper/*.png: every case, calibration, both studies")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd)
