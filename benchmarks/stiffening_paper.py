"""The paper's benchmark with and without geometric stiffening (the default's criterion, see
docs/theory.md §Geometric stiffening).

    python benchmarks/stiffening_paper.py [--set SECTION.KEY=VALUE ...]

Prints the lock time of each run, the largest tip deflection of each link before and after
the latch, the Newton iterations per step, and with stiffening the range of each link's
coefficients (``-U_x`` [m/s^2], ``omega^2`` [1/s^2], ``-N_out`` [N]) over each phase.
"""

from __future__ import annotations

import argparse

import numpy as np

import flexdeploy.recorder as recorder
from flexdeploy import load_model, simulate
from flexdeploy.columns import flows


def run(stiffening: bool, overrides: list[str]):
    """The run and its flow rows (the stiffening's coefficients at each output row)."""
    rows = []
    original = recorder.Recorder.rows_of

    def rows_of(self, t, Q, QD, fl, *args, **kw):
        rows.append((np.array(t), np.array(fl).reshape(len(t), -1).copy()))
        return original(self, t, Q, QD, fl, *args, **kw)

    recorder.Recorder.rows_of = rows_of
    try:
        model, _ = load_model(overrides=[f"model.geometric_stiffening={'true' if stiffening else 'false'}",
                                         *overrides])
        r = simulate(model)
    finally:
        recorder.Recorder.rows_of = original
    return r, np.concatenate([t for t, _ in rows]), np.concatenate([f for _, f in rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    args = ap.parse_args()
    out = {}
    for on in (False, True):
        r, t, fl = run(on, args.set)
        out[on] = r
        lock = r.events[0]["t_s"]
        tips = r.summary["max_abs_tip_deflection_m"]
        print(f"stiffening {'on ' if on else 'off'}: lock {lock:.10f} s, status {r.summary['status']}, "
              f"{r.summary['newton_iterations_per_step']:.3f} Newton iterations a step, "
              f"{r.summary['step_cuts']} step cuts; largest tip deflections [mm]: " + ", ".join(
                  f"{phase} link {k[-1]} {1e3 * v:.4f}" for phase, d in tips.items() for k, v in d.items()))
        if on:
            f = flows(r.model.n_links)
            n = r.model.n_links
            kg = fl[:, f.stiffening:f.stiffening + 3 * n].reshape(-1, n, 3)
            for name, sel in (("before the latch", t < lock), ("after", t >= lock)):
                for i in range(n):
                    c = kg[sel, i]
                    print(f"  {name}, link {i + 1}: -U_x {c[:, 0].min():.3g} .. {c[:, 0].max():.3g} m/s^2, "
                          f"omega^2 up to {c[:, 1].max():.3g} 1/s^2, -N_out {c[:, 2].min():.3g} .. "
                          f"{c[:, 2].max():.3g} N")
    d = out[True].events[0]["t_s"] - out[False].events[0]["t_s"]
    print(f"lock time moves by {d:.3e} s")
    for phase in out[False].summary["max_abs_tip_deflection_m"]:
        for link, v in out[False].summary["max_abs_tip_deflection_m"][phase].items():
            w = out[True].summary["max_abs_tip_deflection_m"][phase][link]
            print(f"  {phase} {link}: largest tip deflection {100 * (w / v - 1):+.2f} %")


if __name__ == "__main__":
    main()
