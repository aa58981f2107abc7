"""The foreshortening of a link's centreline and the constant matrices of its geometric
stiffness (docs/theory.md §Geometric stiffening).

A bent link whose centreline does not stretch has its points drawn towards the root::

    u_x(x) = -1/2 integral_0^x w'(s)^2 ds = -1/2 e^T G(x) e,    G(x) = integral_0^x w'^T w' ds

    y ^        w(x)        .-~~~~-.
      |___________.-~~~~~~~         ~-o   <- the tip, drawn in by -u_x(l)
      o----------------------------------|---> x
      0                                  l

(``w' = dw/dx`` of the centreline: the Hermite derivative for Euler-Bernoulli, the slope of
the w interpolation for Timoshenko, not the section rotation psi.) The axial inertia forces
working through ``u_x`` give the geometric stiffness ``K_G e`` of the link; for a link whose
rigid-body acceleration along its axis is ``U_x - omega^2 x`` and whose tip carries the axial
force ``N_out`` of everything beyond it::

    K_G = -U_x G_mass + omega^2 G_moment - N_out G_1
    G_1 = G(l),   G_mass = integral_0^l M(x) w'^T w' dx,   G_moment = integral_0^l S(x) w'^T w' dx

with ``M(x)``, ``S(x)`` the mass and first moment of mass about the root outboard of ``x``
(tip mass included). :func:`slope_grams` gives the three matrices from ``M(x)``, ``S(x)`` of the
link's data; :func:`foreshortening` gives ``G(x)`` itself, from which the point sums
``sum m_p G(x_p)``, ``sum m_p x_p G(x_p)`` make the same two matrices a second way (the numpy
backend's, tests/test_stiffening.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .shape import gauss, hermite, lagrange


class SlopeGrams(NamedTuple):
    """The constant matrices of a link's geometric stiffness (module docstring), each
    ``(n_dof, n_dof)``: ``one`` = ``G(l)`` [1/m], ``mass`` = ``integral M(x) w'^T w'`` [kg/m],
    ``moment`` = ``integral S(x) w'^T w'`` [kg]."""

    one: np.ndarray
    mass: np.ndarray
    moment: np.ndarray


def _element_slope(theory: str, order: int, h: float, xi: np.ndarray, dofs: np.ndarray, n_dof: int) -> np.ndarray:
    """Rows ``w'(x)`` at the reference points ``xi`` of an element with link DOFs ``dofs``."""
    rows = np.zeros((xi.size, n_dof))
    if theory == "euler-bernoulli":
        _, dN, _ = hermite(xi, h)
        cols = dofs
    else:
        _, dN = lagrange(order, xi)
        dN = dN * (2.0 / h)
        cols = dofs[0::2]
    for k in range(cols.size):
        if cols[k] >= 0:
            rows[:, cols[k]] += dN[:, k]
    return rows


def _gauss_points(order: int) -> int:
    """Gauss points per element for ``S(x) w'^2`` exactly: degree ``2 (order - 1) + 2``."""
    return order + 2


def slope_grams(theory: str, order: int, n_elements: int, length: float, n_dof: int, rhoA: float,
                tip_mass: float) -> SlopeGrams:
    """The :class:`SlopeGrams` of a uniform link (``rhoA`` [kg/m], ``tip_mass`` [kg] at its tip)."""
    from .beam import _element_dofs

    h = length / n_elements
    xi, wi = gauss(_gauss_points(order))
    G1 = np.zeros((n_dof, n_dof))
    GM = np.zeros((n_dof, n_dof))
    GS = np.zeros((n_dof, n_dof))
    for e in range(n_elements):
        rows = _element_slope(theory, order, h, xi, _element_dofs(theory, e, order), n_dof)
        x = e * h + 0.5 * h * (xi + 1.0)
        w = 0.5 * h * wi
        mass_out = rhoA * (length - x) + tip_mass
        moment_out = 0.5 * rhoA * (length**2 - x**2) + tip_mass * length
        G1 += (rows.T * w) @ rows
        GM += (rows.T * (w * mass_out)) @ rows
        GS += (rows.T * (w * moment_out)) @ rows
    return SlopeGrams(one=G1, mass=GM, moment=GS)


def foreshortening(theory: str, order: int, n_elements: int, length: float, n_dof: int,
                   x: np.ndarray) -> np.ndarray:
    """``G(x_k) = integral_0^x_k w'^T w' ds`` for each station ``x_k`` (``(k, n_dof, n_dof)``):
    ``u_x(x_k) = -1/2 e^T G(x_k) e``."""
    from .beam import _element_dofs

    h = length / n_elements
    xi, wi = gauss(_gauss_points(order))
    whole = np.zeros((n_elements + 1, n_dof, n_dof))  # G at the element ends
    for e in range(n_elements):
        rows = _element_slope(theory, order, h, xi, _element_dofs(theory, e, order), n_dof)
        whole[e + 1] = whole[e] + (rows.T * (0.5 * h * wi)) @ rows
    x = np.atleast_1d(np.asarray(x, dtype=float))
    out = np.empty((x.size, n_dof, n_dof))
    for k in range(x.size):
        e = min(int(x[k] / h), n_elements - 1)
        part = x[k] - e * h  # the part of element e up to x_k, by Gauss points on it
        out[k] = whole[e]
        if part > 0.0:
            xi_k = 2.0 * (e * h + 0.5 * part * (xi + 1.0) - e * h) / h - 1.0
            rows = _element_slope(theory, order, h, xi_k, _element_dofs(theory, e, order), n_dof)
            out[k] += (rows.T * (0.5 * part * wi)) @ rows
    return out


@njit(cache=True, inline="always")
def record_stiffening_work(fl, kg, phi_old, phi_new, flows, accumulate):
    """Each link's coefficients ``kg[i] = (-U_x, omega^2, -N_out)`` of its geometric
    stiffness at the step's end into ``flows`` (the entries of
    :class:`flexdeploy.columns.Flows` ``fl``), and with ``accumulate`` the work of the
    stiffening forces over the step, ``-integral (K_G e) . de`` with
    ``K_G e . de = sum_c kg_c d(1/2 e^T G_c e)``: the trapezoidal rule on the coefficients
    between the quadratic forms ``phi_old``, ``phi_new`` (``(n, 3)``: ``1/2 e^T G_c e`` of
    ``G_mass``, ``G_moment``, ``G_1``) at the step's ends."""
    for i in range(kg.shape[0]):
        for c in range(3):
            at = fl.stiffening + 3 * i + c
            if accumulate:
                flows[fl.work_stiffening] -= 0.5 * (flows[at] + kg[i, c]) * (phi_new[i, c] - phi_old[i, c])
            flows[at] = kg[i, c]
