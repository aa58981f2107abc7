"""Newton-Raphson that reports a status instead of printing or raising."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NewtonStatus:
    converged: bool
    iterations: int
    residual_norm: float
    increment_norm: float
    reason: str  # "converged", "max_iter", "diverged", "nonfinite", "singular"


def newton(fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], x0: np.ndarray,
           x_tol: float, max_iter: int, max_backtracks: int = 8) -> tuple[np.ndarray, NewtonStatus]:
    """Solve ``R(x) = 0``; ``fun(x) -> (R, dR/dx)``.

    Converged when the max-norm of the Newton increment is at most ``x_tol`` (that last
    increment is applied). A full step that increases ``|R|_2`` is halved up to
    ``max_backtracks`` times (the friction torque's steep tanh otherwise makes the
    iteration cycle between the two signs of a joint rate); ``iterations`` counts
    the linear solves."""
    x = x0.copy()
    R, A = fun(x)
    r2 = float(np.linalg.norm(R))
    dx_norm = np.inf
    if R.size == 0:
        return x, NewtonStatus(True, 0, 0.0, 0.0, "converged")
    first = None
    for it in range(1, max_iter + 1):
        r_norm = float(np.max(np.abs(R)))
        if not np.isfinite(r_norm):
            return x, NewtonStatus(False, it, r_norm, dx_norm, "nonfinite")
        try:
            dx = np.linalg.solve(A, -R)
        except np.linalg.LinAlgError:
            return x, NewtonStatus(False, it, r_norm, dx_norm, "singular")
        dx_norm = float(np.max(np.abs(dx)))
        if not np.isfinite(dx_norm):
            return x, NewtonStatus(False, it, r_norm, dx_norm, "nonfinite")
        if dx_norm <= x_tol:
            return x + dx, NewtonStatus(True, it, r_norm, dx_norm, "converged")
        step = 1.0
        for _ in range(max_backtracks + 1):
            x_new = x + step * dx
            R_new, A_new = fun(x_new)
            r2_new = float(np.linalg.norm(R_new))
            if np.isfinite(r2_new) and r2_new <= r2:
                break
            step *= 0.5
        x, R, A, r2 = x_new, R_new, A_new, r2_new
        if first is None:
            first = dx_norm
        elif it >= 4 and dx_norm > 1e3 * first:
            return x, NewtonStatus(False, it, r_norm, dx_norm, "diverged")
    return x, NewtonStatus(False, max_iter, float(np.max(np.abs(R))), dx_norm, "max_iter")
