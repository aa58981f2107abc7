"""The Python driver of the compiled loop: :class:`Stepper` calls :func:`.loop.advance`
(compiled on the numba backend, :data:`.loop.advance_numpy` on the numpy one) for a run's
blocks of steps, and keeps what the next call continues from: the output buffers, the
workspace of the free coordinates, the predictor's history length, the last converged step
length and the Newton step's memory (:class:`.newton.NewtonMemory`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..integrate import StepState
from .free_system import NO_FACTORS
from .loop import (
    BUFFER_FULL,
    EVENT,
    LOCATE_FAILED,
    OK,
    ROWS_PER_CALL,
    SINGULAR_MASS,
    STEP_FAILED,
    EventTargets,
    FreeSetStructure,
    LoopTally,
    LoopWorkspace,
    StepCounts,
    StepParams,
    advance,
    advance_numpy,
    free_set_structure,
    new_workspace,
    reference_workspace,
)
from .newton import STATUS_NAMES, NewtonMemory

__all__ = ["EventTargets", "LoopRows", "LoopRun", "StepFailure", "StepParams", "Stepper", "event_targets"]


class LoopRows(NamedTuple):
    """The output rows a call of :meth:`Stepper.run` recorded (views into buffers)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    flows: np.ndarray  # (rows, n_flows)


class StepFailure(NamedTuple):
    """Where and why a run could not go on (:meth:`Stepper.run`, codes ``STEP_FAILED`` and
    ``LOCATE_FAILED``): the step length tried last, its cuts and the Newton step's last
    status (a name of ``newton.STATUS_NAMES``), iterations and norms."""

    h: float
    cuts: int
    reason: str
    iterations: int
    residual_norm: float
    increment_norm: float


class LoopRun(NamedTuple):
    """What a call of :meth:`Stepper.run` returns: the state reached, the next grid step to
    take, why it stopped (``OK``, ``EVENT``, ``BUFFER_FULL``, ``STEP_FAILED``,
    ``LOCATE_FAILED``, ``SINGULAR_MASS``), the event target (its index in the call's
    :class:`EventTargets`) of an event or of a failed location, the rows recorded, the tally,
    the counts and the failure (None unless one)."""

    state: StepState
    k_next: int
    code: int
    target: int
    rows: LoopRows
    tally: LoopTally
    counts: StepCounts
    failure: StepFailure | None


class _Continuation(NamedTuple):
    """What a call of :meth:`Stepper.run` leaves for the next call to continue from: the
    state it returned, the free set's key, its workspace (factors, predictor history), the
    history length, the last step length that converged and the Newton step's memory."""

    state: StepState
    key: bytes
    workspace: LoopWorkspace
    n_hist: int
    h_ok: float
    memory: NewtonMemory


