"""The output recorder of a run: rows of the time series from states, in memory or streamed.

:class:`Recorder` builds the output rows (docs/outputs.md, the columns of
:func:`flexdeploy.columns.column_layout`) from states, a batch at a time, and keeps them in
memory or (``stream``) appends them to raw float64 files in a temporary directory,
memory-mapped at the end. It also keeps the energy balance: the total energy of the first
row is the reference of every row's residual, and the largest residual is tracked.

In memory, rows and states go into arrays of ``capacity`` rows (at most ``INITIAL_BYTES`` of
them at first, grown by half when a batch does not fit), and the compiled loop writes its
states straight into them (:meth:`Recorder.reserve`, :meth:`Recorder.commit`): no copy per
batch and no concatenation at the end (docs/performance.md).
"""

from __future__ import annotations

import math
import os

import numpy as np

from .chain import Chain
from .columns import column_layout, driven_joints, flows, latch_joints
from .integrate import StepState


class Recorder:
    """The rows of one run of ``chain``'s model. ``e0``: the total energy of the first row
    (NaN before one is recorded); ``max_residual``: the largest ``|energy_residual_j|`` so far."""

    INITIAL_BYTES = 64 << 20

    def __init__(self, chain: Chain, stream: bool = False, capacity: int = 1024):
        self.chain = chain
        self.columns, self.names = column_layout(chain.model)
        self.flows = flows(chain.n_links)
        self.latch_joints = np.array(latch_joints(chain.model), dtype=np.int64)
        self._resid_col = self.columns.energy_residual
        self.e0 = math.nan
        self.max_residual = 0.0
        #: the row of the largest |value| so far of each column of ``peak_columns``: (|value|, row)
        self.driven_joints = np.array(driven_joints(chain.model), dtype=np.int64)
        self.peak_columns = [self.columns.max_moment + i for i in range(chain.n_links)] + \
            [self.columns.latch_torque + a for a in range(self.latch_joints.size)] + \
            [self.columns.drive_torque + a for a in range(self.driven_joints.size)] + \
            [self.columns.cable_loop_torque + a for a in range(len(chain.model.cable_loops))]
        self.peaks = {c: (-1.0, 0) for c in self.peak_columns}
        self.storage = None
        self._files = None
        self._n = 0
        # the compiled output kernel's work arrays: the tip positions, products, momenta
        self._work = (np.empty((chain.n_links, 2)), np.empty((4, chain.n_q)), np.empty(4))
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

    def rows_of(self, t, Q, QD, flows, phase: int, lost: float, out: np.ndarray | None = None) -> np.ndarray:
        """Output rows (m, columns) of the states ``(t[k], Q[k], QD[k])`` with the energy flows
        ``flows[k]`` so far (m, n_flows), in ``phase`` with the latch losses ``lost`` so far
        (constant within a batch). Written into ``out`` if given."""
        ch = self.chain
        if out is None:
            out = np.empty((len(t), len(self.names)))
        flows = np.ascontiguousarray(flows, dtype=np.float64).reshape(len(t), self.flows.n_flows)
        if ch.backend == "numba":
            self._rows_compiled(t, Q, QD, flows, phase, lost, out)
        else:
            self._rows_numpy(t, Q, QD, flows, phase, lost, out)
        # the energy balance column holds the total energy: its residual against the first
        resid = out[:, self._resid_col]
        if math.isnan(self.e0):
            self.e0 = float(resid[0])
        resid -= self.e0
        self.max_residual = max(self.max_residual, float(np.max(np.abs(resid))))
        return out

    def _rows_numpy(self, t, Q, QD, flows, phase, lost, out: np.ndarray) -> None:
        """:meth:`rows_of` by array operations and the joints' laws interpreted (the
        reference of the compiled kernel), the energy balance column holding the total
        energy."""
        ch, c, fl = self.chain, self.columns, self.flows
        n = ch.n_links
        ke, grav, hmom, tips, strain = ch.point_outputs_many(Q, QD)
        tip, peak = ch.moment_columns(Q)
        pot = np.array([ch.joint_potentials(q) for q in Q]).reshape(-1, 2)
        spring, latch = pot[:, 0], pot[:, 1]
        work, damped, hinge = flows[:, fl.work_torque], flows[:, fl.damped], flows[:, fl.hinge_damped]
        dissipated = np.sum(flows[:, fl.latch:fl.latch + n], axis=1)
        drive = flows[:, fl.work_drive]
        stiff = flows[:, fl.work_stiffening]
        e_loop = np.array([ch.loop_potential(q) for q in Q])
        loop_damped = flows[:, fl.loop_damped]
        W = ch._W_tip
        groups = {"t": t, "phase": float(phase), "theta": np.degrees(Q[:, :n]), "omega": np.degrees(QD[:, :n]),
                  "tip_w": Q @ W.T, "tip_wdot": QD @ W.T, "tip_x": tips[:, :, 0], "tip_y": tips[:, :, 1],
                  "root_moment": np.where(ch._rigid, np.nan, Q @ ch._kappa_EI.T),
                  "tip_moment": tip, "max_moment": peak,
                  "latch_torque": np.array([ch.latch_torques(q, qd, self.latch_joints) for q, qd in zip(Q, QD)]
                                           ).reshape(len(t), self.latch_joints.size),
                  "drive_torque": flows[:, fl.drive_torque + self.driven_joints],
                  "cable_loop_torque": np.array([ch.loop_torques(q, qd) for q, qd in zip(Q, QD)]
                                                ).reshape(len(t), ch.loops.ratio.size),
                  "energy_kinetic": ke, "energy_strain": strain, "energy_spring": spring, "energy_latch": latch,
                  "work_torque": work, "work_drive": drive, "work_stiffening": stiff, "energy_lost": lost,
                  "energy_gravity": grav, "energy_damped": damped, "energy_hinge_damped": hinge,
                  "energy_latch_dissipated": dissipated,
                  "energy_residual": (ke + strain + spring + latch + e_loop + grav - work - drive - stiff + damped
                                      + hinge + dissipated + loop_damped + lost),
                  "angular_momentum": hmom}
        if ch.loops.ratio.size:
            groups |= {"energy_cable_loop": e_loop, "energy_cable_loop_damped": loop_damped}
        if ch.base is not None:  # the body's pose, the momenta, the angular one about the centre of mass
            P, S = (np.array(v) for v in zip(*(ch.momenta(q, qd) for q, qd in zip(Q, QD))))
            bx, by, bp = ch.base_cols
            groups |= {"base_x": Q[:, bx], "base_y": Q[:, by], "base_attitude": np.degrees(Q[:, bp]),
                       "base_rate": np.degrees(QD[:, bp]), "linear_momentum_x": P[:, 0], "linear_momentum_y": P[:, 1],
                       "angular_momentum": hmom - (S[:, 0] * P[:, 1] - S[:, 1] * P[:, 0]) / ch.total_mass}
        for name, v in groups.items():
            at = getattr(c, name)
            if np.ndim(v) == 2:
                out[:, at:at + v.shape[1]] = v
            else:
                out[:, at] = v

    def _rows_compiled(self, t, Q, QD, flows, phase, lost, out: np.ndarray) -> None:
        """:meth:`rows_of` by the compiled kernel :func:`flexdeploy.compiled.outputs.output_rows` (one pass per row)."""
        from .compiled.outputs import output_rows

        ch = self.chain
        f64 = np.float64
        output_rows(ch._layout, self.columns, self.flows, self.latch_joints, self.driven_joints,
                    np.ascontiguousarray(Q, dtype=f64),
                    np.ascontiguousarray(QD, dtype=f64), np.ascontiguousarray(t, dtype=f64), flows,
                    float(phase), float(lost), ch.has_gravity, ch._kappa_EI, ch._rigid, out, *self._work)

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

    def commit(self, t, flows, phase: int, lost: float) -> None:
        """Record the ``len(t)`` states written into the rows :meth:`reserve` gave."""
        m = len(t)
        if not m:
            return
        a, b = self._n, self._n + m
        self._track(self.rows_of(t, self._q[a:b], self._qd[a:b], flows, phase, lost, out=self._rows[a:b]), a)
        self._n = b

    def _track(self, rows: np.ndarray, first: int) -> None:
        """Keep the largest ``|value|`` of each column of ``peak_columns`` and its row (the
        rows ``first ..`` are ``rows``): the loads of the run, without a pass over a
        streamed series at its end (:mod:`flexdeploy.loads`)."""
        for c in self.peak_columns:
            v = np.abs(rows[:, c])
            if not np.any(np.isfinite(v)):
                continue
            k = int(np.nanargmax(v))
            if v[k] > self.peaks[c][0]:
                self.peaks[c] = (float(v[k]), first + k)

    def record_batch(self, t, Q, QD, flows, phase: int, lost: float) -> None:
        """Record the states ``(t[k], Q[k], QD[k])`` (:meth:`rows_of`)."""
        m = len(t)
        if not m:
            return
        if self._files is not None:
            rows = self.rows_of(t, Q, QD, flows, phase, lost)
            self._track(rows, self._n)
            for f, a in zip(self._files, (rows, Q, QD)):
                np.ascontiguousarray(a, dtype=np.float64).tofile(f)
            self._n += m
            return
        self._grow(m)
        a, b = self._n, self._n + m
        self._q[a:b] = Q
        self._qd[a:b] = QD
        self.commit(t, flows, phase, lost)

    def record(self, s: StepState, flows: np.ndarray, phase: int, lost: float) -> None:
        """Record the one state ``s`` with the energy flows ``flows`` so far."""
        self.record_batch(np.array([s.t]), s.q[None, :], s.qd[None, :], np.asarray(flows)[None, :], phase, lost)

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
