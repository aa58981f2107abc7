"""The per-run set-up of a short run, piece by piece, in a warm process.

    PYTHONPATH=src python benchmarks/setup_cost.py [--steps 2] [--repeat 60] [--set KEY=VALUE ...]

A run of ``--steps`` steps of the cheapest accurate reduced setting (1 mode and the two
static tip shapes a link, dt 4e-3, generalized-alpha; ``--set`` replaces it) is almost all
set-up: the model from its configuration (``model_from_dict`` of ``apply_overrides``, as a
sweep's case builds it), the chain (its links' FE matrices and modes, the compiled
layout), the stepper's calls (the consistent initial accelerations, the steps, the
arrowhead ordering of the free set), the recorder and the summary. Each piece is timed by
``time.perf_counter`` around the name its caller uses (a piece that a tree does not have
is not listed); the median over ``--repeat`` runs (after 5 untimed ones) is printed. To
compare two trees, run this script with each tree's ``src`` on ``PYTHONPATH``, alternating.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # testkit, at the repository root

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

import flexdeploy  # noqa: E402
import flexdeploy.chain  # noqa: E402
import flexdeploy.compiled.layout  # noqa: E402
import flexdeploy.compiled.loop  # noqa: E402
import flexdeploy.simulate  # noqa: E402, F401
from flexdeploy.config import apply_overrides, model_from_dict, preset_dict  # noqa: E402

REDUCED = ['model.reduction="modes"', "model.modes_per_link=1", "solver.dt_s=4e-3",
           'solver.scheme="generalized-alpha"']
TIMES: collections.Counter = collections.Counter()
PIECES = [  # (module, name, label): the names the callers use
    ("flexdeploy.simulate", "Chain", "chain (all)"),
    ("flexdeploy.chain", "discretize", "  links: FE matrices"),
    ("flexdeploy.chain", "modal_reduction", "  links: modal reduction"),
    ("flexdeploy.chain", "link_fe", "  links: FE matrices and modes (kept)"),
    ("flexdeploy.compiled.layout", "build_layout", "  compiled layout"),
    ("flexdeploy.compiled.layout", "moment_stations", "    its moment stations"),
    ("flexdeploy.simulate", "Recorder", "recorder"),
    *(("flexdeploy.simulate", n, f"summary: {n}") for n in
      ("verdict", "latch_summary", "moment_summary", "drive_summary", "loop_summary", "run_id")),
]


def _timed(f, label):
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            TIMES[label] += time.perf_counter() - t
    return g


def instrument() -> None:
    for module, name, label in PIECES:
        mod = sys.modules[module]
        if hasattr(mod, name):
            setattr(mod, name, _timed(getattr(mod, name), label))
    stepper = flexdeploy.compiled.loop.Stepper
    stepper.run = _timed(stepper.run, "stepper calls (initial accelerations, steps)")
    flexdeploy.chain.Chain.arrow_order = _timed(flexdeploy.chain.Chain.arrow_order, "  arrowhead ordering")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=60)
    ap.add_argument("--set", nargs="+", default=REDUCED, metavar="KEY=VALUE")
    args = ap.parse_args()
    base = preset_dict("paper-natural")
    overrides = list(args.set)
    dt = model_from_dict(apply_overrides(base, overrides)).solver.dt_s
    overrides.append(f"solver.t_end_s={args.steps * dt!r}")
    instrument()
    runs: dict[str, list[float]] = collections.defaultdict(list)
    for k in range(5 + args.repeat):
        TIMES.clear()
        t0 = time.perf_counter()
        model = model_from_dict(apply_overrides(base, overrides))
        t1 = time.perf_counter()
        flexdeploy.simulate(model)
        t2 = time.perf_counter()
        TIMES["model from its configuration"] = t1 - t0
        TIMES["simulate (all)"] = t2 - t1
        if k >= 5:
            for label, v in TIMES.items():
                runs[label].append(v)
    whole = statistics.median(runs["model from its configuration"]) + statistics.median(runs["simulate (all)"])
    print(f"{flexdeploy.__file__}: {' '.join(overrides)}; median of {args.repeat} runs; whole {1e3 * whole:.2f} ms")
    print("| piece | ms | % of the whole |")
    print("|---|---|---|")
    for label, v in sorted(runs.items(), key=lambda kv: -statistics.median(kv[1])):
        m = statistics.median(v)
        print(f"| {label} | {1e3 * m:.3f} | {100 * m / whole:.1f} |")


if __name__ == "__main__":
    main()
