"""Element formulation of one link in its floating frame.

A link of length ``l`` is clamped to its frame at ``x = 0`` (``w(0) = psi(0) = 0``)::

    y ^
      |      w(x)  .-~~~-.            tip mass m_tip
      |_____.-~~~~~       ~~-.______[#]
      o--------------------------------> x
      0                                l

The material point at (x, y) sits at local coordinates ``c = [x - y psi(x), y + w(x)]``.
Each discretization below gives everything the chain needs, as constant matrices:

* *mass points*: ``x_p, y_p, m_p`` and rows ``Nw_p, Npsi_p`` with ``w(x_p) = Nw_p e``,
  ``psi(x_p) = Npsi_p e``. Two points per Gauss station at ``y = +-sqrt(I/A)``, each
  with half the station's mass, integrate the kinetic energy over the cross-section
  exactly (it is quadratic in y), so the section rotary inertia rho*I is included
  without a separate term. The Gauss rule along x is exact for the kinetic energy.
* ``K``: the elastic stiffness (Timoshenko ``EI psi'^2 + kGA (w' - psi)^2``, or
  Euler-Bernoulli ``EI w''^2`` with ``psi = w'``);
* tip rows ``Nw_tip, Npsi_tip`` and the root-curvature row (root moment = ``EI * kappa(0)``);
* the bending moment along the link, ``M(x) = EI psi'(x)`` (Euler-Bernoulli ``EI w''(x)``),
  at stations ``moment_x``: five per element (its ends, quarters and middle), each
  element's own, so that a node between two elements has the value of each (the finite
  element moment is discontinuous there): ``M = moment_rows e``. The first station is the
  root, the last the tip.

Timoshenko elements: Lagrange of order 1-3 for both w and psi on equally spaced nodes.
Shear locking is removed by *selective reduced integration*: the shear energy is
integrated with ``order`` Gauss points (exact would need ``order + 1``); for the static
tip-loaded cantilever this keeps the cubic element exact, because the exact shear strain
is constant. ``shear_integration = "full"`` uses ``order + 1`` points and locks.

DOF order within a link: node by node from the root (node 0 is clamped and has none):
``[w_1, psi_1, w_2, psi_2, ...]`` (Euler-Bernoulli: ``[w_1, w'_1, ...]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Link, Mesh
from .shape import gauss, hermite, lagrange
from .stiffening import SlopeGrams, slope_grams


@dataclass(frozen=True)
class LinkFE:
    """Constant matrices of one discretized link (see module docstring). SI units."""

    length: float
    n_dof: int
    x_p: np.ndarray
    y_p: np.ndarray
    m_p: np.ndarray
    Nw_p: np.ndarray
    Npsi_p: np.ndarray
    Nw_tip: np.ndarray
    Npsi_tip: np.ndarray
    K: np.ndarray
    kappa_root: np.ndarray
    EI: float
    moment_x: np.ndarray  # (s,) stations of the bending moment [m]
    moment_rows: np.ndarray  # (s, n_dof): M(moment_x) = moment_rows e [N m]
    node_x: np.ndarray
    theory: str
    n_elements: int
    order: int
    grams: SlopeGrams | None = None  # the geometric stiffness's matrices (elements.stiffening)
    basis: np.ndarray | None = None  # reduced models: full DOFs = basis @ modal coordinates
    full: LinkFE | None = None  # reduced models: the discretization the basis lives on

    def mass_matrix(self) -> np.ndarray:
        """Flexible block ``M_ee = sum_p m_p (Nw^T Nw + y^2 Npsi^T Npsi)`` (constant)."""
        Mw = (self.Nw_p * self.m_p[:, None]).T @ self.Nw_p
        Mpsi = (self.Npsi_p * (self.m_p * self.y_p**2)[:, None]).T @ self.Npsi_p
        return Mw + Mpsi

    def fields_at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``(Nw(x), Npsi(x))`` for arbitrary stations ``0 <= x <= l`` (for drawing)."""
        if self.full is not None:
            Nw_f, Npsi_f = self.full.fields_at(x)
            return Nw_f @ self.basis, Npsi_f @ self.basis
        x = np.atleast_1d(np.asarray(x, dtype=float))
        Nw = np.zeros((x.size, self.n_dof))
        Npsi = np.zeros((x.size, self.n_dof))
        if self.n_dof == 0:
            return Nw, Npsi
        h = self.length / self.n_elements
        el = np.clip((x / h).astype(int), 0, self.n_elements - 1)
        xi = 2.0 * (x - el * h) / h - 1.0
        for k in range(x.size):
            dofs = _element_dofs(self.theory, int(el[k]), self.order)
            if self.theory == "euler-bernoulli":
                N, dN, _ = hermite(xi[k : k + 1], h)
                _scatter_row(Nw, k, dofs, N[0])
                _scatter_row(Npsi, k, dofs, dN[0])
            else:
                N, _ = lagrange(self.order, xi[k : k + 1])
                _scatter_row(Nw, k, dofs[0::2], N[0])
                _scatter_row(Npsi, k, dofs[1::2], N[0])
        return Nw, Npsi


