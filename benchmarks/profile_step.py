"""Where a step's time goes: compiled component timings, predictor errors, output cost.

    python benchmarks/profile_step.py                  # the paper case (98 DOFs)
    python benchmarks/profile_step.py --chain 32       # a 32-link chain (800 DOFs)
    python benchmarks/profile_step.py --theory rigid   # the paper case, rigid links (2 DOFs)
    python benchmarks/profile_step.py --predictor      # predictor errors, dt 2.5e-4 and 1e-3
    python benchmarks/profile_step.py --output         # us/step with output.every = 1, 10, 1000
    python benchmarks/profile_step.py --refcount       # break vs continue in a numba-inlined padded loop
    NUMBA_NRT_STATS=1 python benchmarks/profile_step.py --allocations   # NRT allocations per step
    python benchmarks/profile_step.py --split          # us/step inside the compiled loop and outside it
    python benchmarks/profile_step.py --set 'model.reduction="modes"' --set model.modes_per_link=6   # overrides

Component timings call each kernel ``--calls`` times from inside one compiled loop (no
Python dispatch in the measurement) at a fixed random state near the initial one: the
residual alone, residual and Newton matrix, gathering the free matrix into arrowhead
order, the arrowhead factorization (with the copy of the matrix it needs, and the copy
alone), and a solve with the stored factors. Not a test.

``--predictor`` steps the paper case through its first 0.6 s one step per call of the
stepper and compares predictors of ``q_(n+1)`` against the converged state (max over
coordinates, median / max over the steps): keep the acceleration (the predictor of a step
without history), constant velocity, ``aux_(n-1)`` and ``2 aux_(n-1) - aux_(n-3)`` (the
predictor of ordinary steps).

``--split`` runs the case (default ``t_end_s``, every step recorded) five times after a
warm-up and prints the wall time per step, the part spent inside ``loop.advance``
and what is left (set-up, lock events, the output rows, the result).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from flexdeploy import load_model, simulate  # noqa: E402
from flexdeploy.chain import Chain  # noqa: E402
from flexdeploy.compiled import arrowhead, assembly, free_system, layout, lowrank, ordering, stepper  # noqa: E402


@njit
def _loop_assemble(n, lay, sc, q, qd, qdd, R, A, tangent, lowrank):
    for _ in range(n):
        assembly.assemble(lay, sc, q, qd, qdd, 1.0, 2e3, 4e6, R, A, tangent, False, lowrank, None)


@njit
def _loop_gather(n, A, Af, perm, arrow, lr, lay, sc):
    for _ in range(n):
        if lr is not None:
            lowrank.gather_lowrank(A, perm, arrow, Af, lr, lay, sc, False)
        else:
            arrowhead.gather_arrow(A, perm, arrow, Af)


@njit
def _loop_factor(n, Af0, Z0, Af, A, perm, arrow, fac, lr, factor):
    kind = free_system.NO_FACTORS
    for _ in range(n):
        Af[:, :] = Af0
        if lr is not None:
            lr.Xr[:, :] = Z0  # the low-rank factorization overwrites Xr with A_II^-1 Xr
        if factor:
            kind = free_system.factor_free(Af, A, perm, arrow, fac, lr)
    return kind


@njit
def _loop_apply(n, Af, arrow, fac, lr, kind, x):
    # a fresh right-hand side each time: repeated solves in place shrink x into denormals
    # (c_qdd M dominates the matrix), which made this figure 3-5x too high at 32 links
    x0 = x.copy()
    for _ in range(n):
        x[:] = x0
        free_system.apply_free_inplace(Af, arrow, fac, x, lr, kind)


def components(model, calls: int) -> None:
    ch = Chain(model)
    lay = ch._layout
    perm, arrow = ch.arrow_order(np.arange(ch.n_q))
    nq, nf = ch.n_q, perm.size
    rng = np.random.default_rng(0)
    q = ch.initial_state()[0] + rng.normal(0, 1e-4, nq)
    qd, qdd = rng.normal(0, 1e-2, nq), rng.normal(0, 1e-1, nq)
    sc = layout.new_scratch(lay)
    R, A, Af = np.empty(nq), np.zeros((nq, nq)), np.zeros((nf, nf))
    # as the compiled step: the low-rank arrowhead where ordering.use_lowrank
    lr = ordering.lowrank_structure(lay, perm, arrow)
    fac = free_system.new_factors(nf, arrow.n_int)
    form = "low-rank" if lr is not None else "dense-coupled"
    print(f"{nq} DOFs, {arrow.n_int} interior, border {nq - arrow.n_int} ({form} arrowhead); {calls} calls each,"
          " compiled loop")

    def timed(name, f, *args):
        f(1, *args)
        t0 = time.perf_counter()
        out = f(calls, *args)
        print(f"  {name:34s} {1e6 * (time.perf_counter() - t0) / calls:9.2f} us")
        return out

    timed("residual only", _loop_assemble, lay, sc, q, qd, qdd, R, A, False, lr is not None)
    timed("residual and Newton matrix", _loop_assemble, lay, sc, q, qd, qdd, R, A, True, lr is not None)
    timed("gather the free matrix", _loop_gather, A, Af, perm, arrow, lr, lay, sc)
    # the whole gathered matrix: the copy below restores every entry
    Af0 = Af.copy() if lr is not None else A[np.ix_(perm, perm)].copy()
    Z0 = lr.Xr.copy() if lr is not None else np.zeros((0, 0))
    timed("copy of the matrix", _loop_factor, Af0, Z0, Af, A, perm, arrow, fac, lr, False)
    kind = timed("copy + arrowhead factorization", _loop_factor, Af0, Z0, Af, A, perm, arrow, fac, lr, True)
    timed("solve with stored factors", _loop_apply, Af, arrow, fac, lr, kind, np.ones(nf))


def predictor_errors() -> None:
    from flexdeploy.compiled.stepper import Stepper, event_targets
    from flexdeploy.integrate import StepState
    from flexdeploy.simulate import step_params

    for dt in (2.5e-4, 1e-3):
        model, _ = load_model(overrides=[f"solver.dt_s={dt}"])
        ch, params = Chain(model), step_params(model)
        stepper = Stepper(ch, params)
        free = np.arange(ch.n_q)
        q0, v0 = ch.initial_state()
        s = StepState(0.0, q0, v0, np.zeros(ch.n_q), np.zeros(ch.n_q))
        b, h = params.beta, dt
        hist: list[np.ndarray] = []
        errs: dict[str, list[float]] = {k: [] for k in ("keep", "constant velocity", "aux(n-1)", "2aux(n-1)-aux(n-3)",
                                                         "3aux(n-1)-3aux(n-3)+aux(n-5)")}
        no_locks = event_targets([], [], [])
        for k in range(1, int(0.6 / dt) + 1):
            run = stepper.run(s, k, k, free, no_locks, np.zeros(stepper.out_w.shape[1]), restart=k == 1)
            if k == 1:  # the first call made the start's accelerations consistent
                s = StepState(0.0, s.q, s.qd, *_start_accelerations(stepper, ch, s, free))
            new = run.state
            base = s.q + h * s.qd + h * h * (0.5 - b) * s.aux
            if len(hist) >= 5:
                guesses = {"keep": base + h * h * b * s.qdd, "constant velocity": s.q + h * s.qd,
                           "aux(n-1)": base + h * h * b * hist[-1],
                           "2aux(n-1)-aux(n-3)": base + h * h * b * (2 * hist[-1] - hist[-3]),
                           "3aux(n-1)-3aux(n-3)+aux(n-5)": base + h * h * b * (3 * hist[-1] - 3 * hist[-3] + hist[-5])}
                for key, x in guesses.items():
                    errs[key].append(float(np.max(np.abs(x - new.q))))
            hist.append(s.aux.copy())
            s = StepState(new.t, new.q.copy(), new.qd.copy(), new.qdd.copy(), new.aux.copy())
        print(f"dt {dt:g}: " + "; ".join(f"{k} {np.median(v):.1e} / {np.max(v):.1e}" for k, v in errs.items()))


def _start_accelerations(stepper, ch, s, free):
    """``(qdd, aux)`` of the start ``s`` made consistent (``M qdd = -R(q, qd, 0)``)."""
    R, _, M = ch.residual_and_tangent(s.q, s.qd, np.zeros(ch.n_q), 0.0, 0.0, 1.0)
    qdd = np.zeros(ch.n_q)
    qdd[free] = np.linalg.solve(M[np.ix_(free, free)], -R[free])
    return qdd, qdd.copy()


def output_cost() -> None:
    for dt in ("1e-3", "2.5e-4"):
        for every in (1, 10, 1000):
            model, _ = load_model(overrides=[f"solver.dt_s={dt}", "solver.stop_at_lock=true", "solver.t_end_s=3.5",
                                             f"output.every={every}"])
            simulate(model)
            walls = []
            for _ in range(3):
                t0 = time.perf_counter()
                r = simulate(model)
                walls.append(time.perf_counter() - t0)
            print(f"dt {dt}, output.every = {every:4d}: {1e6 * sorted(walls)[1] / r.summary['steps']:.1f} us/step")


def refcount_demo() -> None:
    """The padded-index loop of ``link_terms.tip_w``, numba-inlined into a loop, with ``break``
    at the first padding entry and with ``continue`` (what the kernels use now): the
    ``break`` form keeps an NRT incref/decref pair per array argument in every call."""
    import re

    tc = np.zeros((2, 1), dtype=np.int64)
    tcy = np.ones((2, 1))
    x = np.ones(2)

    def make(stop):
        if stop:
            @njit(inline="always")
            def tw(tc, tcy, i, x):
                w = 0.0
                for k in range(tc.shape[1]):
                    col = tc[i, k]
                    if col < 0:
                        break
                    w += tcy[i, k] * x[col]
                return w
        else:
            @njit(inline="always")
            def tw(tc, tcy, i, x):
                w = 0.0
                for k in range(tc.shape[1]):
                    col = tc[i, k]
                    if col < 0:
                        continue
                    w += tcy[i, k] * x[col]
                return w

        @njit
        def loop(n, tc, tcy, x):
            s = 0.0
            for _ in range(n):
                s += tw(tc, tcy, 0, x)
            return s
        return loop

    n = 1_000_000
    for name, stop in (("break", True), ("continue", False)):
        f = make(stop)
        f(10, tc, tcy, x)
        t0 = time.perf_counter()
        f(n, tc, tcy, x)
        ns = 1e9 * (time.perf_counter() - t0) / n
        nrt = len(re.findall("NRT_(?:inc|dec)ref", f.inspect_asm(f.signatures[0])))
        print(f"  padded-index loop with {name:8s}: {ns:6.1f} ns per call, {nrt} NRT refcount sites in the loop's code")


def allocations() -> None:
    """NRT allocations per step of the paper case (run with NUMBA_NRT_STATS=1)."""
    from numba.core.runtime import rtsys

    model, _ = load_model(overrides=["solver.t_end_s=0.5"])
    simulate(model)
    a0 = rtsys.get_allocation_stats()
    r = simulate(model)
    a1 = rtsys.get_allocation_stats()
    print(f"  {(a1.alloc - a0.alloc) / r.summary['steps']:.2f} NRT allocations per step ({r.summary['steps']} steps)")


def split(model) -> None:
    """Wall time per step against the time inside the compiled loop (``advance``)."""

    inner = stepper.advance
    spent = [0.0]

    def timed_advance(*args):
        t0 = time.perf_counter()
        out = inner(*args)
        spent[0] += time.perf_counter() - t0
        return out

    simulate(model)
    stepper.advance = timed_advance
    try:
        for _ in range(5):
            spent[0] = 0.0
            t0 = time.perf_counter()
            r = simulate(model)
            wall = time.perf_counter() - t0
            s = r.summary["steps"]
            print(f"  {s} steps: {1e6 * wall / s:7.2f} us/step, inside advance {1e6 * spent[0] / s:7.2f}, "
                  f"outside {1e6 * (wall - spent[0]) / s:6.2f} ({1e3 * (wall - spent[0]):.1f} ms)")
    finally:
        stepper.advance = inner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chain", type=int, help="a chain of this many links instead of the paper case")
    ap.add_argument("--theory", choices=["timoshenko", "euler-bernoulli", "rigid"], default=None,
                    help="the paper case with this beam theory")
    ap.add_argument("--calls", type=int, default=None)
    ap.add_argument("--predictor", action="store_true")
    ap.add_argument("--output", action="store_true")
    ap.add_argument("--refcount", action="store_true", help="break against continue in a padded-index loop")
    ap.add_argument("--allocations", action="store_true", help="needs NUMBA_NRT_STATS=1 in the environment")
    ap.add_argument("--split", action="store_true", help="us/step inside the compiled loop and outside it")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override of the paper case (repeatable), as for flexdeploy run --set")
    args = ap.parse_args()
    if args.refcount:
        return refcount_demo()
    if args.allocations:
        return allocations()
    if args.predictor:
        return predictor_errors()
    if args.output:
        return output_cost()
    if args.chain:
        model = testkit.chain_model(args.chain, theory="timoshenko", n_el=4, order=3, dt=1e-3, t_end=1.0)
    else:
        over = [f'model.beam_theory="{args.theory}"'] if args.theory else []
        model, _ = load_model(overrides=over + args.set or None)
    if args.split:
        return split(model)
    components(model, args.calls or (200 if args.chain and args.chain >= 16 else 20000))


if __name__ == "__main__":
    main()