class Stepper:
    """The stepping of one run (:func:`advance`: compiled on the numba backend, interpreted
    with the numpy evaluation on the numpy backend), with the output buffers kept between
    calls.

    A call that starts from the state the previous call returned, with the same free
    coordinates and no restart, continues that call: same workspace, same predictor history.
    So where a run is split into calls (progress-bar updates, output buffers) never changes
    a number."""

    OK, EVENT, BUFFER_FULL = OK, EVENT, BUFFER_FULL
    STEP_FAILED, LOCATE_FAILED, SINGULAR_MASS = STEP_FAILED, LOCATE_FAILED, SINGULAR_MASS

    def __init__(self, chain, params: StepParams, rows_per_call: int = ROWS_PER_CALL):
        from ..columns import flows

        self.chain = chain
        self.params = params
        self.rows_per_call = rows_per_call
        self.out_t = np.empty(rows_per_call)
        self.out_w = np.empty((rows_per_call, flows(chain.n_links).n_flows))
        self._out_q = self._out_qd = None  # made at the first run that needs them
        self._per_free: dict[bytes, FreeSetStructure] = {}
        self._continuation: _Continuation | None = None

    def run(self, state: StepState, k0: int, k1: int, free: np.ndarray, targets: EventTargets,
            flows: np.ndarray, restart: bool, out: tuple | None = None) -> LoopRun:
        """Grid steps ``k0 .. k1`` from ``state`` (``restart``: make its accelerations
        consistent first), the events ``targets``, the energy flows so far ``flows``: a
        :class:`LoopRun` (its rows are views into the buffers: copy or use them before the
        next call).

        ``out = (q, qd)``: C-contiguous arrays of at most ``rows_per_call`` rows to record
        the states into (the recorder's own storage); else buffers of this object. The
        call stops with ``BUFFER_FULL`` when they are full."""
        ch = self.chain
        if out is None:
            if self._out_q is None:
                self._out_q = np.empty((self.rows_per_call, ch.n_q))
                self._out_qd = np.empty((self.rows_per_call, ch.n_q))
            out = (self._out_q, self._out_qd)
        out_q, out_qd = out
        m = out_q.shape[0]
        if not (m <= self.rows_per_call and out_qd.shape[0] == m and out_q.flags.c_contiguous
                and out_qd.flags.c_contiguous):
            raise ValueError(f"out: two C-contiguous arrays of the same 1..{self.rows_per_call} rows expected")
        compiled = ch.backend == "numba"
        if compiled:
            perm, arrow = ch.arrow_order(free)
        else:
            perm, arrow = np.ascontiguousarray(free, dtype=np.int64), None
        q, qd, qdd, aux = (np.array(a, dtype=float) for a in (state.q, state.qd, state.qdd, state.aux))
        tally = LoopTally(flows=np.array(flows, dtype=float), max_tip=np.zeros(ch.n_links))
        key = perm.tobytes()
        cont = self._continuation
        if cont is not None and cont.key == key:
            wk = cont.workspace  # the same free coordinates: the same work arrays
        elif compiled:
            if key not in self._per_free:
                self._per_free[key] = free_set_structure(ch._layout, perm, arrow)
            wk = new_workspace(ch._layout, perm, arrow, self._per_free[key])
        else:
            wk = reference_workspace(ch.n_q, perm)
        memory = NewtonMemory(NO_FACTORS, 0.0, 0)  # a new workspace: no factors
        if cont is not None and cont.state is state and cont.key == key:
            n_hist, h_ok, memory = cont.n_hist, cont.h_ok, cont.memory
        else:
            restart = True  # a state not from the previous call: its accelerations are made consistent
            # (after an event at the instant the previous call ended, its last converged step
            # length still bounds the next step)
            n_hist = 0
            h_ok = cont.h_ok if cont is not None and state.t == cont.state.t else self.params.dt
        step_run, system = (advance, ch._layout) if compiled else (advance_numpy, ch)
        res = step_run(system, perm, arrow, wk, wk.lowrank, q, qd, qdd, aux, float(state.t), int(k0), int(k1),
                       int(n_hist), float(h_ok), memory, bool(restart), self.params, targets, self.out_t[:m], out_q,
                       out_qd, self.out_w[:m], tally)
        nr = int(res.rows)
        rows = LoopRows(t=self.out_t[:nr], q=out_q[:nr], qd=out_qd[:nr], flows=self.out_w[:nr])
        new = StepState(float(res.t), q, qd, qdd, aux)
        self._continuation = _Continuation(state=new, key=key, workspace=wk, n_hist=int(res.n_hist),
                                           h_ok=float(res.h_ok), memory=res.memory)
        failure = None
        if res.code in (STEP_FAILED, LOCATE_FAILED):
            failure = StepFailure(h=float(res.h), cuts=int(res.cuts), reason=STATUS_NAMES[int(res.status)],
                                  iterations=int(res.iterations), residual_norm=float(res.residual_norm),
                                  increment_norm=float(res.increment_norm))
        return LoopRun(state=new, k_next=int(res.k), code=int(res.code), target=int(res.target), rows=rows,
                       tally=tally, counts=res.counts, failure=failure)


def event_targets(joints, angles, directions) -> EventTargets:
    """The :class:`EventTargets` of the lists ``joints`` (0-based), ``angles`` [rad] and
    ``directions`` (+1 rising, -1 falling)."""
    return EventTargets(joint=np.array(joints, dtype=np.int64), angle=np.array(angles, dtype=float),
                        direction=np.array(directions, dtype=float))
