"""A run: the composition of the stepper, the lock events and the output recorder.

``simulate(model) -> Result``. The steps lie on the grid ``t_k = k dt`` (the last one is
shortened to end at ``t_end_s``); a lock splits the step it falls in. The stepper
(:class:`flexdeploy.compiled.stepper.Stepper`) takes every step, halving one whose Newton
iteration fails up to ``solver.max_step_cuts`` times, and returns here only at an event (a
lock located in time), a failure (a :class:`SimulationError` that says where and why), a full
output buffer or the end of a block of steps. Here the event is applied
(:func:`flexdeploy.locking.lock_event`), the rows are recorded
(:class:`flexdeploy.recorder.Recorder`), and the run ends with its verdict
(:func:`flexdeploy.verdict.verdict`) and summary.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .chain import BACKENDS, Chain
from .columns import flows
from .compiled.stepper import EventTargets, Stepper, event_targets
from .failures import SimulationError, singular_mass_message, stepping_failure
from .hinges import STOP, contact_targets
from .integrate import GeneralizedAlpha, StepState
from .loads import base_summary, drive_summary, latch_summary, loop_summary, moment_summary
from .locking import lock_event
from .model import Model
from .recorder import Recorder
from .results import Result, run_id
from .verdict import latch_resolution_warnings, massless_tip_section, verdict


@dataclass
class _Tally:
    """What a run counts and accumulates between the stepper's calls."""

    flows: np.ndarray  # the energy flows from the run's start [J] (flexdeploy.columns.flows)
    steps: int = 0
    newton_iterations: int = 0  # linear solves
    factorizations: int = 0  # of the Newton matrix
    step_cuts: int = 0
    location_trials: int = 0
    lost: float = 0.0
    phase: int = 1
    max_tip: dict = field(default_factory=dict)  # (phase, link) -> max |w_tip|

    def add(self, run, n_links: int) -> None:
        """Add what a call of the stepper (:class:`flexdeploy.compiled.stepper.LoopRun`) counted
        and accumulated (its flows are totals from the run's start)."""
        self.flows = run.tally.flows.copy()
        self.newton_iterations += run.counts.iterations
        self.factorizations += run.counts.factorizations
        self.steps += run.counts.steps
        self.step_cuts += run.counts.step_cuts
        self.location_trials += run.counts.location_trials
        for i in range(n_links):
            self.track_tip(i, float(run.tally.max_tip[i]))

    def track_tip(self, link: int, w: float) -> None:
        key = (self.phase, link)
        self.max_tip[key] = max(self.max_tip.get(key, 0.0), abs(w))


def step_params(model: Model):
    """The :class:`flexdeploy.compiled.loop.StepParams` of ``model``."""
    from .compiled.loop import StepParams

    sv = model.solver
    scheme = GeneralizedAlpha.from_rho_inf(None if sv.scheme == "newmark" else sv.rho_inf)
    return StepParams(dt=float(sv.dt_s), t_end=float(sv.t_end_s), n_steps=int(sv.n_steps_nominal),
                      beta=scheme.beta, gamma=scheme.gamma, alpha_m=scheme.alpha_m, alpha_f=scheme.alpha_f,
                      x_rtol=float(sv.newton_rtol), x_atol=float(sv.newton_atol), max_iter=int(sv.newton_max_iter),
                      reuse=sv.newton_matrix == "reuse", by_estimate=sv.newton_stop == "estimate",
                      max_cuts=int(sv.max_step_cuts),
                      lock_tol=float(sv.lock_tol_rad), every=int(model.output.every))


_THREADPOOLS = {}  # threadpoolctl controllers, by whether scipy.linalg was imported when made


def _blas_controller():
    """The BLAS thread pools of the process, found once (``threadpool_limits`` scans the
    loaded libraries on every call), and once more after ``scipy.linalg`` has been imported:
    it loads a BLAS of its own, which a plain run of the compiled backend never imports (a
    run that imports it on its way, for a mode reduction, a compliant latch's latched mode or
    a first compile, runs that part with scipy's BLAS unlimited)."""
    import sys

    key = "scipy.linalg" in sys.modules
    if key not in _THREADPOOLS:
        from threadpoolctl import ThreadpoolController

        _THREADPOOLS[key] = ThreadpoolController()
    return _THREADPOOLS[key]


