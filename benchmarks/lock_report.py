"""The lock numbers of the default benchmark, rigid and flexible (issue 3's closing table).

    python benchmarks/lock_report.py [--set section.key=value ...]

Prints, per beam theory: lock time, joint-1 angle and rate just after the lock, energy
lost, joint-1 angle 2 s after the lock, and each link's tip-deflection amplitude (half the
peak-to-peak range), mean and dominant frequency over the 2 s after the lock.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from flexdeploy import load_model, simulate
from flexdeploy.analysis import after_lock, vibration


def report(theory: str, extra: list[str]) -> list[str]:
    model, _ = load_model(overrides=[f'model.beam_theory="{theory}"', *extra])
    t_lock_guess = 2.92  # s: the run must cover 2 s after the lock
    t_end = max(model.solver.t_end_s, t_lock_guess + 2.05)
    model = model.replace(solver=dataclasses.replace(model.solver, t_end_s=t_end))
    r = simulate(model)
    ev = r.events[0]
    t0 = ev["t_s"]
    win = after_lock(r)
    k2 = int(np.argmin(np.abs(r.t - (t0 + 2.0))))
    lines = [f"{theory}: lock t = {t0:.5f} s, theta_1 = {ev['theta_1_deg']:.3f} deg, "
             f"omega_1 before/after = {ev['omega_before_1_deg_s']:.3f}/{ev['omega_after_1_deg_s']:.3f} deg/s, "
             f"energy lost = {ev['energy_lost_j']:.3e} J of {ev['kinetic_before_j']:.5f} J, "
             f"theta_1(t_lock + 2 s) = {r['theta_1_deg'][k2]:.3f} deg (t = {r.t[k2]:.4f} s)"]
    for i in range(1, model.n_links + 1):
        if theory == "rigid":
            continue
        v = vibration(r.t[win], r[f"tip_w_{i}_m"][win])
        L = model.links[i - 1].length_m
        lines.append(f"   link {i}: tip w after lock: amplitude {v.amplitude * 1e3:.3f} mm "
                     f"({100 * v.amplitude / L:.3f} % of l), mean {v.mean * 1e3:.3f} mm, "
                     f"max |w| {v.max_abs * 1e3:.3f} mm, dominant frequency {v.frequency_hz:.3f} Hz")
    ph1 = r["phase"] == 1
    for i in range(1, model.n_links + 1):
        if theory != "rigid":
            L = model.links[i - 1].length_m
            w = np.abs(r[f"tip_w_{i}_m"][ph1]).max()
            lines.append(f"   link {i}: max |tip w| in phase 1 = {w * 1e3:.3f} mm ({100 * w / L:.3f} % of l)")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--theories", default="rigid,timoshenko,euler-bernoulli")
    args = ap.parse_args()
    for th in args.theories.split(","):
        print("\n".join(report(th, args.set)), flush=True)


if __name__ == "__main__":
    main()