def _scatter_row(A: np.ndarray, row: int, dofs: np.ndarray, vals: np.ndarray) -> None:
    keep = dofs >= 0
    A[row, dofs[keep]] += vals[keep]


def _element_dofs(theory: str, e: int, order: int) -> np.ndarray:
    """Link DOF indices of element ``e``: interleaved (w, psi) per element node; -1 = clamped."""
    if theory == "euler-bernoulli":
        nodes = [e, e + 1]
    else:
        nodes = list(range(e * order, e * order + order + 1))
    out = []
    for nd in nodes:
        out += [-1, -1] if nd == 0 else [2 * (nd - 1), 2 * (nd - 1) + 1]
    return np.array(out, dtype=int)


def _section_points(xg: np.ndarray, wg: np.ndarray, link: Link) -> tuple[np.ndarray, ...]:
    """Two points through the thickness per station: exact for the quadratic-in-y energy."""
    rg = np.sqrt(link.inertia / link.area)
    x_p = np.repeat(xg, 2)
    y_p = np.tile([rg, -rg], xg.size)
    m_p = np.repeat(0.5 * link.rhoA * wg, 2)
    return x_p, y_p, m_p


def discretize(link: Link, theory: str, mesh: Mesh) -> LinkFE:
    """Build the constant matrices of ``link`` for ``theory`` on ``mesh``."""
    L = link.length_m
    if theory == "rigid":
        xi, wi = gauss(2)
        xg = 0.5 * L * (xi + 1.0)
        wg = 0.5 * L * wi
        x_p, y_p, m_p = _section_points(xg, wg, link)
        x_p, y_p, m_p = _with_tip(x_p, y_p, m_p, link)
        z = np.zeros((x_p.size, 0))
        return LinkFE(L, 0, x_p, y_p, m_p, z, z.copy(), np.zeros(0), np.zeros(0),
                      np.zeros((0, 0)), np.zeros(0), link.EI, np.array([0.0, L]), np.zeros((2, 0)),
                      np.array([0.0, L]), theory, 1, 1, grams=SlopeGrams(*(np.zeros((0, 0)),) * 3))

    n_el = mesh.elements_per_link
    h = L / n_el
    if theory == "euler-bernoulli":
        order = 3
        n_dof = 2 * n_el
        n_mass = 4
    else:
        order = mesh.element_order
        n_dof = 2 * n_el * order
        n_mass = order + 1
    xi_m, w_m = gauss(n_mass)
    xs, ws, Nws, Npsis = [], [], [], []
    K = np.zeros((n_dof, n_dof))
    for e in range(n_el):
        dofs = _element_dofs(theory, e, order)
        x0 = e * h
        nd = dofs.size
        # mass stations
        Nw_e = np.zeros((n_mass, n_dof))
        Npsi_e = np.zeros((n_mass, n_dof))
        if theory == "euler-bernoulli":
            N, dN, _ = hermite(xi_m, h)
            for k in range(nd):
                if dofs[k] >= 0:
                    Nw_e[:, dofs[k]] += N[:, k]
                    Npsi_e[:, dofs[k]] += dN[:, k]
        else:
            N, _ = lagrange(order, xi_m)
            for j in range(order + 1):
                if dofs[2 * j] >= 0:
                    Nw_e[:, dofs[2 * j]] += N[:, j]
                    Npsi_e[:, dofs[2 * j + 1]] += N[:, j]
        xs.append(x0 + 0.5 * h * (xi_m + 1.0))
        ws.append(0.5 * h * w_m)
        Nws.append(Nw_e)
        Npsis.append(Npsi_e)
        # stiffness
        Ke = np.zeros((nd, nd))
        if theory == "euler-bernoulli":
            xi_k, w_k = gauss(2)
            _, _, d2N = hermite(xi_k, h)
            Ke += link.EI * (d2N.T * (0.5 * h * w_k)) @ d2N
        else:
            nb = order
            ns = order if mesh.shear_integration == "reduced" else order + 1
            xi_b, w_b = gauss(nb)
            _, dNb = lagrange(order, xi_b)
            dNb = dNb * (2.0 / h)
            Bb = np.zeros((nb, nd))
            Bb[:, 1::2] = dNb  # psi'
            Ke += link.EI * (Bb.T * (0.5 * h * w_b)) @ Bb
            xi_s, w_s = gauss(ns)
            Ns, dNs = lagrange(order, xi_s)
            Bs = np.zeros((ns, nd))
            Bs[:, 0::2] = dNs * (2.0 / h)  # w'
            Bs[:, 1::2] = -Ns  # -psi
            Ke += link.kGA * (Bs.T * (0.5 * h * w_s)) @ Bs
        keep = dofs >= 0
        K[np.ix_(dofs[keep], dofs[keep])] += Ke[np.ix_(keep, keep)]

    xg = np.concatenate(xs)
    wg = np.concatenate(ws)
    Nw_g = np.vstack(Nws)
    Npsi_g = np.vstack(Npsis)
    x_p, y_p, m_p = _section_points(xg, wg, link)
    Nw_p = np.repeat(Nw_g, 2, axis=0)
    Npsi_p = np.repeat(Npsi_g, 2, axis=0)
    Nw_tip = np.zeros(n_dof)
    Npsi_tip = np.zeros(n_dof)
    Nw_tip[n_dof - 2] = 1.0
    Npsi_tip[n_dof - 1] = 1.0
    # tip mass as a point on the centreline at x = l
    x_p, y_p, m_p = _with_tip(x_p, y_p, m_p, link)
    Nw_p = np.vstack([Nw_p, Nw_tip[None, :]])
    Npsi_p = np.vstack([Npsi_p, Npsi_tip[None, :]])

    kappa = np.zeros(n_dof)
    dofs0 = _element_dofs(theory, 0, order)
    if theory == "euler-bernoulli":
        _, _, d2N = hermite(np.array([-1.0]), h)
        _scatter_row(kappa[None, :], 0, dofs0, d2N[0])
    else:
        _, dN = lagrange(order, np.array([-1.0]))
        _scatter_row(kappa[None, :], 0, dofs0[1::2], dN[0] * (2.0 / h))
    node_x = np.linspace(0.0, L, (n_el + 1) if theory == "euler-bernoulli" else n_el * order + 1)
    moment_x, moment_rows = _moment_stations(theory, n_el, order, h, n_dof, link.EI)
    grams = slope_grams(theory, order, n_el, L, n_dof, link.rhoA, link.tip_mass_kg)
    return LinkFE(L, n_dof, x_p, y_p, m_p, Nw_p, Npsi_p, Nw_tip, Npsi_tip, K, kappa,
                  link.EI, moment_x, moment_rows, node_x, theory, n_el, order, grams=grams)