def simulate(model: Model, progress: bool = False, backend: str = "numba") -> Result:
    """Run the deployment of ``model`` from t = 0 to ``model.solver.t_end_s``.

    ``progress``: show a progress bar (tqdm); it never changes a number. ``backend``:
    ``"numba"`` (default) evaluates the chain with the compiled kernels and runs the
    steps compiled; ``"numpy"`` takes the same steps by the same code, evaluated
    by the numpy equations of :mod:`flexdeploy.chain` and run by the interpreter (slow,
    nothing compiled; the tests compare the two, docs/theory.md).
    ``result.summary["backend"]`` says which ran, ``summary["compile_s"]`` the time spent
    compiling or loading compiled kernels (not part of ``wall_s``), and
    ``summary["status"]`` the run's verdict (``ok``, ``warning`` or ``failed``, with
    ``summary["status_reasons"]``; see :class:`flexdeploy.model.Solver`).

    BLAS runs single-threaded inside: the matrices are small (tens to hundreds of rows),
    where thread start-up costs far more than it gains."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: must be one of {BACKENDS}")
    if backend == "numpy":
        import scipy.linalg  # noqa: F401  (its LU at every step: its BLAS among the limited pools)
    with _compile_timer(backend) as compile_s, _blas_controller().limit(limits=1, user_api="blas"):
        return _simulate(model, progress, backend, compile_s)


@contextmanager
def _compile_timer(backend: str):
    """A function giving the seconds spent so far loading the compiled kernels: importing
    their modules, then holding numba's compiler lock (compiling, or loading cached code),
    measured by numba's event API (``numba.core.event``)."""
    if backend != "numba":
        yield lambda: 0.0
        return
    t0 = time.perf_counter()
    from numba.core import event

    from .compiled import loop, outputs  # noqa: F401  (the modules of the compiled kernels)

    imported = time.perf_counter() - t0
    with event.install_listener("numba:compiler_lock", event.TimingListener()) as timer:
        yield lambda: imported + (timer.duration if timer.done else 0.0)


