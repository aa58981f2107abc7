"""The spin-up beam (examples/spin_up.toml): convergence in mesh and step, and the peer.

    python benchmarks/spin_up_convergence.py                 # the tables (both Omega)
    python benchmarks/spin_up_convergence.py --figure F.png  # and the figure of docs/drives.md

For Omega = 4 and 6 rad/s: the peak of the tip's deflection in the hub frame (``tip_w_1_m``)
and its value at 30 s, with geometric stiffening, on Euler-Bernoulli meshes of 4 to 32
elements and steps of 2e-2 to 2.5e-3 s; each against the geometrically exact beam of
Exudyn (benchmarks/data/spinup_exudyn.csv, from ``benchmarks/exudyn_spinup.py
--write-reference``): the largest difference over the run, in % of the peer's peak. Then
the same runs without stiffening, which diverge (their verdict and its reason).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from flexdeploy import simulate
from flexdeploy.config import load_model

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parent / "examples" / "spin_up.toml"
PEER = HERE / "data" / "spinup_exudyn.csv"
MESHES = (4, 8, 16, 32)
STEPS = (2e-2, 1e-2, 5e-3, 2.5e-3)


def peer() -> dict:
    """``{"t": ..., 4.0: tip_w, 6.0: tip_w}`` of the stored Exudyn reference."""
    lines = [ln for ln in PEER.read_text().splitlines() if ln and not ln.startswith("#")]
    names = lines[0].split(",")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    col = {name: data[:, k] for k, name in enumerate(names)}
    return {"t": col["t_s"], 4.0: col["tip_w_omega4_m"], 6.0: col["tip_w_omega6_m"]}


def run(omega: float, n_el: int, dt: float, stiffening: bool = True):
    """The example at ``omega`` [rad/s] on ``n_el`` elements with step ``dt``."""
    model, _ = load_model(EXAMPLE, [f"joints.1.drive_rate_deg_s={math.degrees(omega)!r}",
                                    f"mesh.elements_per_link={n_el}", f"solver.dt_s={dt!r}",
                                    f"model.geometric_stiffening={'true' if stiffening else 'false'}"])
    return simulate(model)


def against_peer(r, ref: dict, omega: float) -> float:
    """The largest ``|tip_w - peer|`` over the run in % of the peer's peak ``|tip_w|``."""
    w = np.interp(ref["t"], r.t, r["tip_w_1_m"])
    return 100.0 * float(np.max(np.abs(w - ref[omega])) / np.max(np.abs(ref[omega])))


def tables(ref: dict) -> dict:
    """Print the tables; return the finest runs per Omega (for the figure)."""
    finest = {}
    for omega in (4.0, 6.0):
        pk = float(np.max(np.abs(ref[omega])))
        print(f"\nOmega = {omega:g} rad/s, with geometric stiffening. Peer: peak |v| {pk:.6f} m, "
              f"v(30 s) {ref[omega][-1] * 1e3:.4f} mm")
        print(f"{'elements':>8} {'dt [s]':>8} {'peak |v| [m]':>13} {'v(30 s) [mm]':>13} {'peak drive [N m]':>17} "
              f"{'max |v - peer| [% peak]':>24} {'its/step':>8} {'wall [s]':>8}")
        for n_el in MESHES:
            for dt in STEPS:
                t0 = time.perf_counter()
                r = run(omega, n_el, dt)
                w = r["tip_w_1_m"]
                print(f"{n_el:>8} {dt:>8.4g} {np.max(np.abs(w)):>13.6f} {w[-1] * 1e3:>13.4f} "
                      f"{np.max(np.abs(r['drive_torque_1_nm'])):>17.3f} {against_peer(r, ref, omega):>24.3f} "
                      f"{r.summary['newton_iterations_per_step']:>8.3f} {time.perf_counter() - t0:>8.2f}")
                finest[omega] = r
    print("\nWithout geometric stiffening (8 elements, dt 1e-2):")
    for omega in (4.0, 6.0):
        r = run(omega, 8, 1e-2, stiffening=False)
        w = np.abs(r["tip_w_1_m"])
        beyond = r.t[np.argmax(w > 2.5)] if np.any(w > 2.5) else math.nan
        print(f"  Omega = {omega:g} rad/s: status {r.summary['status']}, |v| passes 2.5 m (25 % of L) at "
              f"{beyond:.4g} s; {'; '.join(r.summary['status_reasons'])}")
        finest[(omega, "without")] = r
    return finest


def figure(runs: dict, ref: dict, path: Path) -> None:
    """Tip deflection over time: with stiffening, without, the peer; both Omega."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True, layout="constrained")
    for ax, omega in zip(axes, (4.0, 6.0)):
        ax.plot(ref["t"], ref[omega], color="0.6", lw=3.0, label="Exudyn, geometrically exact beam")
        r = runs[omega]
        ax.plot(r.t, r["tip_w_1_m"], color="#1f77b4", lw=1.2, label="flexdeploy, geometric stiffening")
        rw = runs[(omega, "without")]
        ax.plot(rw.t, rw["tip_w_1_m"], color="#d62728", lw=1.0, ls="--", label="flexdeploy, without stiffening")
        ax.set_ylim(-1.5 * np.max(np.abs(ref[omega])), 1.5 * np.max(np.abs(ref[omega])))
        ax.set_ylabel("tip deflection in the hub frame [m]")
        ax.set_title(f"Spin-up beam, Omega = {omega:g} rad/s (T = 15 s)", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    axes[1].set_xlabel("t [s]")
    fig.savefig(path, dpi=150)
    print(f"written: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", type=Path, help="write the figure of the tip deflection to this file")
    args = ap.parse_args()
    ref = peer()
    runs = tables(ref)
    if args.figure:
        figure(runs, ref, args.figure)


if __name__ == "__main__":
    main()
