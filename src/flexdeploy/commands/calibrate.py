"""``flexdeploy calibrate``: fit the paper's unknown initial angles to its rigid numbers."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..model import ConfigError


def _cmd(args: argparse.Namespace) -> int:
    from importlib import resources

    from ..calibrate import PAPER_FLEXIBLE, PAPER_RIGID, candidates, convention_model, table

    if args.dt <= 0:
        raise ConfigError("--dt", args.dt, "must be > 0")
    senses = (-1,) if args.quick else (-1, 1)
    torques = ("opposing",) if args.quick else ("opposing", "driving", "none")
    print(f"target (paper, rigid model): lock at {PAPER_RIGID['t_lock_s']} s, "
          f"theta_1 = {PAPER_RIGID['theta1_deg']} deg; rigid runs at dt = {args.dt:g} s", flush=True)
    cands = candidates(args.dt, senses, torques)
    print(table(cands))
    best = min(cands, key=lambda c: (c.fit_cost, abs(c.fit_theta_init_deg[1] + 180)))
    th1, th2 = best.fit_theta_init_deg
    print(f"\nbest: joint-2 sense {best.sense2:+d}, tau {best.torque}, theta(0) = ({th1:.6f}, {th2:.6f}) deg")
    if args.write_preset:
        text = resources.files("flexdeploy.benchmarks").joinpath("paper_fitted.toml").read_text("utf-8")
        if best.sense2 != -1 or best.torque != "opposing":
            raise ConfigError("--write-preset", args.write_preset,
                              "the best fit is not the Z-fold/opposing convention the preset describes")
        angles = iter([f"{th1:.9g}", f"{th2:.9g}"])
        text = re.sub(r"initial_angle_deg = [-0-9.eE+]+", lambda m: f"initial_angle_deg = {next(angles)}", text)
        Path(args.write_preset).write_text(text)
        print(f"wrote {args.write_preset}")
    if args.flexible:
        import dataclasses

        from ..paper import numbers
        from ..simulate import simulate

        m = convention_model(best.sense2, best.torque)
        joints = tuple(dataclasses.replace(j, initial_angle_deg=a) for j, a in zip(m.joints, (th1, th2)))
        m = m.replace(joints=joints, solver=dataclasses.replace(m.solver, stop_at_lock=True, t_end_s=4.0))
        n = numbers(simulate(m))
        print("\nflexible (Timoshenko) model from the fitted start, predictions vs the paper:")
        print("| quantity | paper | flexdeploy |\n|---|---|---|")
        print(f"| lock time [s] | {PAPER_FLEXIBLE['t_lock_s']} | {n.t_lock:.4f} |")
        print(f"| theta_1 at lock [deg] | {PAPER_FLEXIBLE['theta1_deg']} | {n.theta1:.2f} |")
        print(f"| max tip w link 1 [% l1] | {PAPER_FLEXIBLE['tip1_pct']} | {n.tip1_pct:.3f} |")
        print(f"| max tip w link 2 [% l2] | {PAPER_FLEXIBLE['tip2_pct']} | {n.tip2_pct:.3f} |")
    return 0


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="fit the paper's unknown initial angles to its rigid lock time and angle")
    p.add_argument("--dt", type=float, default=1e-3, help="time step of the rigid runs [s] (default 1e-3)")
    p.add_argument("--quick", action="store_true", help="only the Z-fold, opposing-torque convention")
    p.add_argument("--flexible", action="store_true",
                   help="then run the flexible model from the best fit and compare with the paper")
    p.add_argument("--write-preset", metavar="PATH", help="write the paper-fitted preset with the fitted angles")
    p.set_defaults(func=_cmd)