def _simulate(model: Model, progress: bool, backend: str, compile_s) -> Result:
    wall0 = time.perf_counter() - compile_s()  # the kernels' imports are in compile_s
    chain = Chain(model, backend=backend)
    sv = model.solver
    n = chain.n_links
    theta_lock = np.array([j.theta_lock if j.theta_lock is not None else np.nan for j in model.joints])
    direction = np.array([j.lock_direction for j in model.joints])
    stepper = Stepper(chain, step_params(model))
    q0, v0 = chain.initial_state()
    # the driven joints take no degree of freedom while their drives last
    free = np.array([k for k in range(chain.n_q) if k >= n or not model.joints[k].prescribed], dtype=np.int64)
    state = StepState(0.0, q0, v0, np.zeros(chain.n_q), np.zeros(chain.n_q))
    tally = _Tally(flows=np.zeros(flows(n).n_flows))
    every = model.output.every
    n_steps = sv.n_steps_nominal
    # the rows of a run on the grid, and a few for the lock instants (np.empty: the pages
    # of rows never written, as when a run stops at a lock, are never touched)
    rec = Recorder(chain, stream=model.output.stream, capacity=n_steps // every + 8 + 4 * n)
    events: list[dict] = []

    def record(s: StepState) -> None:
        rec.record(s, tally.flows, tally.phase, tally.lost)

    chain.reset_joint_state(q0, v0)
    engaged, driven = chain.joint_state.engaged, chain.joint_state.driven
    compliant = chain.laws.latch_compliant
    # the initial accelerations made consistent (and with them the drive torques): a call of no steps
    start = stepper.run(state, 1, 0, free, event_targets([], [], []), tally.flows, True)
    if start.code == stepper.SINGULAR_MASS:
        raise SimulationError(singular_mass_message(state.t))
    state = start.state
    tally.add(start, n)
    record(state)
    for i, w in enumerate(chain.tip_deflection(state.q)):
        tally.track_tip(i, float(w))
    contacts: dict[int, int] = {}  # per compliant latch: its contact changes

    def targets() -> tuple[EventTargets, list]:
        """The events the run can meet now, and what each is: the joints that can still
        latch (a lock angle, free, not engaged) reaching it, then the contact changes of
        the engaged compliant latches with play (:func:`flexdeploy.hinges.contact_targets`)."""
        latch = [j for j in range(n) if direction[j] != 0 and (j in free or driven[j]) and not engaged[j]]
        contact = contact_targets(chain.laws, chain.joint_state)
        what = [("latch", j) for j in latch] + [("contact", c) for c in contact]
        return (event_targets(latch + [c.joint for c in contact], [theta_lock[j] for j in latch] +
                              [c.angle for c in contact], [1] * len(latch) + [c.direction for c in contact]), what)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", leave=False, dynamic_ncols=True)
    block = n_steps // 50 + 1 if bar is not None else n_steps
    k, restart = 1, False
    warnings_at_events: list[str] = []
    try:
        while k <= n_steps:
            k1 = min(n_steps, k + block)
            dest = rec.reserve(min(stepper.rows_per_call, (k1 - k) // every + 2))
            now, what = targets()
            run = stepper.run(state, k, k1, free, now, tally.flows, restart, out=dest)
            restart = False
            if dest is None:
                rec.record_batch(run.rows.t, run.rows.q, run.rows.qd, run.rows.flows, tally.phase, tally.lost)
            else:
                rec.commit(run.rows.t, run.rows.flows, tally.phase, tally.lost)
            tally.add(run, n)
            if bar is not None:
                bar.update(run.k_next - k)
            state, k = run.state, run.k_next
            if run.code in (stepper.STEP_FAILED, stepper.LOCATE_FAILED):
                raise SimulationError(stepping_failure(run, model, what))
            if run.code == stepper.SINGULAR_MASS:
                raise SimulationError(singular_mass_message(state.t))
            if run.code == stepper.EVENT and what[run.target][0] == "contact":
                change = what[run.target][1]
                chain.joint_state.contact[change.joint] = change.to
                contacts[change.joint] = contacts.get(change.joint, 0) + 1
                restart = _law_jump_restarts(model, change.joint)
            elif run.code == stepper.EVENT:
                j = what[run.target][1]
                record(state)  # the instant before the event
                kind = "stop" if sv.stop_at_lock else "engage" if compliant[j] else "lock"
                state, ev, lost, drive_work = lock_event(chain, state, j, np.union1d(free, [j]), theta_lock, kind)
                tally.flows[flows(n).work_drive] += drive_work
                events.append(ev)
                if kind == "stop":
                    break
                if kind == "engage":  # the state does not jump; the latch damper's torque may
                    engaged[j] = True
                    chain.joint_state.contact[j] = STOP
                    restart = _law_jump_restarts(model, j)
                    if driven[j]:  # the drive ends: the joint is free on its latch
                        driven[j] = False
                        free = np.union1d(free, [j])
                        restart = True
                    warnings_at_events += latch_resolution_warnings(model, n, state.q, free, j)
                else:  # the rates jumped: consistent accelerations
                    tally.lost += lost
                    driven[j] = False  # a drive ends at its latch
                    free = free[free != j]
                    restart = True
                tally.phase += 1
                record(state)
    finally:
        if bar is not None:
            bar.close()
    compiled = compile_s()
    wall = time.perf_counter() - wall0 - compiled
    rows, q_rows, qd_rows = rec.arrays()
    status, reasons, warnings = verdict(model, rec.max_residual, tally.max_tip, tally.step_cuts, rows, rec.names,
                                        warnings_at_events)
    summary = {
        "version": __version__,
        "status": status,
        "status_reasons": reasons,
        "backend": backend,
        "beam_theory": model.beam_theory,
        "n_links": n,
        "n_dof": chain.n_q,
        "steps": tally.steps,
        "newton_iterations": tally.newton_iterations,
        "newton_iterations_per_step": tally.newton_iterations / max(tally.steps, 1),
        "newton_matrix_factorizations": tally.factorizations,
        "step_cuts": tally.step_cuts,
        "lock_location_trial_steps": tally.location_trials,
        "wall_s": wall,
        "compile_s": compiled,
        "t_end_s": float(state.t),
        "phases": tally.phase,
        "events": events,
        "max_abs_tip_deflection_m": _max_tip_table(tally),
        "latches": latch_summary(model, events, rows, rec.peaks, tally.flows, contacts),
        "max_moment": moment_summary(chain, q_rows, rows[:, rec.columns.t], rec.peaks),
        "drives": drive_summary(model, rows, rec.peaks, tally.flows),
        "cable_loops": loop_summary(model, rows, rec.peaks, tally.flows),
        "base": base_summary(model, rows),
        "energy_residual_max_j": rec.max_residual,
        "warnings": warnings,
        "notes": model.unused_options(),
        "energy_residual_final_j": float(rows[-1, rec.names.index("energy_residual_j")]),
        "run_id": run_id(rows),
    }
    for latch in summary["latches"]:  # a compliant latch's load on its engagement's record too
        for ev in events:
            if ev["kind"] == "engage" and ev["joint"] == latch["joint"]:
                ev.update(peak_latch_torque_nm=latch["peak_torque_nm"], t_peak_latch_torque_s=latch["t_peak_s"])
    result = Result(model=model, columns=dict(zip(rec.names, rows.T)), events=events, summary=summary,
                    q=q_rows, qd=qd_rows)
    result.storage = rec.storage  # the streamed files live as long as the result
    return result


def _law_jump_restarts(model: Model, j: int) -> bool:
    """Whether the accelerations are made consistent after joint ``j``'s law changes (an
    engagement or a contact change, where the latch damper's torque jumps and the state does
    not). Not where the law acts on a section of nearly no inertia (its accelerations would
    be the jump over that inertia, on which generalized-alpha blows up; the model's warning
    names that case): there the run goes on from the same accelerations."""
    return not massless_tip_section(model, j)


def _max_tip_table(tally: _Tally) -> dict:
    out: dict = {}
    for (phase, i), v in sorted(tally.max_tip.items()):
        out.setdefault(f"phase_{phase}", {})[f"link_{i + 1}"] = v
    return out

