"""Chain dynamics: kinematics, mass matrix M(q), inertia and internal forces, tangents.

Generalized coordinates ``q = [theta_1 .. theta_n, e_1, .., e_n]``: the joint angles
(radians, each positive in its joint's sense ``s_i``) and each link's elastic DOFs
``e_i`` (see :mod:`flexdeploy.elements.beam`), and on a free base its centre of mass and
attitude ``x, y, phi`` last (joint 1 at ``r_b + T(phi) d``, ``beta_1 = phi + s_1 theta_1``,
the body a mass point and a rotary inertia on ``phi``; docs/theory.md §The free base).
Frame angles are linear in ``q``::

    beta_1 = s_1 theta_1
    beta_i = beta_{i-1} + psi_{i-1}(l_{i-1}) + s_i theta_i          (beta = B q)

    r_1 = 0,   r_{i+1} = r_i + T(beta_i) [l_i, w_i(l_i)]
    material point of link i:  r = r_i + T(beta_i) c,  c = [x - y psi_i(x), y + w_i(x)]

Every quadrature point of every link (two per station through the thickness, so the
section rotary inertia is in) and every tip mass is a mass point ``p`` with position
``r_p(q)``, Jacobian ``J_p = dr_p/dq`` and acceleration ``a_p = J_p qdd + Jdot_p qd``.
The generalized inertia force is ``Q = sum_p m_p J_p^T (a_p - g) + M_rot qdd`` (``M_rot``:
joint and tip rotary inertias, whose angles are linear in q), so that ``M = dQ/dqdd``,
``C_t = dQ/dqd`` and ``K_t = dQ/dq`` are exact derivatives of one expression; the
geometric part of ``K_t`` (from ``dJ_p/dq``) comes out symmetric. All of it follows
from the kinetic energy of docs/theory.md §Energies without further approximation; the tests check it
against finite differences of the Lagrangian.

The residual of the equations of motion is ``R(q, qd, qdd) = Q + f_int - f_ext`` with
``f_int = K e + C_d e_dot`` and ``f_ext`` the generalized torques of the joints' laws
(spring, torque, friction, damper, latch: :mod:`flexdeploy.hinges`, whose memory during a
run, the friction state and the engaged latches, is the chain's ``joint_state``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chain_outputs import ChainOutputs, _rot
from .chain_stiffening import chain_grams, point_grams, stiffening_forms, stiffening_terms
from .elements import LinkFE
from .elements.kept import link_fe
from .model import ConfigError, Model

_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # d T(beta)/d beta = T S
_HINGES: dict = {}  # the compiled laws as plain Python, made at their first use


def _hinge(name: str, module: str = "hinges"):
    """The law ``flexdeploy.<module>.<name>`` (hinges, drives, elements.stiffening) run by
    the interpreter (the numpy backend's evaluation; the compiled kernels inline the same
    code)."""
    if (module, name) not in _HINGES:
        from importlib import import_module

        from .interpreted import interpreted

        _HINGES[module, name] = interpreted(getattr(import_module(f"flexdeploy.{module}"), name))
    return _HINGES[module, name]




@dataclass
class PointState:
    """Per-mass-point kinematics, stacked over all points (P points, n_q coordinates)."""

    r: np.ndarray  # (P, 2) global positions [m]
    J: np.ndarray  # (P, 2, n_q) dr/dq
    a: np.ndarray | None = None  # (P, 2) accelerations [m/s^2]
    E: np.ndarray | None = None  # (P, 2, n_q) da/dqd
    D: np.ndarray | None = None  # (P, 2, n_q) da/dq at fixed qd, qdd
    tips: np.ndarray | None = None  # (n, 2) global tip positions of each link
    root_a: np.ndarray | None = None  # (n, 2) acceleration of each link's root [m/s^2]
    root_J: np.ndarray | None = None  # (n, 2, n_q) its Jacobian


BACKENDS = ("numba", "numpy")


class Chain(ChainOutputs):
    """The discretized chain of a :class:`~flexdeploy.model.Model` (no time stepping here).

    ``backend``: ``"numba"`` (default) evaluates :meth:`residual_and_tangent` and the output
    quantities with the compiled, sparsity-exploiting kernels of :mod:`flexdeploy.compiled`
    (and :func:`flexdeploy.simulate.simulate` runs the steps compiled, with the numpy
    backend the same steps interpreted);
    ``"numpy"`` is the reference path written in this module, which the kernels reproduce
    to round-off (``tests/test_regression.py``). The stepper is the same for both: only
    the evaluation differs. The mass matrix at locks is the numpy code for both."""

    def __init__(self, model: Model, backend: str = "numba"):
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r}: must be one of {BACKENDS}")
        self.backend = backend
        self.model = model
        n = model.n_links
        self.n_links = n
        # (kept per process: the cases of a sweep share their links; read-only arrays)
        self.fe: list[LinkFE] = [link_fe(lk, model.beam_theory, model.mesh) for lk in model.links]
        if model.reduction == "modes" and model.beam_theory != "rigid":
            n_full = self.fe[0].n_dof
            if model.modes_per_link + 2 > min(fe.n_dof for fe in self.fe):
                raise ConfigError("model.modes_per_link", model.modes_per_link,
                                  f"must be at most {n_full - 2}: the mesh has {n_full} elastic DOFs per "
                                  "link and the basis adds two static tip shapes")
            self.fe = [link_fe(lk, model.beam_theory, model.mesh, model.modes_per_link) for lk in model.links]
        self.slices: list[slice] = []
        off = n
        for fe in self.fe:
            self.slices.append(slice(off, off + fe.n_dof))
            off += fe.n_dof
        #: the free base's coordinates ``(x, y, phi)`` (its centre of mass and attitude) after
        #: every other, or None with joint 1 fixed to the ground
        self.base = model.base
        self.base_cols = None if model.base is None else np.arange(off, off + 3)
        self.n_q = off + (0 if model.base is None else 3)
        nq = self.n_q
        self.sense = np.array([j.sense for j in model.joints], dtype=float)

        B = np.zeros((n, nq))
        for i in range(n):
            B[i, : i + 1] = self.sense[: i + 1]
            for j in range(i):
                B[i, self.slices[j]] += self.fe[j].Npsi_tip
        if self.base is not None:
            B[:, self.base_cols[2]] = 1.0  # beta_1 = phi + s_1 theta_1
        self.B = B

        # mass points, link by link
        self.point_link = np.concatenate([np.full(fe.m_p.size, i) for i, fe in enumerate(self.fe)])
        self.m_p = np.concatenate([fe.m_p for fe in self.fe])
        self._ranges = []
        start = 0
        for fe in self.fe:
            self._ranges.append(slice(start, start + fe.m_p.size))
            start += fe.m_p.size
        if self.base is not None:  # the body, the last mass point (at its centre of mass)
            self.point_link = np.append(self.point_link, -1)
            self.m_p = np.append(self.m_p, self.base.mass_kg)
        # local C_p (P_i, 2, n_dof_i) and d_p = [x, y]
        self._Cloc = []
        self._dloc = []
        for fe in self.fe:
            C = np.zeros((fe.m_p.size, 2, fe.n_dof))
            C[:, 0, :] = -fe.y_p[:, None] * fe.Npsi_p
            C[:, 1, :] = fe.Nw_p
            self._Cloc.append(C)
            self._dloc.append(np.stack([fe.x_p, fe.y_p], axis=1))
        self._Ctip = []
        for fe in self.fe:
            C = np.zeros((2, fe.n_dof))
            C[1, :] = fe.Nw_tip
            self._Ctip.append(C)

        # rotary inertias: joint i (angle beta_i), tip rotary inertia (beta_i + psi_i(l_i))
        rot_rows, rot_J = [], []
        for i, (lk, jt) in enumerate(zip(model.links, model.joints)):
            if jt.rotary_inertia_kg_m2 > 0:
                rot_rows.append(B[i].copy())
                rot_J.append(jt.rotary_inertia_kg_m2)
            if lk.tip_rotary_inertia_kg_m2 > 0:
                row = B[i].copy()
                row[self.slices[i]] += self.fe[i].Npsi_tip
                rot_rows.append(row)
                rot_J.append(lk.tip_rotary_inertia_kg_m2)
        if self.base is not None:  # the body's inertia about its centre of mass turns with phi
            row = np.zeros(nq)
            row[self.base_cols[2]] = 1.0
            rot_rows.append(row)
            rot_J.append(self.base.inertia_kg_m2)
        self.rot_rows = np.array(rot_rows).reshape(-1, nq)
        self.rot_J = np.array(rot_J)
        self.M_rot = (self.rot_rows.T * self.rot_J) @ self.rot_rows

        # internal (elastic, damping) and joint terms
        self.K = np.zeros((nq, nq))
        self.C_damp = np.zeros((nq, nq))
        a_m, b_k = model.rayleigh_mass_1_s, model.rayleigh_stiffness_s
        for fe, sl in zip(self.fe, self.slices):
            if fe.n_dof:
                self.K[sl, sl] = fe.K
                if a_m or b_k:
                    self.C_damp[sl, sl] = a_m * fe.mass_matrix() + b_k * fe.K
        self.has_damping = bool(np.any(self.C_damp))
        #: geometric stiffening (flexdeploy.chain_stiffening), with the point sums of its matrices
        self.stiffening = bool(model.geometric_stiffening) and any(fe.n_dof for fe in self.fe)
        self._point_grams = point_grams(self) if self.stiffening else [None] * n
        from .columns import flows
        from .drives import drives_of
        from .hinges import cable_loops, joint_laws, new_joint_state

        self.laws = joint_laws(model)
        self.loops = cable_loops(model)
        self.drives = drives_of(model)
        self.flows = flows(n)
        #: the joints' memory during a run (mutable; shared with the compiled layout)
        self.joint_state = new_joint_state(np.array([j.theta_init for j in model.joints]), n)
        self.gravity = np.array(model.gravity_m_s2, dtype=float)
        self.has_gravity = bool(np.any(self.gravity))
        self.total_mass = float(np.sum(self.m_p))
        #: a free base without gravity: every step ends with the total momenta the run
        #: started with (:func:`flexdeploy.compiled.momentum.hold_momentum`); ``momentum_held``:
        #: ``(P_x, P_y, H)``, H about the centre of mass, set by :meth:`reset_joint_state`
        #: (mutable; shared with the compiled layout)
        self.holds_momentum = self.base is not None and not self.has_gravity
        self.momentum_held = np.zeros(3)
        # output rows: w_i(l_i) = W_tip q, root curvature = kappa q (rigid links: 0, NaN)
        self._W_tip = np.zeros((n, nq))
        self._kappa_EI = np.zeros((n, nq))
        self._rigid = np.array([fe.n_dof == 0 for fe in self.fe])
        for i, (fe, sl) in enumerate(zip(self.fe, self.slices)):
            if fe.n_dof:
                self._W_tip[i, sl] = fe.Nw_tip
                self._kappa_EI[i, sl] = fe.EI * fe.kappa_root
        self._layout = None
        self._scratch = None  # the compiled assembly's work arrays, made at its first use
        self._arrow: dict[bytes, tuple] = {}
        self._own_columns = None  # the mass points' own columns, for arrow_order (made at its first use)
        if backend == "numba":
            from .compiled.layout import build_layout

            self._layout = build_layout(self)

    # ------------------------------------------------------------------ layout
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q0, qd0)``: joint angles and rates from the model (a driven joint's rate its
        drive's), elastic DOFs at rest."""
        from .drives import initial_rate

        q = np.zeros(self.n_q)
        v = np.zeros(self.n_q)
        for i, jt in enumerate(self.model.joints):
            q[i] = jt.theta_init
            v[i] = initial_rate(jt)
        if self.base is not None:  # joint 1 at the origin, the body's centre of mass at rest
            ix, iy, ip = self.base_cols
            q[ip] = np.radians(self.base.initial_attitude_deg)
            v[ip] = np.radians(self.base.initial_rate_deg_s)
            q[[ix, iy]] = -_rot(q[ip]) @ np.array(self.base.joint_offset_m)
        return q, v

    # -------------------------------------------------------------- kinematics
    def points(self, q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None,
               derivatives: bool = False) -> PointState:
        """Positions and Jacobians of all mass points; with ``qd, qdd`` also accelerations,
        and with ``derivatives`` their derivatives ``E = da/dqd`` and ``D = da/dq``."""
        nq, n = self.n_q, self.n_links
        P = self.m_p.size
        beta = self.B @ q
        want_a = qd is not None
        if want_a:
            if qdd is None:
                qdd = np.zeros(nq)
            bd = self.B @ qd
            bdd = self.B @ qdd
        r = np.empty((P, 2))
        J = np.empty((P, 2, nq))
        a = np.empty((P, 2)) if want_a else None
        E = np.empty((P, 2, nq)) if derivatives else None
        D = np.empty((P, 2, nq)) if derivatives else None
        tips = np.empty((n, 2))
        root_a = np.empty((n, 2))
        root_J = np.empty((n, 2, nq))
        R = np.zeros(2)
        JR = np.zeros((2, nq))
        AR = np.zeros(2)
        ER = np.zeros((2, nq)) if derivatives else None
        DR = np.zeros((2, nq)) if derivatives else None
        if self.base is not None:
            # joint 1 rides on the body: r_b + T(phi) d, moving as a point of a rigid link
            # whose frame angle is phi; the body itself is the last mass point, at r_b
            ix, iy, ip = self.base_cols
            T0 = _rot(q[ip])
            d = np.array(self.base.joint_offset_m)
            R = q[[ix, iy]] + T0 @ d
            JR[0, ix] = JR[1, iy] = 1.0
            JR[:, ip] = T0 @ _S @ d
            r[P - 1] = q[[ix, iy]]
            J[P - 1] = 0.0
            J[P - 1, 0, ix] = J[P - 1, 1, iy] = 1.0
            if want_a:
                g0 = (_S @ d) * qdd[ip] - d * qd[ip] ** 2
                AR = qdd[[ix, iy]] + T0 @ g0
                a[P - 1] = qdd[[ix, iy]]
            if derivatives:
                ER[:, ip] = -2.0 * qd[ip] * (T0 @ d)
                DR[:, ip] = T0 @ _S @ g0
                E[P - 1] = 0.0
                D[P - 1] = 0.0
        for i in range(n):
            T = _rot(beta[i])
            Bi = self.B[i]
            sl = self.slices[i]
            rg = self._ranges[i]
            e = q[sl]
            root_a[i] = AR
            root_J[i] = JR
            Cl = self._Cloc[i]
            Ct = self._Ctip[i]
            c_p = self._dloc[i] + Cl @ e
            c_t = np.array([self.fe[i].length, 0.0]) + Ct @ e
            for c, C, dst in ((c_p, Cl, rg), (c_t[None, :], Ct[None], None)):
                TSc = (c @ _S.T) @ T.T
                rr = R + c @ T.T
                JJ = JR[None] + TSc[:, :, None] * Bi[None, None, :]
                JJ[:, :, sl] += np.einsum("ab,pbk->pak", T, C)
                if want_a:
                    cd = C @ qd[sl]
                    cdd = C @ qdd[sl]
                    g = (c @ _S.T) * bdd[i] - c * bd[i] ** 2 + 2.0 * (cd @ _S.T) * bd[i] + cdd
                    aa = AR + g @ T.T
                if derivatives:
                    w1 = (-2.0 * bd[i] * c + 2.0 * (cd @ _S.T)) @ T.T
                    EE = ER[None] + w1[:, :, None] * Bi[None, None, :]
                    EE[:, :, sl] += 2.0 * bd[i] * np.einsum("ab,pbk->pak", T @ _S, C)
                    TSg = (g @ _S.T) @ T.T
                    DD = DR[None] + TSg[:, :, None] * Bi[None, None, :]
                    DD[:, :, sl] += np.einsum("ab,pbk->pak", T @ (bdd[i] * _S - bd[i] ** 2 * np.eye(2)), C)
                if dst is not None:
                    r[dst], J[dst] = rr, JJ
                    if want_a:
                        a[dst] = aa
                    if derivatives:
                        E[dst], D[dst] = EE, DD
                else:  # tip of link i: root of link i + 1
                    R, JR = rr[0], JJ[0]
                    tips[i] = R
                    if want_a:
                        AR = aa[0]
                    if derivatives:
                        ER, DR = EE[0], DD[0]
        return PointState(r, J, a, E, D, tips, root_a if want_a else None, root_J)

    def _geometric(self, q: np.ndarray, at: np.ndarray) -> np.ndarray:
        """``d(sum_p m_p J_p^T at_p)/dq`` at fixed point accelerations ``at`` (symmetric)."""
        nq = self.n_q
        beta = self.B @ q
        G = np.zeros((nq, nq))
        F_out = np.zeros(2)  # sum of m a over all links beyond the current one
        for i in reversed(range(self.n_links)):
            T = _rot(beta[i])
            Bi = self.B[i]
            sl = self.slices[i]
            rg = self._ranges[i]
            m = self.m_p[rg]
            e = q[sl]
            # ancestors' view: link i's tip carries everything beyond it
            if i < self.n_links - 1 and np.any(F_out):
                U = T.T @ F_out
                c_t = np.array([self.fe[i].length, 0.0]) + self._Ctip[i] @ e
                v1 = np.zeros(nq)
                v1[sl] = (U @ _S) @ self._Ctip[i]
                s2 = c_t @ U
                G += np.outer(Bi, v1) + np.outer(v1, Bi) - s2 * np.outer(Bi, Bi)
            # own points
            u = at[rg] @ T  # T^T a for each point
            c_p = self._dloc[i] + self._Cloc[i] @ e
            v1 = np.zeros(nq)
            v1[sl] = np.einsum("p,pa,pak->k", m, u @ _S, self._Cloc[i])
            s2 = np.einsum("p,pa,pa->", m, c_p, u)
            G += np.outer(Bi, v1) + np.outer(v1, Bi) - s2 * np.outer(Bi, Bi)
            F_out = F_out + m @ at[rg]
        if self.base is not None:  # the body's arm d from its centre of mass to joint 1 carries them all
            ip = self.base_cols[2]
            G[ip, ip] -= (_rot(q[ip]) @ np.array(self.base.joint_offset_m)) @ F_out
        return G

    # ----------------------------------------------------------------- inertia
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [SI, mixed kg m^2 / kg m / kg by coordinate], symmetric positive definite."""
        ps = self.points(q)
        Jm = ps.J * self.m_p[:, None, None]
        return np.einsum("pak,pal->kl", Jm, ps.J) + self.M_rot

    def inertia_force(self, q, qd, qdd) -> np.ndarray:
        """Generalized inertia force ``Q = M(q) qdd + (velocity terms) - (gravity)``, with
        geometric stiffening the axial inertia forces' through the foreshortening too."""
        ps = self.points(q, qd, qdd)
        at = ps.a - self.gravity
        Q = np.einsum("p,pak,pa->k", self.m_p, ps.J, at) + self.M_rot @ qdd
        if self.stiffening:
            Q += stiffening_terms(self, q, qd, ps, at).force
        return Q

    def slope_grams(self):
        """The links' matrices of geometric stiffness over all coordinates
        (:func:`flexdeploy.chain_stiffening.chain_grams`)."""
        return chain_grams(self)

    def inertia_tangents(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(Q, M, C_t, K_t)``: the inertia force and its exact derivatives by qdd, qd, q."""
        ps = self.points(q, qd, qdd, derivatives=True)
        at = ps.a - self.gravity
        Jm = ps.J * self.m_p[:, None, None]
        Q = np.einsum("pak,pa->k", Jm, at) + self.M_rot @ qdd
        M = np.einsum("pak,pal->kl", Jm, ps.J) + self.M_rot
        Ct = np.einsum("pak,pal->kl", Jm, ps.E)
        Kt = np.einsum("pak,pal->kl", Jm, ps.D) + self._geometric(q, at)
        if self.stiffening:  # (K_G's coefficients' dependence on q and qd left out)
            st = stiffening_terms(self, q, qd, ps, at, 1.0)
            Q += st.force
            M += st.u @ st.v.T
            Kt += st.matrix
        return Q, M, Ct, Kt

    # ------------------------------------------------------- internal/external
    def reset_joint_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """The joints' memory at the start of a run from ``(q, qd)`` (in place: the compiled
        layout holds the same arrays): no latch engaged, ``q``'s angles as the first step's
        start, and each friction joint's bristle loaded as the stowed hinge leaves it
        (:func:`flexdeploy.hinges.initial_friction`); on a free base without gravity the
        momenta the run holds (:attr:`momentum_held`)."""
        from .hinges import initial_friction

        n = self.n_links
        js = self.joint_state
        js.theta_start[:] = q[:n]
        js.friction[:] = initial_friction(self.laws, q[:n], qd[:n])
        js.engaged[:] = False
        js.contact[:] = 0
        js.driven[:] = [j.prescribed for j in self.model.joints]
        if self.holds_momentum:
            self.momentum_held[:] = self.centre_momenta(None, q, qd)

    def joint_torques(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Q, dQ/dtheta, dQ/domega)`` of every joint's laws at ``(q, qd)``
        (:func:`flexdeploy.hinges.joint_torque`, run by the interpreter) [N m]."""
        f = _hinge("joint_torque")
        out = np.array([f(self.laws, self.joint_state, j, q[j], qd[j]) for j in range(self.n_links)])
        return out[:, 0], out[:, 1], out[:, 2]

    def joint_potentials(self, q) -> tuple[float, float]:
        """``(spring energy, latch energy)`` of all joints at ``q`` [J]."""
        f = _hinge("joint_potential")
        e = np.array([f(self.laws, self.joint_state, j, q[j]) for j in range(self.n_links)]).reshape(-1, 2)
        return float(np.sum(e[:, 0])), float(np.sum(e[:, 1]))

    def loop_torques(self, q, qd) -> np.ndarray:
        """Each cable loop's torque ``k e + c e'`` at ``(q, qd)`` [N m]
        (:func:`flexdeploy.hinges.loop_torque`)."""
        f = _hinge("loop_torque")
        return np.array([f(self.loops, m, q, qd)[0] for m in range(self.loops.ratio.size)])

    def loop_potential(self, q) -> float:
        """The cable loops' strain energy at ``q`` [J]."""
        return float(_hinge("loop_potential")(self.loops, q))

    def latch_torques(self, q, qd, joints) -> np.ndarray:
        """The latch torque of each joint in ``joints`` (0-based) at ``(q, qd)`` [N m]."""
        f = _hinge("latch_torque")
        return np.array([f(self.laws, self.joint_state, j, q[j], qd[j])[0] for j in joints])

    def energy_flows(self, q0, qd0, q1, qd1, flows: np.ndarray) -> None:
        """Add to ``flows`` (:func:`flexdeploy.columns.flows`) the work of the joint torques
        and the energy dissipated by damping over a step from ``(q0, qd0)`` to ``(q1, qd1)``
        [J], by the trapezoidal rule on the coordinate increments (exact for the
        average-acceleration scheme on linear forces): the same sums as the compiled
        :func:`flexdeploy.compiled.evaluation.energy_flows`."""
        fl = self.flows
        f = _hinge("joint_flows")
        for j in range(self.n_links):
            work, hinge, latch = f(self.laws, self.joint_state, j, q0[j], qd0[j], q1[j], qd1[j])
            flows[fl.work_torque] += work
            flows[fl.hinge_damped] += hinge
            flows[fl.latch + j] += latch
        flows[fl.loop_damped] += _hinge("loop_dissipation")(self.loops, q0, qd0, q1, qd1)
        if self.has_damping:
            fd = 0.5 * (self.C_damp @ qd0 + self.C_damp @ qd1)
            flows[fl.damped] += float(fd @ (q1 - q0))

    def prescribe(self, t: float, q, qd, qdd, aux) -> None:
        """The driven joints' coordinates at their drives' motion at ``t``
        (:func:`flexdeploy.drives.prescribe_joints`)."""
        _hinge("prescribe_joints", "drives")(self.drives, self.joint_state.driven, t, q, qd, qdd, aux)

    def step_loads(self, q_old, q, qd, qdd, flows: np.ndarray, accumulate: bool) -> None:
        """Each driven joint's drive torque at ``(q, qd, qdd)`` (the residual of its equation)
        and each link's coefficients of geometric stiffness into ``flows``, and with
        ``accumulate`` the drives' and the stiffening's work since ``q_old`` (trapezoidal):
        :func:`flexdeploy.compiled.evaluation.step_loads`."""
        driven = self.joint_state.driven
        if np.any(driven):
            _hinge("record_drive_torques", "drives")(self.flows, driven, self.residual(q, qd, qdd), q_old, q, flows,
                                                     accumulate)
        if self.stiffening:
            ps = self.points(q, qd, qdd)
            kg = stiffening_terms(self, q, qd, ps, ps.a - self.gravity).kg
            _hinge("record_stiffening_work", "elements.stiffening")(
                self.flows, kg, stiffening_forms(self, q_old), stiffening_forms(self, q), flows, accumulate)

    def step_accepted(self, q: np.ndarray) -> None:
        """After an accepted step ending at ``q``: the joints' memory advanced
        (:func:`flexdeploy.hinges.advance_joint_state`)."""
        _hinge("advance_joint_state")(self.laws, self.joint_state, q)

    def internal_force(self, q, qd) -> np.ndarray:
        """``f_int - f_ext`` (everything but inertia and gravity) [N, N m]: the elastic and
        damping forces, the joints' laws and the cable loops (``-Q``)."""
        f = self.K @ q + self.C_damp @ qd
        f[: self.n_links] -= self.joint_torques(q, qd)[0]
        lp = self.loops
        T = self.loop_torques(q, qd)
        np.add.at(f, lp.joint_j, T)
        np.add.at(f, lp.joint_i, -lp.ratio * T)
        return f

    def internal_tangents(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """``(d f/dq, d f/dqd)`` of :meth:`internal_force`: a cable loop adds ``k g g^T`` and
        ``c g g^T``, ``g = d e/d q`` (``1`` at joint ``j``, ``-ratio`` at joint ``i``)."""
        n = self.n_links
        _, dq, dw = self.joint_torques(q, qd)
        Kq = self.K.copy()
        Kq[np.arange(n), np.arange(n)] -= dq
        Cq = self.C_damp.copy()
        Cq[np.arange(n), np.arange(n)] -= dw
        lp = self.loops
        for i, j, r, k, c in zip(lp.joint_i, lp.joint_j, lp.ratio, lp.stiffness, lp.damping):
            g = np.zeros(len(q))
            g[j], g[i] = 1.0, -r
            Kq += k * np.outer(g, g)
            Cq += c * np.outer(g, g)
        return Kq, Cq

    def residual(self, q, qd, qdd) -> np.ndarray:
        """Equations of motion ``R(q, qd, qdd) = 0``."""
        return self.inertia_force(q, qd, qdd) + self.internal_force(q, qd)

    def residual_and_tangent(self, q, qd, qdd, c_q: float, c_qd: float, c_qdd: float, want_mass: bool = True):
        """``(R, A, M)``: the residual, the Newton matrix
        ``A = c_q dR/dq + c_qd dR/dqd + c_qdd dR/dqdd`` and the mass matrix (None without
        ``want_mass`` on the numba backend, which then assembles once instead of twice).

        One matrix product assembles ``A``: ``sum_p m_p J_p^T (c_q D_p + c_qd E_p + c_qdd J_p)``
        (numpy backend; the numba backend computes the same sums point by point over the
        nonzero entries of ``J_p``)."""
        if self.backend == "numba":
            from .compiled.assembly import assemble
            from .compiled.layout import new_scratch

            R, A = np.empty(self.n_q), np.zeros((self.n_q, self.n_q))
            M = np.zeros((self.n_q, self.n_q)) if want_mass else np.empty((0, 0))
            if self._scratch is None:
                self._scratch = new_scratch(self._layout)
            q, qd, qdd = (np.ascontiguousarray(v, dtype=float) for v in (q, qd, qdd))
            sc = self._scratch
            if want_mass:
                assemble(self._layout, sc, q, qd, qdd, 0.0, 0.0, 1.0, R, M, True, False, False, None)
                if self.stiffening:  # the coupling the compiled solve adds by Woodbury's identity
                    M += sc.sU @ sc.sV.T
            assemble(self._layout, sc, q, qd, qdd, float(c_q), float(c_qd), float(c_qdd), R, A, True, False, False,
                     None)
            if self.stiffening:
                A += sc.sU @ sc.sV.T
            return R, A, (M if want_mass else None)
        return self._residual_and_tangent_numpy(q, qd, qdd, c_q, c_qd, c_qdd)

    def arrow_order(self, free: np.ndarray) -> tuple:
        """The arrowhead order of the free coordinates ``free`` and its block structure
        (:func:`flexdeploy.compiled.ordering.arrow_order`), cached per set of free coordinates."""
        free = np.asarray(free, dtype=np.int64)
        key = free.tobytes()
        arrow = self._arrow.get(key)
        if arrow is None:
            from .compiled.layout import own_columns
            from .compiled.ordering import arrow_order

            if self._own_columns is None:
                self._own_columns = own_columns(self)
            arrow = arrow_order(self, self._layout, free, self._own_columns)
            self._arrow[key] = arrow
        return arrow

    def _residual_and_tangent_numpy(self, q, qd, qdd, c_q: float, c_qd: float, c_qdd: float):
        ps = self.points(q, qd, qdd, derivatives=True)
        at = ps.a - self.gravity
        nq = self.n_q
        Jf = ps.J.reshape(-1, nq)
        Jm = (ps.J * self.m_p[:, None, None]).reshape(-1, nq)
        R = Jm.T @ at.reshape(-1) + self.M_rot @ qdd + self.internal_force(q, qd)
        M = Jm.T @ Jf + self.M_rot
        X = (c_q * ps.D + c_qd * ps.E).reshape(-1, nq)
        Kq, Cq = self.internal_tangents(q, qd)
        A = Jm.T @ X + c_qdd * M + c_q * (self._geometric(q, at) + Kq) + c_qd * Cq
        if self.stiffening:
            st = stiffening_terms(self, q, qd, ps, at, 1.0)
            R += st.force
            M += st.u @ st.v.T
            A += c_q * st.matrix + c_qdd * (st.u @ st.v.T)
        return R, A, M
