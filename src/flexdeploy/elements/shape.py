"""One-dimensional shape functions and Gauss rules on the reference element [-1, 1]."""

from __future__ import annotations

import functools

import numpy as np


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


@functools.lru_cache(maxsize=64)
def gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points and weights on [-1, 1] (exact for degree 2n - 1); cached (every
    element of every link asks for the same few rules), so read-only."""
    return _read_only(*np.polynomial.legendre.leggauss(n))


def lagrange(order: int, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lagrange shape functions of ``order`` on equally spaced nodes of [-1, 1].

    Returns ``N[k, j]`` and ``dN/dxi[k, j]`` for evaluation points ``xi[k]`` and nodes ``j``
    (cached on ``(order, xi)``, read-only).
    """
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    return _lagrange(int(order), tuple(xi.tolist()))


@functools.lru_cache(maxsize=256)
def _lagrange(order: int, xi_t: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    xi = np.array(xi_t, dtype=float)
    nodes = np.linspace(-1.0, 1.0, order + 1)
    n = order + 1
    N = np.ones((xi.size, n))
    dN = np.zeros((xi.size, n))
    for j in range(n):
        others = [m for m in range(n) if m != j]
        denom = np.prod([nodes[j] - nodes[m] for m in others])
        for m in others:
            N[:, j] *= xi - nodes[m]
        for m in others:
            term = np.ones_like(xi)
            for r in others:
                if r != m:
                    term = term * (xi - nodes[r])
            dN[:, j] += term
        N[:, j] /= denom
        dN[:, j] /= denom
    return _read_only(N, dN)


def hermite(xi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite functions on an element of length ``h`` for DOFs (w1, w1', w2, w2').

    Returns ``N``, ``dN/dx`` and ``d2N/dx2`` (physical derivatives) at ``xi``.
    """
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    s = 0.5 * (xi + 1.0)  # in [0, 1]
    N = np.stack([1 - 3 * s**2 + 2 * s**3, h * (s - 2 * s**2 + s**3),
                  3 * s**2 - 2 * s**3, h * (-s**2 + s**3)], axis=1)
    dN = np.stack([-6 * s + 6 * s**2, h * (1 - 4 * s + 3 * s**2),
                   6 * s - 6 * s**2, h * (-2 * s + 3 * s**2)], axis=1) / h
    d2N = np.stack([-6 + 12 * s, h * (-4 + 6 * s), 6 - 12 * s, h * (-2 + 6 * s)], axis=1) / h**2
    return N, dN, d2N
