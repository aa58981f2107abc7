"""The motor-driven deployment (examples/motor_deployment.toml): the drive torque, converged.

    python benchmarks/motor_deployment.py                  # the table
    python benchmarks/motor_deployment.py --figure F.png   # and the figure of docs/drives.md

Joint 1 follows a smooth profile (0 to 90 deg over 3 s, then held), joint 2 unfolds on its
spring and engages a compliant latch. For the example's mesh and step, twice and half the step,
and twice the elements: the peak drive torque before the engagement and after it (the latch
shock as the motor feels it), when, the peak latch torque, and the same run on rigid links
(no structure between the latch and the motor).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from flexdeploy import simulate
from flexdeploy.config import load_model

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parent / "examples" / "motor_deployment.toml"
VARIANTS = {  # (the output every 0.25 ms in each: the peaks are taken over the recorded rows)
    "example (8 el, dt 3.125e-5)": [],
    "dt 6.25e-5": ["solver.dt_s=6.25e-5", "output.every=4"],
    "dt 1.5625e-5": ["solver.dt_s=1.5625e-5", "output.every=16"],
    "16 elements": ["mesh.elements_per_link=16"],
    "rigid links": ['model.beam_theory="rigid"'],
}


def peaks(r) -> dict:
    """The drive torque's peak before and after the engagement, and the latch's."""
    (ev,) = [e for e in r.events if e["kind"] == "engage"]
    tau, t = r["drive_torque_1_nm"], r.t
    before, after = t < ev["t_s"], t >= ev["t_s"]
    kb, ka = np.argmax(np.abs(np.where(before, tau, 0.0))), np.argmax(np.abs(np.where(after, tau, 0.0)))
    (latch,) = r.summary["latches"]
    return {"t_engage": ev["t_s"], "before": tau[kb], "t_before": t[kb], "after": tau[ka], "t_after": t[ka],
            "latch": latch["peak_torque_nm"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", type=Path, help="write the figure of the drive torque to this file")
    args = ap.parse_args()
    runs = {}
    print(f"{'run':<28} {'engage [s]':>10} {'peak drive before [N m] (t)':>28} {'peak drive after [N m] (t)':>28} "
          f"{'peak latch [N m]':>16} {'its/step':>8} {'wall [s]':>8}")
    for name, sets in VARIANTS.items():
        t0 = time.perf_counter()
        r = simulate(load_model(EXAMPLE, sets)[0])
        p = peaks(r)
        print(f"{name:<28} {p['t_engage']:>10.5f} {p['before']:>17.4f} ({p['t_before']:.3f}) "
              f"{p['after']:>18.4f} ({p['t_after']:.3f}) {p['latch']:>16.3f} "
              f"{r.summary['newton_iterations_per_step']:>8.3f} {time.perf_counter() - t0:>8.1f}")
        runs[name] = r
    if args.figure:
        figure(runs, args.figure)


def figure(runs: dict, path: Path) -> None:
    """The drive torque over the run, flexible and rigid; a zoom on the engagement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flex, rigid = runs["example (8 el, dt 3.125e-5)"], runs["rigid links"]
    t_e = next(e["t_s"] for e in flex.events if e["kind"] == "engage")
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), layout="constrained")
    for ax, window in zip(axes, (None, (t_e - 0.05, t_e + 0.6))):
        ax.plot(flex.t, flex["drive_torque_1_nm"], lw=0.9, color="#1f77b4", label="flexible links (example)")
        ax.plot(rigid.t, rigid["drive_torque_1_nm"], lw=1.2, ls="--", color="#d62728", label="rigid links")
        ax.axvline(t_e, color="0.5", lw=0.8, ls=":", label="joint 2 engages its latch")
        ax.set_ylabel("drive torque, joint 1 [N m]")
        ax.grid(alpha=0.3)
        if window is not None:
            ax.set_xlim(*window)
            ax.set_title("at the latch", fontsize=10)
        else:
            ax.set_title("Motor-driven deployment: the torque the motor delivers", fontsize=10)
            ax.legend(fontsize=8, loc="upper left")
    axes[1].set_xlabel("t [s]")
    fig.savefig(path, dpi=150)
    print(f"written: {path}")


if __name__ == "__main__":
    main()
