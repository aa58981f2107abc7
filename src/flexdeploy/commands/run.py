"""``flexdeploy run [CONFIG] [--out DIR] [--set section.key=value ...] [--preset NAME]``.

Simulate a deployment and write its result directory; print a summary (the events, the tip
deflections of flexible links, the energy balance, and a note for each option that has no
effect on the model, which summary.json also lists under "notes")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import PRESETS, load_model
from ..results import check_result_dir
from ._common import check_writable_dir


def _check_outdir(out: Path) -> None:
    """``--out`` may receive a run: a new, empty or result directory, writable."""
    check_result_dir("--out", out)
    check_writable_dir("--out", out)


def _summary_lines(result, out: Path | None) -> list[str]:
    s = result.summary
    lines = [f"flexdeploy {s['version']}: {result.title or 'run'}",
             f"  {s['beam_theory']}, {s['n_links']} links, {s['n_dof']} DOFs; "
             f"{s['steps']} steps, {s['newton_iterations']} Newton iterations "
             f"({s['newton_iterations_per_step']:.2f}/step), {s['wall_s']:.2f} s "
             f"(+ {s.get('compile_s', 0.0):.2f} s compiling or loading the numerical kernels)"]
    for e in result.events:
        th = ", ".join(f"theta_{i + 1} = {e[f'theta_{i + 1}_deg']:.3f} deg" for i in range(s["n_links"]))
        lines.append(f"  t = {e['t_s']:.5f} s: joint {e['joint']} {e['kind']} ({th}); "
                     f"energy lost {e['energy_lost_j']:.4g} J")
    # rigid links do not deflect: their tip deflections are zero by construction
    tips = {} if result.model.beam_theory == "rigid" else s["max_abs_tip_deflection_m"]
    for phase, links in tips.items():
        parts = []
        for k, v in links.items():
            i = int(k.split("_")[1])
            parts.append(f"link {i} {v * 1e3:.3f} mm ({100 * v / result.model.links[i - 1].length_m:.3f} % of l)")
        lines.append(f"  max |tip w| {phase.replace('_', ' ')}: " + ", ".join(parts))
    lines.append(f"  energy balance residual: max {s['energy_residual_max_j']:.3e} J")
    lines += [f"  WARNING: {w}" for w in s.get("warnings", [])]
    lines += [f"  note: {n}" for n in s.get("notes", [])]
    if out is not None:
        lines.append(f"  results in {out}/")
    return lines


def _cmd_run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..simulate import SimulationError, simulate

    out = Path(args.out)
    _check_outdir(out)
    model, title = load_model(args.config, args.set, args.preset)
    progress = not args.quiet and sys.stderr.isatty()
    if not args.quiet:
        from ..compiled import cache_is_warm

        if not cache_is_warm():
            print("flexdeploy: compiling the numerical kernels (first run after installing only; "
                  "about 2 minutes) ...", file=sys.stderr, flush=True)
    try:
        # a state that overflows is diagnosed by the simulation itself (SimulationError):
        # numpy's floating-point warnings on the way would only add lines to the message
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            result = simulate(model, progress=progress)
    except SimulationError as exc:
        print(f"flexdeploy: simulation failed: {exc}", file=sys.stderr)
        return 1
    except (np.linalg.LinAlgError, ArithmeticError) as exc:  # valid inputs, numerically out of reach
        print(f"flexdeploy: simulation failed: {type(exc).__name__} ({exc}) in the numerical solution: the "
              "inputs are valid one by one but numerically extreme together (for example masses or "
              "stiffnesses many orders of magnitude apart)", file=sys.stderr)
        return 1
    result.title = title
    result.write(out)
    if not args.quiet:
        print("\n".join(_summary_lines(result, out)))
    if result.summary["status"] == "failed":
        print(f"flexdeploy: simulation failed: {'; '.join(result.summary['status_reasons'])} "
              f"(results written to {out}/ for inspection)", file=sys.stderr)
        return 1
    return 0


def register(sub) -> None:
    r = sub.add_parser("run", help="simulate a deployment (default: the paper's Table 1 benchmark)",
                       description="Simulate a deployment: read CONFIG (or a preset; default: the paper's "
                       "Table 1 benchmark), apply the --set overrides, run, and write config.toml, "
                       "timeseries.csv, events.csv, summary.json and results.nc (q.npy and qd.npy when "
                       "streamed) into --out. The keys: docs/config-reference.md.")
    r.add_argument("config", nargs="?", help="TOML configuration file (default: embedded benchmark)")
    r.add_argument("--out", default="results", help="output directory (default: ./results)")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a configuration value, e.g. solver.dt_s=2.5e-4 or links.2.thickness_m=0.009")
    r.add_argument("--preset", choices=sorted(PRESETS), help="a named embedded configuration")
    r.add_argument("--quiet", action="store_true", help="print nothing on success, no progress bar")
    r.set_defaults(func=_cmd_run)
