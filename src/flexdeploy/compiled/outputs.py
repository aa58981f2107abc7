"""The quantities of output rows, compiled: kinetic and potential energy, tip positions and
deflections, the largest strain of each link (:func:`point_outputs` for one state,
:func:`point_outputs_many` for many), and whole rows of ``series`` (:func:`output_rows`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..hinges import joint_potential, latch_torque, loop_potential, loop_torque
from .elastic_products import _diag_axpy
from .link_terms import tip_w
from .numba_internals import load_quickly


@njit(cache=True)
def point_outputs(lay, q, qd):
    """``(kinetic energy, gravity potential, angular momentum about the origin, tips, strain
    energy)`` of the state ``(q, qd)``: :func:`_point_outputs_into` with a new ``tips``."""
    tips = np.empty((lay.B.shape[0], 2))
    ke, pot, hm, strain = _point_outputs_into(lay, q, qd, tips, np.empty((4, q.size)), np.empty(4))
    return ke, pot, hm, tips, strain


@njit(cache=True, inline="always")
def _point_outputs_into(lay, q, qd, tips, y, mom):
    """``(kinetic energy, gravity potential, angular momentum about the origin, tips, strain
    energy)`` (the output row of every step), from the inertia invariants of
    :func:`assemble`: with ``R, V`` the root position and velocity of link ``i``,
    ``T`` its frame, ``w`` its rate, ``mc = sum m c``, ``mv = sum m c'``,
    ``Ic = sum m |c|^2`` and ``s = sum m (S c) . c' = sum m c x c'``,

    * ``sum m |v|^2 / 2 = (m |V|^2 + 2 V . T (w S mc + mv) + w^2 Ic + 2 w s + e'.M_E e') / 2``,
    * ``-sum m r . g = -(m R + T mc) . g``,
    * ``sum m r x v = m R x V + R x T (w S mc + mv) + (T mc) x V + w Ic + s``;

    plus the joint and tip rotary inertias, and ``q^T K q / 2`` from ``K``; the tip positions
    go to ``tips`` (n, 2), the linear momentum ``sum m v`` and the first moment ``sum m r``
    to ``mom`` (4,), the rest is returned as ``(ke, pot, hm, strain)``. ``y`` (4, nq):
    work array for the products ``M_E e, G_E e, M_E e', K q`` (by diagonals, as in
    :func:`.elastic_products._band_products`)."""
    B, L, tc, tcy, fc, sl_lo, sl_hi, rc = lay.B, lay.L, lay.tc, lay.tcy, lay.fc, lay.sl_lo, lay.sl_hi, lay.rc
    rv, rJ, grav, mtot, MCx, MCy = lay.rv, lay.rJ, lay.grav, lay.mtot, lay.MCx, lay.MCy
    Cd, CSd, md = lay.Cd, lay.CSd, lay.md
    Id = lay.Id
    n, nq = B.shape
    nf = fc.shape[1]
    R0 = 0.0
    R1 = 0.0
    V0 = 0.0
    V1 = 0.0
    ke = 0.0
    pot = 0.0
    hm = 0.0
    strain = 0.0  # 0.5 q^T K q, on the pattern K shares with M_E, G_E (joint rows: none)
    mom[:] = 0.0
    D_off, D_val = lay.D_off, lay.D_val
    for r in range(nq):
        y[0, r] = 0.0
        y[1, r] = 0.0
        y[2, r] = 0.0
        y[3, r] = 0.0
    for d in range(D_off.size):
        o = D_off[d]
        _diag_axpy(y[0], D_val[0, d], q, o)
        _diag_axpy(y[1], D_val[1, d], q, o)
        _diag_axpy(y[2], D_val[0, d], qd, o)
        _diag_axpy(y[3], D_val[2, d], q, o)
    ix = lay.base_cols[0]
    if ix >= 0:  # the body at its centre of mass, and joint 1 on it at r_b + T(phi) d
        iy, ip = lay.base_cols[1], lay.base_cols[2]
        mb = lay.base_mass
        ke += 0.5 * mb * (qd[ix] * qd[ix] + qd[iy] * qd[iy])
        pot -= mb * (q[ix] * grav[0] + q[iy] * grav[1])
        hm += mb * (q[ix] * qd[iy] - q[iy] * qd[ix])
        mom[0] += mb * qd[ix]
        mom[1] += mb * qd[iy]
        mom[2] += mb * q[ix]
        mom[3] += mb * q[iy]
        c = np.cos(q[ip])
        s = np.sin(q[ip])
        dx, dy = lay.base_offset[0], lay.base_offset[1]
        td0 = c * dx - s * dy
        td1 = s * dx + c * dy
        R0 = q[ix] + td0
        R1 = q[iy] + td1
        V0 = qd[ix] - qd[ip] * td1
        V1 = qd[iy] + qd[ip] * td0
    for i in range(n):
        beta = 0.0
        w = 0.0
        for k in range(nf):
            f = fc[i, k]
            if f < 0:
                continue
            beta += B[i, f] * q[f]
            w += B[i, f] * qd[f]
        cb = np.cos(beta)
        sb = np.sin(beta)
        Ic = Id[i]
        s_scd = 0.0
        s_vv = 0.0
        mc0 = md[i, 0]
        mc1 = md[i, 1]
        mv0 = 0.0
        mv1 = 0.0
        for r in range(sl_lo[i], sl_hi[i]):
            yM = y[0, r]  # (M_E e)_r
            yG = y[1, r]  # (G_E e)_r
            yMd = y[2, r]  # (M_E e')_r
            kq = y[3, r]  # (K q)_r
            strain += q[r] * kq
            e = q[r]
            ed = qd[r]
            Ic += 2.0 * Cd[i, r] * e + e * yM
            s_scd += CSd[i, r] * ed + ed * yG
            s_vv += ed * yMd
            mc0 += MCx[i, r] * e
            mc1 += MCy[i, r] * e
            mv0 += MCx[i, r] * ed
            mv1 += MCy[i, r] * ed
        mt = mtot[i]
        # u = w S mc + mv in the link frame, then T u
        u0 = -w * mc1 + mv0
        u1 = w * mc0 + mv1
        tu0 = cb * u0 - sb * u1
        tu1 = sb * u0 + cb * u1
        tm0 = cb * mc0 - sb * mc1  # T mc
        tm1 = sb * mc0 + cb * mc1
        ke += 0.5 * (mt * (V0 * V0 + V1 * V1) + 2.0 * (V0 * tu0 + V1 * tu1) + w * w * Ic + 2.0 * w * s_scd + s_vv)
        pot -= (mt * R0 + tm0) * grav[0] + (mt * R1 + tm1) * grav[1]
        hm += mt * (R0 * V1 - R1 * V0) + (R0 * tu1 - R1 * tu0) + (tm0 * V1 - tm1 * V0) + w * Ic + s_scd
        mom[0] += mt * V0 + tu0
        mom[1] += mt * V1 + tu1
        mom[2] += mt * R0 + tm0
        mom[3] += mt * R1 + tm1
        c0 = L[i]
        c1 = tip_w(tc, tcy, i, q)
        d1 = tip_w(tc, tcy, i, qd)
        l0 = -c1 * w
        l1 = c0 * w + d1
        R0, R1 = R0 + cb * c0 - sb * c1, R1 + sb * c0 + cb * c1
        V0, V1 = V0 + cb * l0 - sb * l1, V1 + sb * l0 + cb * l1
        tips[i, 0] = R0
        tips[i, 1] = R1
    for r in range(rJ.size):
        om = 0.0
        for k in range(rc.shape[1]):
            if rc[r, k] < 0:
                continue
            om += rv[r, k] * qd[rc[r, k]]
        ke += 0.5 * rJ[r] * om * om
        hm += rJ[r] * om
    return ke, pot, hm, 0.5 * strain


@njit(cache=True)
def point_outputs_many(lay, Q, QD):
    """:func:`point_outputs` of each row of ``Q``, ``QD``: arrays ``(ke, pot, hm, tips, strain)``."""
    m = Q.shape[0]
    n = lay.B.shape[0]
    ke = np.empty(m)
    pot = np.empty(m)
    hm = np.empty(m)
    strain = np.empty(m)
    tips = np.empty((m, n, 2))
    y = np.empty((4, Q.shape[1]))
    mom = np.empty(4)
    for r in range(m):
        ke[r], pot[r], hm[r], strain[r] = _point_outputs_into(lay, Q[r], QD[r], tips[r], y, mom)
    return ke, pot, hm, tips, strain


@njit(cache=True, inline="always")
def _link_moments(ms, i, q):
    """``(tip moment, largest |moment|)`` of link ``i`` at ``q`` from its stations; NaN, NaN
    for a rigid link."""
    if ms.hi[i] == ms.lo[i]:
        return np.nan, np.nan
    peak = 0.0
    m = 0.0
    for s in range(ms.lo[i], ms.hi[i]):
        m = 0.0
        for k in range(ms.cols.shape[1]):
            c = ms.cols[s, k]
            if c < 0:
                continue
            m += ms.vals[s, k] * q[c]
        if abs(m) > peak:
            peak = abs(m)
    return m, peak


@njit(cache=True)
def output_rows(lay, cols, fl, latch_joints, driven_joints, Q, QD, t, flows, phase, lost, has_gravity, kappa_EI,
                rigid, out, tips, y, momenta):
    """The output rows of the states ``Q[k], QD[k]`` at ``t[k]`` with the energy flows
    ``flows[k]`` so far (:class:`flexdeploy.columns.Flows` ``fl``), written into ``out`` (m,
    columns) at the offsets ``cols`` (:class:`flexdeploy.columns.Columns`), with the
    energy balance column holding the *total* energy (the caller subtracts its initial value),
    and the moments at the links' tips and the largest along them from the layout's moment
    stations (:class:`.layout.MomentStations`; NaN for rigid links): the numbers of
    ``flexdeploy.recorder.Recorder.rows_of`` on the numpy path (``kappa_EI``: the
    root-moment rows of the chain, ``rigid``: links without elastic DOFs, ``latch_joints``,
    ``driven_joints``: the joints with a lock angle and with a drive, in the order of their
    columns; the tip deflections from
    the layout's tip columns, as :func:`tip_w`), in one pass instead of some twenty array
    operations per batch. ``tips`` (links, 2), ``y`` (4, coordinates) and ``momenta`` (4):
    work arrays of the caller's. The kernel allocates nothing: code that allocates imports
    ``numba.np.arrayobj`` when its cache loads (docs/performance.md, "Process start")."""
    m, nq = Q.shape
    n = lay.B.shape[0]
    tc, tcy, laws, js = lay.tc, lay.tcy, lay.joints, lay.joint_state
    to_deg = 180.0 / np.pi
    bx = lay.base_cols[0]
    m_all = lay.total_mass
    for r in range(m):
        q = Q[r]
        qd = QD[r]
        ke, pot, hm, strain = _point_outputs_into(lay, q, qd, tips, y, momenta)
        if not has_gravity:
            pot = 0.0
        row = out[r]
        row[cols.t] = t[r]
        row[cols.phase] = phase
        spring = 0.0
        latch = 0.0
        for i in range(n):
            e_s, e_l = joint_potential(laws, js, i, q[i])
            spring += e_s
            latch += e_l
            mom = 0.0
            for c in range(nq):
                mom += kappa_EI[i, c] * q[c]
            row[cols.theta + i] = q[i] * to_deg
            row[cols.omega + i] = qd[i] * to_deg
            row[cols.tip_w + i] = tip_w(tc, tcy, i, q)
            row[cols.tip_wdot + i] = tip_w(tc, tcy, i, qd)
            row[cols.tip_x + i] = tips[i, 0]
            row[cols.tip_y + i] = tips[i, 1]
            row[cols.root_moment + i] = np.nan if rigid[i] else mom
            tip, peak = _link_moments(lay.moments, i, q)
            row[cols.tip_moment + i] = tip
            row[cols.max_moment + i] = peak
        for a in range(latch_joints.size):
            j = latch_joints[a]
            row[cols.latch_torque + a] = latch_torque(laws, js, j, q[j], qd[j])[0]
        fr = flows[r]
        for a in range(driven_joints.size):
            row[cols.drive_torque + a] = fr[fl.drive_torque + driven_joints[a]]
        loops = lay.loops
        for a in range(loops.ratio.size):
            row[cols.cable_loop_torque + a] = loop_torque(loops, a, q, qd)[0]
        e_loop = loop_potential(loops, q)
        if loops.ratio.size:
            row[cols.energy_cable_loop] = e_loop
            row[cols.energy_cable_loop_damped] = fr[fl.loop_damped]
        dissipated = 0.0
        for j in range(n):
            dissipated += fr[fl.latch + j]
        row[cols.energy_kinetic] = ke
        row[cols.energy_strain] = strain
        row[cols.energy_spring] = spring
        row[cols.energy_latch] = latch
        row[cols.work_torque] = fr[fl.work_torque]
        row[cols.work_drive] = fr[fl.work_drive]
        row[cols.work_stiffening] = fr[fl.work_stiffening]
        row[cols.energy_lost] = lost
        row[cols.energy_gravity] = pot
        row[cols.energy_damped] = fr[fl.damped]
        row[cols.energy_hinge_damped] = fr[fl.hinge_damped]
        row[cols.energy_latch_dissipated] = dissipated
        row[cols.energy_residual] = (ke + strain + spring + latch + e_loop + pot - fr[fl.work_torque]
                                     - fr[fl.work_drive] - fr[fl.work_stiffening] + fr[fl.damped]
                                     + fr[fl.hinge_damped] + dissipated + fr[fl.loop_damped] + lost)
        row[cols.angular_momentum] = hm
        if bx >= 0:  # on a free base: its pose, the momenta, the angular one about the centre of mass
            row[cols.base_x] = q[bx]
            row[cols.base_y] = q[bx + 1]
            row[cols.base_attitude] = q[bx + 2] * to_deg
            row[cols.base_rate] = qd[bx + 2] * to_deg
            row[cols.linear_momentum_x] = momenta[0]
            row[cols.linear_momentum_y] = momenta[1]
            row[cols.angular_momentum] = hm - (momenta[2] * momenta[1] - momenta[3] * momenta[0]) / m_all


load_quickly(point_outputs, point_outputs_many, output_rows)  # (the kernels Python calls)
