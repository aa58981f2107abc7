"""``flexdeploy modes [CONFIG] [--set ...] [--deployed] [--locked | --at-time T DIR] [--n N] [--json] [--out DIR]``.

Natural frequencies and mode shapes linearized about a configuration (see
:mod:`flexdeploy.modes`): by default CONFIG's initial (stowed) configuration with every
joint free on its spring; ``--deployed``: the fully latched structure (every joint with a
lock angle latched at it, whatever the initial angles; the others free on their springs);
``--locked``: every joint locked, joint 1 clamping the chain to the ground (with
``--deployed``: the deployed structure clamped); ``--at-time T RESULT_DIR``: the saved
state of a run at time T moving at its rates (a spinning structure's centrifugal terms
in), with the joints latched by then and the driven joints locked.
Prints a table (``--json``: ``{"frequencies_hz": [...]}``); ``--out DIR`` also writes
``modes.csv`` and ``mode_shapes.png`` (or ``.svg``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from ..config import PRESETS, load_model
from ..model import ConfigError
from ._common import atomic_write, check_writable_dir, load_result_dir


def _at_time(args):
    t_text, rdir = args.at_time
    try:
        T = float(t_text)
    except ValueError:
        raise ConfigError("--at-time", t_text, "T must be a time in seconds") from None
    if not math.isfinite(T):
        raise ConfigError("--at-time", t_text, "T must be a finite time in seconds")
    result = load_result_dir(rdir, need_q=True)
    t = np.asarray(result.t, float)
    tol = 1e-9 * max(1.0, abs(t[-1]))
    if T < t[0] - tol or T > t[-1] + tol:
        raise ConfigError("--at-time", t_text, f"T must lie within the run, from {t[0]:g} to {t[-1]:g} s")
    row = int(np.clip(np.searchsorted(t, T + tol, side="right") - 1, 0, t.size - 1))
    locked = {int(e["joint"]) for e in result.events if e["kind"] in ("lock", "engage")
              and float(e["t_s"]) <= T + tol}
    locked |= {i + 1 for i, j in enumerate(result.model.joints) if j.prescribed}  # held by their drives
    return result.model, result.title, result.q[row], result.qd[row], sorted(locked), float(t[row])


def _cmd_modes(args: argparse.Namespace) -> int:
    from .. import modes as md

    if args.n < 1:
        raise ConfigError("--n", args.n, "must be an integer >= 1")
    if args.at_time is not None:
        if args.deployed:
            raise ConfigError("--deployed", "given",
                              "cannot be combined with --at-time (the state comes from RESULT_DIR)")
        if args.config is not None or args.preset is not None or args.set:
            bad = "CONFIG" if args.config is not None else "--preset" if args.preset else "--set"
            raise ConfigError(bad, args.config or args.preset or args.set[0],
                              "cannot be combined with --at-time (the model comes from RESULT_DIR)")
        model, title, q, rates, locked, t_row = _at_time(args)
        where = f"at t = {t_row:.6g} s of the run, moving at its rates (Coriolis terms left out)"
    else:
        model, title = load_model(args.config, args.set, args.preset)
        if args.deployed:
            q, latched = md.deployed(model)
            locked = "all" if args.locked else latched
            where = "at the deployed configuration (every lock angle reached)"
        else:
            q, locked = None, ("all" if args.locked else [])
            where = "at the initial (stowed) configuration"
        rates = None
        where += ", at rest"
    out = Path(args.out) if args.out else None
    if out is not None:
        check_writable_dir("--out", out)
    m = md.modes(model, q, locked, args.n, rates=rates)
    if args.json:
        print(json.dumps({"frequencies_hz": [float(f) for f in m.frequencies_hz]}))
    else:
        locked_txt = ", ".join(map(str, m.locked)) or "none"
        print(f"{title or 'model'}\n  linearized {where}; locked joints: {locked_txt}; "
              f"{m.active.size} coordinates")
        print(md.table(m))
    if out is not None:
        def csv(p: Path) -> None:
            rows = ["mode,frequency_hz,period_s,spring_share"]
            for k, f in enumerate(m.frequencies_hz, start=1):
                rows.append(f"{k},{f:.12g},{(1 / f if f > 0 else float('inf')):.12g},{m.spring_share[k - 1]:.6g}")
            p.write_text("\n".join(rows) + "\n")

        fig = md.figure(model, m, title=title)
        shapes = out / f"mode_shapes.{args.format}"
        atomic_write(shapes, lambda p: fig.savefig(p, dpi=200, format=args.format, bbox_inches="tight"))
        atomic_write(out / "modes.csv", csv)
        if not args.json:
            print(f"  written: {out / 'modes.csv'}, {shapes}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("modes", help="natural frequencies and mode shapes about a configuration",
                       description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", help="TOML configuration file (default: embedded benchmark)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a configuration value (as for flexdeploy run)")
    p.add_argument("--preset", choices=sorted(PRESETS), help="a named embedded configuration")
    p.add_argument("--deployed", action="store_true",
                   help="linearize about the fully latched structure: every joint with a lock angle latched at it")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--locked", action="store_true", help="lock every joint (joint 1 clamps the chain to the ground)")
    g.add_argument("--at-time", nargs=2, metavar=("T", "RESULT_DIR"),
                   help="linearize about the state of a run at time T [s]; joints latched by then are locked")
    p.add_argument("--n", type=int, default=6, metavar="N", help="number of modes (default: 6)")
    p.add_argument("--json", action="store_true", help='print only {"frequencies_hz": [...]}')
    p.add_argument("--out", metavar="DIR", help="also write modes.csv and the mode-shape figure into DIR")
    p.add_argument("--format", choices=("png", "svg"), default="png", help="figure format (default: png)")
    p.set_defaults(func=_cmd_modes)
