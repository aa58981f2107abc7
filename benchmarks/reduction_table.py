"""Accuracy and speed of the component-mode reduction on the paper case, as whole runs.

    python benchmarks/reduction_table.py                       # rigid, full, 1, 2, 4, 6, 8 modes
    python benchmarks/reduction_table.py --modes 1,6 --repeat 7 --rounds 3
    python benchmarks/reduction_table.py --against ../old      # this tree and another, alternating
    python benchmarks/reduction_table.py --cheap               # also the cheap settings (larger steps)
    python benchmarks/reduction_table.py --set solver.dt_s=2.5e-4   # applied to every row

Rows: the rigid model, the full model (the embedded benchmark: 8 cubic Timoshenko elements a
link, 98 DOFs) and ``N modes + 2`` (``model.reduction = "modes"``, N clamped-free modes per
link plus its two static tip shapes); with ``--cheap`` also 1 and 2 modes at dt 4e-3 to 1e-2
with either scheme. Each row runs in a fresh process per tree: a warm-up run (it loads the
compiled kernels), then ``--repeat`` pairs of runs to 4.9 s and to 9.8 s. Printed per row:

* **whole run**: the median run to 4.9 s (the lock at 2.92 s and 2 s after it), set-up
  included (the FE matrices and modes, the layout, the first steps, the lock, the result);
* **per step**: set-up excluded, ``(t_9.8 - t_4.9) / (steps between)`` of the medians, and
  its ratio to the rigid model's;
* Newton solves and factorizations per step;
* **accuracy** against the converged full model (dt 1.25e-4, whose own change from dt 2.5e-4
  is printed): the lock time error, and the tip amplitude errors of links 1 and 2 over the
  2 s after the lock (``flexdeploy.analysis.vibration``).

With ``--against CHECKOUT`` every row runs in both trees (the other's ``src`` on
``PYTHONPATH``, the numba cache keyed by its sources), the order flipping each of ``--rounds`` rounds,
and the medians over the rounds are printed side by side: the machine's speed drifts, so
only an alternating comparison is fair. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
T_SHORT, T_LONG = 4.9, 9.8
REFERENCE = ["solver.dt_s=1.25e-4"]
CHECK = ["solver.dt_s=2.5e-4"]


def _modes(n: int) -> list[str]:
    return ['model.reduction="modes"', f"model.modes_per_link={n}"]


def rows(modes: list[int], cheap: bool) -> list[tuple[str, list[str]]]:
    out = [("rigid", ['model.beam_theory="rigid"']), ("full", [])]
    out += [(f"{n} modes + 2", _modes(n)) for n in modes]
    if cheap:
        for n in (1, 2):
            for dt in (4e-3, 8e-3, 1e-2):
                for scheme in ("newmark", "generalized-alpha"):
                    out.append((f"{n} modes + 2, dt {dt:g}, {scheme}",
                                _modes(n) + [f"solver.dt_s={dt}", f'solver.scheme="{scheme}"']))
    return out


def child(overrides: list[str], repeat: int) -> dict:
    """One row in this process: the measurements of the module notes, as a dict."""
    from flexdeploy import load_model, simulate
    from flexdeploy.analysis import after_lock, vibration

    def model(t_end: float):
        return load_model(overrides=overrides + [f"solver.t_end_s={t_end}"])[0]

    short, long = model(T_SHORT), model(T_LONG)
    simulate(short)  # warm-up: loads the compiled kernels
    walls: dict[float, list[float]] = {T_SHORT: [], T_LONG: []}
    runs = {}
    for _ in range(repeat):
        for t_end, m in ((T_SHORT, short), (T_LONG, long)):
            t0 = time.perf_counter()
            runs[t_end] = simulate(m)
            walls[t_end].append(time.perf_counter() - t0)
    r = runs[T_SHORT]
    s = r.summary
    amps = []
    if r.events:
        win = after_lock(r)
        amps = [vibration(r.t[win], r[f"tip_w_{i}_m"][win]).amplitude if s["beam_theory"] != "rigid" else 0.0
                for i in (1, 2)]
    steps = (s["steps"], runs[T_LONG].summary["steps"])
    return {"dofs": s["n_dof"], "whole_ms": 1e3 * statistics.median(walls[T_SHORT]),
            "step_us": 1e6 * (statistics.median(walls[T_LONG]) - statistics.median(walls[T_SHORT]))
            / (steps[1] - steps[0]),
            "solves": s["newton_iterations_per_step"], "facts": s["newton_matrix_factorizations"] / s["steps"],
            "lock_s": r.events[0]["t_s"] if r.events else None, "amps": amps}


def run_child(tree: Path, overrides: list[str], repeat: int) -> dict:
    """One row in a fresh process on ``tree``'s sources, with the numba cache keyed by them
    (that tree's ``testkit.use_source_keyed_numba_cache``)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(tree / "src")
    out = subprocess.run([sys.executable, str(HERE), "--child", json.dumps(overrides), "--repeat", str(repeat),
                          "--tree", str(tree)], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _accuracy(r: dict, ref: dict) -> str:
    if r["lock_s"] is None:
        return "no lock"
    text = f"{r['lock_s'] - ref['lock_s']:+9.1e}"
    if r["amps"] and any(r["amps"]):
        text += " " + " ".join(f"{100 * (a - b) / b:+7.2f}" for a, b in zip(r["amps"], ref["amps"]))
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="1,2,4,6,8")
    ap.add_argument("--repeat", type=int, default=5, help="pairs of runs (4.9 s, 9.8 s) per process")
    ap.add_argument("--rounds", type=int, default=1, help="processes per row and tree (medians over them)")
    ap.add_argument("--cheap", action="store_true", help="also 1 and 2 modes at dt 4e-3 .. 1e-2")
    ap.add_argument("--against", type=Path, metavar="CHECKOUT", help="another checkout, alternating")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        sys.path.insert(0, str(args.tree))
        import testkit

        testkit.use_source_keyed_numba_cache()  # before numba is imported
        print(json.dumps(child(json.loads(args.child), args.repeat)))
        return
    trees = {"new": HERE.parents[1]}
    if args.against:
        trees["old"] = args.against.resolve()
    ref = run_child(trees["new"], args.set + REFERENCE, 1)
    check = run_child(trees["new"], args.set + CHECK, 1)
    print(f"converged full model (dt 1.25e-4): lock {ref['lock_s']:.5f} s, amplitudes {ref['amps'][0]:.5f}, "
          f"{ref['amps'][1]:.5f} m; at dt 2.5e-4: {_accuracy(check, ref)} (s, %)")
    print(f"load average {os.getloadavg()[0]:.2f}; medians of {args.rounds} process(es) x {args.repeat} pairs")
    names = list(trees)
    print(f"{'model':>36s} {'DOFs':>5s} " + " ".join(f"{k + ' run ms':>11s} {k + ' us/step':>12s} {'x rigid':>7s}"
                                                     for k in names)
          + f" {'solves':>6s} {'facts':>5s}  lock err s, amp errs %")
    table = [(name, args.set + ov) for name, ov in rows([int(x) for x in args.modes.split(",")], args.cheap)]
    rigid: dict[str, float] = {}
    for name, ov in table:
        got: dict[str, list[dict]] = {k: [] for k in names}
        for rnd in range(args.rounds):
            for k in (names if rnd % 2 == 0 else names[::-1]):
                got[k].append(run_child(trees[k], ov, args.repeat))
        cells = []
        for k in names:
            whole = statistics.median(g["whole_ms"] for g in got[k])
            step = statistics.median(g["step_us"] for g in got[k])
            if name == "rigid":
                rigid[k] = step
            cells.append(f"{whole:11.1f} {step:12.2f} {step / rigid[k]:7.2f}")
        r = got["new"][0]
        print(f"{name:>36s} {r['dofs']:5d} " + " ".join(cells) + f" {r['solves']:6.2f} {r['facts']:5.2f}  "
              + _accuracy(r, ref), flush=True)


if __name__ == "__main__":
    main()
