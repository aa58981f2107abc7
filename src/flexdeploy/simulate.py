"""The solver loop: it composes a stepper, the lock events and the output recorder.

``simulate(model) -> Result``. Steps lie on the grid ``t_k = k dt`` (the last one is
shortened to end at ``t_end_s``); a lock splits the step it falls in. A step whose Newton
iteration fails is halved and retried, up to ``solver.max_step_cuts`` times; then the run
stops with a :class:`SimulationError` that says where and why.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .chain import BACKENDS, Chain
from .integrate import GeneralizedAlpha, NewtonStatus, StepState
from .locking import HERMITE_SLOPE_BOUND, find_crossing, locate, momentum_balance
from .model import Model
from .results import Result, column_names, run_id


class SimulationError(RuntimeError):
    """The time integration could not continue; the message says where and why."""


@dataclass
class _Tally:
    steps: int = 0
    newton_iterations: int = 0  # linear solves
    factorizations: int = 0  # of the Newton matrix, in the loop of ordinary steps
    step_cuts: int = 0
    location_trials: int = 0
    work_torque: float = 0.0
    damped: float = 0.0
    lost: float = 0.0
    phase: int = 1
    e0: float = math.nan
    max_tip: dict = field(default_factory=dict)  # (phase, link) -> max |w_tip|
    max_residual: float = 0.0


class _Recorder:
    """Builds the output rows (docs/theory.md §Outputs) from states, a batch at a time, and keeps them in
    memory or (``stream``) appends them to raw float64 files in a temporary directory,
    memory-mapped at the end.

    In memory, rows and states go into arrays of ``capacity`` rows (at most
    ``INITIAL_BYTES`` of them at first, grown by half when a batch does not fit), and the
    compiled loop writes its states straight into them
    (:meth:`reserve`, :meth:`commit`): no copy per batch and no concatenation at the end
    (the copies 0.65 and the concatenation 0.5 us per row of the paper case, by cProfile)."""

    INITIAL_BYTES = 64 << 20

    def __init__(self, chain: Chain, stream: bool = False, capacity: int = 1024):
        self.chain = chain
        self.names = column_names(chain.n_links)
        self._resid_col = self.names.index("energy_residual_j")
        self.storage = None
        self._files = None
        self._n = 0
        if stream:
            import tempfile

            self.storage = tempfile.TemporaryDirectory(prefix="flexdeploy-stream-")
            self._files = [open(os.path.join(self.storage.name, f), "wb") for f in ("rows.f64", "q.f64", "qd.f64")]
            return
        # at most INITIAL_BYTES reserved up front (a run that stops at a lock may have a
        # nominal end far beyond it); the arrays grow by half when a batch does not fit
        row_bytes = 8 * (len(self.names) + 2 * chain.n_q)
        cap = max(1, min(int(capacity), max(1024, self.INITIAL_BYTES // row_bytes)))
        self._rows = np.empty((cap, len(self.names)))
        self._q = np.empty((cap, chain.n_q))
        self._qd = np.empty((cap, chain.n_q))

    def rows_of(self, t, Q, QD, work, damped, tally: _Tally, out: np.ndarray | None = None) -> np.ndarray:
        """Output rows (m, columns) of the states ``(t[k], Q[k], QD[k])`` with the joint-torque
        work and damping dissipation ``work[k]``, ``damped[k]``; the phase and the latch
        losses are the tally's (constant within a batch). Written into ``out`` if given."""
        ch = self.chain
        if out is None:
            out = np.empty((len(t), len(self.names)))
        if ch.backend == "numba":
            self._rows_compiled(t, Q, QD, work, damped, tally, out)
        else:
            self._rows_numpy(t, Q, QD, work, damped, tally, out)
        # the energy balance column holds the total energy: its residual against the first
        resid = out[:, self._resid_col]
        if math.isnan(tally.e0):
            tally.e0 = float(resid[0])
        resid -= tally.e0
        tally.max_residual = max(tally.max_residual, float(np.max(np.abs(resid))))
        return out

    def _rows_numpy(self, t, Q, QD, work, damped, tally: _Tally, out: np.ndarray) -> None:
        """:meth:`rows_of` by array operations (the reference of the compiled kernel), the
        energy balance column holding the total energy."""
        ch = self.chain
        n = ch.n_links
        ke, grav, hmom, tips, strain = ch.point_outputs_many(Q, QD)
        spring = ((ch.theta0 - Q[:, :n]) ** 2) @ (0.5 * ch.k_s)
        total = ke + strain + spring + grav - work + damped + tally.lost
        W = ch._W_tip
        root = np.where(ch._rigid, np.nan, Q @ ch._kappa_EI.T)
        cols = [t, float(tally.phase), np.degrees(Q[:, :n]), np.degrees(QD[:, :n]), Q @ W.T, QD @ W.T,
                tips[:, :, 0], tips[:, :, 1], root,
                ke, strain, spring, work, tally.lost, grav, damped, total, hmom]
        c = 0
        for v in cols:
            if np.ndim(v) == 2:
                out[:, c:c + v.shape[1]] = v
                c += v.shape[1]
            else:
                out[:, c] = v
                c += 1

    def _rows_compiled(self, t, Q, QD, work, damped, tally: _Tally, out: np.ndarray) -> None:
        """:meth:`rows_of` by the compiled kernel :func:`flexdeploy.compiled.outputs.output_rows` (one pass per row)."""
        from .compiled.outputs import output_rows

        ch = self.chain
        f64 = np.float64
        output_rows(ch._layout, np.ascontiguousarray(Q, dtype=f64), np.ascontiguousarray(QD, dtype=f64),
                    np.ascontiguousarray(t, dtype=f64), np.ascontiguousarray(work, dtype=f64),
                    np.ascontiguousarray(damped, dtype=f64), float(tally.phase), float(tally.lost),
                    ch.has_gravity, ch._kappa_EI, ch._rigid, out)

    def _grow(self, m: int) -> None:
        need = self._n + m
        if need <= self._q.shape[0]:
            return
        cap = max(need, self._q.shape[0] + self._q.shape[0] // 2)
        for name in ("_rows", "_q", "_qd"):
            old = getattr(self, name)
            new = np.empty((cap, old.shape[1]))
            new[:self._n] = old[:self._n]
            setattr(self, name, new)

    def reserve(self, m: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Room for ``m`` more states: views ``(q, qd)`` of the next ``m`` rows, which the
        compiled loop fills and :meth:`commit` then records (None when streaming)."""
        if self._files is not None:
            return None
        self._grow(m)
        return self._q[self._n:self._n + m], self._qd[self._n:self._n + m]

    def commit(self, t, work, damped, tally: _Tally) -> None:
        """Record the ``len(t)`` states written into the rows :meth:`reserve` gave."""
        m = len(t)
        if not m:
            return
        a, b = self._n, self._n + m
        self.rows_of(t, self._q[a:b], self._qd[a:b], work, damped, tally, out=self._rows[a:b])
        self._n = b

    def record_batch(self, t, Q, QD, work, damped, tally: _Tally) -> None:
        m = len(t)
        if not m:
            return
        if self._files is not None:
            rows = self.rows_of(t, Q, QD, work, damped, tally)
            for f, a in zip(self._files, (rows, Q, QD)):
                np.ascontiguousarray(a, dtype=np.float64).tofile(f)
            self._n += m
            return
        self._grow(m)
        a, b = self._n, self._n + m
        self._q[a:b] = Q
        self._qd[a:b] = QD
        self.commit(t, work, damped, tally)

    def record(self, s: StepState, tally: _Tally) -> None:
        self.record_batch(np.array([s.t]), s.q[None, :], s.qd[None, :], np.array([tally.work_torque]),
                          np.array([tally.damped]), tally)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, q, qd)`` of everything recorded (memory-mapped, read-only, if streamed)."""
        if self._files is None:
            n = self._n
            if 2 * n < self._q.shape[0]:  # do not keep a reservation twice the series alive
                return self._rows[:n].copy(), self._q[:n].copy(), self._qd[:n].copy()
            return self._rows[:n], self._q[:n], self._qd[:n]
        for f in self._files:
            f.close()
        widths = (len(self.names), self.chain.n_q, self.chain.n_q)
        return tuple(np.memmap(f.name, dtype=np.float64, mode="r", shape=(self._n, w))
                     for f, w in zip(self._files, widths))


def _ordinary_loop(chain: Chain, stepper: GeneralizedAlpha, sv, theta_lock, direction):
    """The runner of ordinary steps (compiled on the numba backend, interpreted on the
    numpy one: the same code). The tests replace it by None to take every step with
    :meth:`GeneralizedAlpha.step` instead, the full Newton iteration it is checked against."""
    from .compiled.loop import OrdinaryLoop

    return OrdinaryLoop(chain, stepper, sv, theta_lock, direction)


def _stepper(model: Model, backend: str = "numba") -> GeneralizedAlpha:
    sv = model.solver
    rho = None if sv.scheme == "newmark" else sv.rho_inf
    return GeneralizedAlpha(rho, sv.newton_rtol, sv.newton_atol, sv.newton_max_iter, compiled=backend == "numba")


def _failure_message(s: StepState, h: float, status: NewtonStatus, cuts: int, model: Model) -> str:
    sv = model.solver
    if status.reason == "max_iter":
        cause = (f"Newton's method used all solver.newton_max_iter = {sv.newton_max_iter} iterations without "
                 f"meeting its tolerance (last increment {status.increment_norm:.3e}); raise "
                 "solver.newton_max_iter (10-20 is usual)")
        if sv.newton_max_iter >= 10:
            cause += " or reduce solver.dt_s"
    else:
        cause = {
            "diverged": "Newton's method diverged (its increments grew): reduce solver.dt_s; the motion is too "
                        "fast for the step, or the configuration is singular",
            "nonfinite": "the state became non-finite (inf/NaN): check the inputs for extreme values, or reduce "
                         "solver.dt_s",
            "singular": "the Newton matrix is singular: a link or joint without mass or stiffness?",
        }.get(status.reason, status.reason)
    return (f"time integration failed at t = {s.t:.6f} s after {cuts} step cuts "
            f"(last step {h:.3e} s, solver.dt_s = {sv.dt_s:g}): {cause}; "
            f"residual {status.residual_norm:.3e} after {status.iterations} iterations.")


_THREADPOOLS = []  # one threadpoolctl controller, made at the first run


def _blas_controller():
    """The BLAS thread pools of the process, found once: ``threadpool_limits`` scans the
    loaded libraries on every call (0.4 ms, 4 % of a 5 s rigid run)."""
    if not _THREADPOOLS:
        from threadpoolctl import ThreadpoolController

        _THREADPOOLS.append(ThreadpoolController())
    return _THREADPOOLS[0]


def simulate(model: Model, progress: bool = False, backend: str = "numba") -> Result:
    """Run the deployment of ``model`` from t = 0 to ``model.solver.t_end_s``.

    ``progress``: show a progress bar (tqdm); it never changes a number. ``backend``:
    ``"numba"`` (default) evaluates the chain with the compiled kernels and runs the
    ordinary steps compiled; ``"numpy"`` takes the same steps by the same code, evaluated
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

    from .compiled import assembly, loop, outputs  # noqa: F401  (the modules of the compiled kernels)

    imported = time.perf_counter() - t0
    with event.install_listener("numba:compiler_lock", event.TimingListener()) as timer:
        yield lambda: imported + (timer.duration if timer.done else 0.0)


def _simulate(model: Model, progress: bool, backend: str, compile_s) -> Result:
    wall0 = time.perf_counter() - compile_s()  # the kernels' imports are in compile_s
    chain = Chain(model, backend=backend)
    sv = model.solver
    n = chain.n_links
    stepper = _stepper(model, backend)
    theta_lock = np.array([j.theta_lock if j.theta_lock is not None else np.nan for j in model.joints])
    direction = np.array([j.lock_direction for j in model.joints])
    q0, v0 = chain.initial_state()
    free = np.arange(chain.n_q)
    state = _singular_is_failure(stepper.start, 0.0, chain, 0.0, q0, v0, free)
    tally = _Tally()
    every = model.output.every
    # the rows of a run on the grid, and a few for the lock instants (np.empty: the pages
    # of rows never written, as when a run stops at a lock, are never touched)
    rec = _Recorder(chain, stream=model.output.stream, capacity=sv.n_steps_nominal // every + 8 + 4 * n)
    events: list[dict] = []
    rec.record(state, tally)
    _track_tips(chain, state, tally)
    stop = False

    lockable_cache: dict[int, np.ndarray] = {}

    def lockable() -> np.ndarray:
        key = free.size  # free only ever loses joints, one per lock
        if key not in lockable_cache:
            lockable_cache[key] = np.array([j for j in range(n) if direction[j] != 0 and j in free], dtype=int)
        return lockable_cache[key]

    def attempt(s: StepState, h: float) -> tuple[StepState, float]:
        """One accepted step of length <= h (halving on failure)."""
        hh = h
        for cut in range(sv.max_step_cuts + 1):
            new, st = stepper.step(chain, s, hh, free)
            tally.newton_iterations += st.iterations
            if st.converged:
                return new, hh
            tally.step_cuts += 1
            if cut == sv.max_step_cuts:
                raise SimulationError(_failure_message(s, hh, st, cut, model))
            hh *= 0.5
        raise AssertionError("unreachable")

    n_steps = sv.n_steps_nominal
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", leave=False, dynamic_ncols=True)
    h_ok = sv.dt_s
    fast = _ordinary_loop(chain, stepper, sv, theta_lock, direction)
    # the last step is an ordinary one when it ends on the grid exactly (else it is shortened
    # to end at t_end_s, and the Python loop takes it)
    k_last = n_steps if n_steps * sv.dt_s == sv.t_end_s else n_steps - 1
    k = 1
    try:
        while k <= n_steps:
            if fast is not None and k <= k_last and free.size and 2.0 * h_ok >= k * sv.dt_s - state.t \
                    and abs(state.t - (k - 1) * sv.dt_s) <= 1e-12 * max(1.0, state.t):
                # a run of ordinary steps; it stops before any step that needs more
                k1 = min(k_last, k + (n_steps // 50 + 1 if bar is not None else n_steps))
                dest = rec.reserve(min(fast.rows_per_call, (k1 - k) // every + 1))
                state, k_next, code, rows, acc = fast.run(state, k, k1, free, lockable(), tally.work_torque,
                                                          tally.damped, every, out=dest)
                if dest is None:
                    rec.record_batch(rows.t, rows.q, rows.qd, rows.work, rows.dissipation, tally)
                else:
                    rec.commit(rows.t, rows.work, rows.dissipation, tally)
                tally.work_torque, tally.damped = float(acc.work[0]), float(acc.dissipation[0])
                tally.newton_iterations += int(acc.iterations[0])
                tally.factorizations += int(acc.factorizations[0])
                tally.steps += int(acc.steps[0])
                for i in range(n):
                    key = (tally.phase, i)
                    tally.max_tip[key] = max(tally.max_tip.get(key, 0.0), float(acc.max_tip[i]))
                if bar is not None:
                    bar.update(k_next - k)
                k = k_next
                h_ok = sv.dt_s
                if k > n_steps and n_steps % every:
                    rec.record(state, tally)  # the last state, off the recording schedule
                if code in (fast.OK, fast.BUFFER_FULL):
                    continue
            t_target = min(k * sv.dt_s, sv.t_end_s)
            while state.t < t_target - 1e-12 * max(1.0, t_target) and not stop:
                h = min(t_target - state.t, 2.0 * h_ok)
                if t_target - state.t - h < 1e-12 * max(1.0, t_target):
                    h = t_target - state.t
                new, h_used = attempt(state, h)
                # only a cut lowers the step the next one starts from: a step shortened to
                # land on the grid (after a lock split one) is no sign of trouble
                h_ok = h_used if h_used < h else max(h_ok, h_used)
                cand = _crossing(state, new, lockable(), theta_lock, direction)
                latch_j = None
                if cand is not None:
                    def trial(hh: float, s0: StepState = state):
                        st_new, status = stepper.step(chain, s0, hh, free)
                        tally.newton_iterations += status.iterations
                        return st_new, status

                    try:
                        located, trials = locate(trial, state, h_used, cand, theta_lock[cand.joint],
                                                 int(direction[cand.joint]), sv.lock_tol_rad)
                    except RuntimeError as exc:
                        raise SimulationError(str(exc)) from None
                    tally.location_trials += trials
                    if located is not None:
                        new = located
                        latch_j = cand.joint
                _account(chain, state, new, tally)
                tally.steps += 1
                state = new
                _track_tips(chain, state, tally)
                if latch_j is not None:
                    state, ev = _singular_is_failure(_lock, state.t, chain, stepper, state, latch_j, free, theta_lock,
                                                     tally, rec, stop_only=sv.stop_at_lock)
                    events.append(ev)
                    if sv.stop_at_lock:
                        stop = True
                    else:
                        free = free[free != latch_j]
                        state = _singular_is_failure(stepper.restart, state.t, chain, state, free)
                        tally.phase += 1
                        rec.record(state, tally)
            if bar is not None:
                bar.update(1)
            if stop:
                break
            if k % every == 0 or k == n_steps:
                rec.record(state, tally)
            k += 1
    finally:
        if bar is not None:
            bar.close()
    compiled = compile_s()
    wall = time.perf_counter() - wall0 - compiled
    rows, q_rows, qd_rows = rec.arrays()
    status, reasons, warnings = _verdict(model, tally, rows, rec.names)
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
        "max_abs_tip_deflection_m": _max_tip_table(tally, n),
        "energy_residual_max_j": tally.max_residual,
        "warnings": warnings,
        "notes": model.unused_options(),
        "energy_residual_final_j": float(rows[-1, rec.names.index("energy_residual_j")]),
        "run_id": run_id(rows),
    }
    result = Result(model=model, columns=dict(zip(rec.names, rows.T)), events=events, summary=summary,
                    q=q_rows, qd=qd_rows)
    result.storage = rec.storage  # the streamed files live as long as the result
    return result


WARN_ENERGY_RESIDUAL_RATIO = 0.01  # a residual above 1 % of the largest energy: a warning


def _verdict(model: Model, tally: _Tally, rows: np.ndarray, names: list[str]) -> tuple[str, list[str], list[str]]:
    """``(status, reasons, warnings)`` of a finished run: ``failed`` when the energy balance
    residual or a tip deflection exceeds its limit in ``model.solver`` (the reasons say
    which, with the value and the limit), else ``warning`` when there are warnings, else
    ``ok``. An energy balance that drifts means an unresolved or unstable integration (the
    undamped Newmark rule can go energy-unstable on the stiff modes of a flexible chain
    when the step is too large); a tip deflection of a sizeable fraction of the link
    leaves the small-deflection model (docs/theory.md)."""
    sv = model.solver
    scale = max(float(np.max(np.abs(rows[:, names.index(k)]), initial=0.0)) for k in
                ("energy_kinetic_j", "energy_strain_j", "energy_spring_j"))
    if sv.scheme == "newmark":
        advice = "reduce solver.dt_s"
    else:
        advice = ("reduce solver.dt_s (the numerical dissipation of generalized-alpha counts in this "
                  "residual too: solver.rho_inf closer to 1 dissipates less)")
    failed, warnings = [], []
    ratio = tally.max_residual / scale if scale > 0 else 0.0
    if not math.isfinite(tally.max_residual) or ratio > sv.max_energy_residual_ratio:
        failed.append(f"energy balance residual {tally.max_residual:.3e} J is {100 * ratio:.3g} % of the largest "
                      f"energy ({scale:.3e} J), beyond solver.max_energy_residual_ratio = "
                      f"{sv.max_energy_residual_ratio:g}: the integration is unstable or unresolved; {advice}")
    elif ratio > WARN_ENERGY_RESIDUAL_RATIO:
        warnings.append(f"energy balance residual {tally.max_residual:.3e} J exceeds "
                        f"{100 * WARN_ENERGY_RESIDUAL_RATIO:g} % of the largest energy ({scale:.3e} J): the step "
                        f"is too large for this motion; {advice}")
    worst = None
    for (phase, i), w in tally.max_tip.items():
        r = w / model.links[i].length_m
        if not math.isfinite(r) or r > sv.max_tip_deflection_ratio:
            if worst is None or not r <= worst[0]:
                worst = (r, w, phase, i)
    if worst is not None:
        r, w, phase, i = worst
        failed.append(f"tip deflection of link {i + 1} reached {w * 1e3:.4g} mm = {100 * r:.3g} % of its length "
                      f"in phase {phase}, beyond solver.max_tip_deflection_ratio = {sv.max_tip_deflection_ratio:g} "
                      "(the small-deflection model's validity)")
    if tally.step_cuts:
        warnings.append(f"{tally.step_cuts} step(s) were cut to converge Newton's method")
    if failed:
        return "failed", failed, warnings
    return ("warning" if warnings else "ok"), warnings, warnings


def _singular_is_failure(fn, t: float, *args, **kwargs):
    """``fn(*args, **kwargs)``, a singular mass matrix (valid inputs that are numerically
    extreme together) raised as the :class:`SimulationError` it is."""
    try:
        return fn(*args, **kwargs)
    except np.linalg.LinAlgError as exc:
        raise SimulationError(f"the mass matrix is singular at t = {t:.6f} s ({exc}): the inputs are valid one "
                              "by one but numerically extreme together (masses or stiffnesses many orders of "
                              "magnitude apart?)") from None


def _crossing(s0: StepState, s1: StepState, joints: np.ndarray, theta_lock, direction):
    """:func:`find_crossing`, skipped when no joint can cross: on ``[0, 1]`` the cubic
    Hermite interpolant it examines is at most ``max(g0, g1) + 4/27 (|d0| + |d1|)`` (the
    end-value weights are in [0, 1] and sum to 1, the slope weights are at most 4/27 in
    magnitude), so if that bound is negative for every joint it returns None anyway."""
    h = s1.t - s0.t
    for j in joints.tolist():  # a few joints: plain floats are faster than numpy here
        d = float(direction[j])
        g0 = d * (float(s0.q[j]) - float(theta_lock[j]))
        g1 = d * (float(s1.q[j]) - float(theta_lock[j]))
        if not max(g0, g1) + HERMITE_SLOPE_BOUND * h * (abs(float(s0.qd[j])) + abs(float(s1.qd[j]))) < 0.0:
            return find_crossing(s0, s1, joints, theta_lock, direction)
    return None


def _account(chain: Chain, s0: StepState, s1: StepState, tally: _Tally) -> None:
    """Work of joint torques and damping over a step (:meth:`Chain.energy_flows`)."""
    work, dissipation = chain.energy_flows(s0.q, s0.qd, s1.q, s1.qd)
    tally.work_torque += work
    tally.damped += dissipation


def _track_tips(chain: Chain, s: StepState, tally: _Tally) -> None:
    w = chain.tip_deflection(s.q)
    for i in range(chain.n_links):
        key = (tally.phase, i)
        tally.max_tip[key] = max(tally.max_tip.get(key, 0.0), abs(float(w[i])))


def _max_tip_table(tally: _Tally, n: int) -> dict:
    out: dict = {}
    for (phase, i), v in sorted(tally.max_tip.items()):
        out.setdefault(f"phase_{phase}", {})[f"link_{i + 1}"] = v
    return out


def _lock(chain: Chain, stepper, state: StepState, j: int, free: np.ndarray, theta_lock, tally: _Tally,
          rec: _Recorder, stop_only: bool) -> tuple[StepState, dict]:
    """Apply the latch of joint ``j`` at ``state`` and return the post-lock state and event."""
    n = chain.n_links
    q = state.q.copy()
    lock_err = float(q[j] - theta_lock[j])
    rec.record(state, tally)  # the pre-lock instant
    M = chain.mass_matrix(q)
    ke_before = 0.5 * float(state.qd @ M @ state.qd)
    h_before = chain.angular_momentum(q, state.qd)
    ev = {"t_s": state.t, "joint": j + 1, "kind": "stop" if stop_only else "lock",
          "theta_deg": math.degrees(q[j]), "lock_error_rad": lock_err}
    for i in range(n):
        ev[f"theta_{i + 1}_deg"] = math.degrees(q[i])
    for i in range(n):
        ev[f"omega_before_{i + 1}_deg_s"] = math.degrees(state.qd[i])
    if stop_only:
        for i in range(n):
            ev[f"omega_after_{i + 1}_deg_s"] = math.degrees(state.qd[i])
        ev.update(kinetic_before_j=ke_before, kinetic_after_j=ke_before, energy_lost_j=0.0,
                  latch_angular_impulse_nms=0.0, angular_momentum_before_nms=h_before,
                  angular_momentum_after_nms=h_before)
        return state, ev
    q[j] = theta_lock[j]  # within lock_tol_rad already; makes the locked angle exact
    latch = momentum_balance(M, state.qd, free, j)
    ke_after = 0.5 * float(latch.qd_after @ M @ latch.qd_after)
    tally.lost += latch.energy_lost
    for i in range(n):
        ev[f"omega_after_{i + 1}_deg_s"] = math.degrees(latch.qd_after[i])
    ev.update(kinetic_before_j=ke_before, kinetic_after_j=ke_after, energy_lost_j=latch.energy_lost,
              latch_angular_impulse_nms=latch.impulse, angular_momentum_before_nms=h_before,
              angular_momentum_after_nms=chain.angular_momentum(q, latch.qd_after))
    new = StepState(state.t, q, latch.qd_after, state.qdd, state.aux)
    return new, ev