MOMENT_STATIONS = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])  # per element, on [-1, 1]


def _moment_stations(theory: str, n_el: int, order: int, h: float, n_dof: int, EI: float):
    """``(x, rows)``: the stations of the bending moment and its rows (module docstring)."""
    xs, rows = [], []
    for e in range(n_el):
        dofs = _element_dofs(theory, e, order)
        R = np.zeros((MOMENT_STATIONS.size, n_dof))
        if theory == "euler-bernoulli":
            _, _, d2N = hermite(MOMENT_STATIONS, h)
            for k in range(MOMENT_STATIONS.size):
                _scatter_row(R, k, dofs, EI * d2N[k])
        else:
            _, dN = lagrange(order, MOMENT_STATIONS)
            for k in range(MOMENT_STATIONS.size):
                _scatter_row(R, k, dofs[1::2], EI * dN[k] * (2.0 / h))
        xs.append(e * h + 0.5 * h * (MOMENT_STATIONS + 1.0))
        rows.append(R)
    return np.concatenate(xs), np.vstack(rows)


def _with_tip(x_p, y_p, m_p, link: Link):
    if link.tip_mass_kg > 0.0:
        return (np.append(x_p, link.length_m), np.append(y_p, 0.0), np.append(m_p, link.tip_mass_kg))
    # keep a massless tip point so that the point layout does not depend on the data
    return (np.append(x_p, link.length_m), np.append(y_p, 0.0), np.append(m_p, 0.0))
