"""Why a run could not go on: :class:`SimulationError` and its messages, each saying where
(the time, the step) and why, with what to change (the step, the iterations, the inputs).
"""

from __future__ import annotations

from .model import Model


class SimulationError(RuntimeError):
    """The time integration could not continue; the message says where and why."""


def step_failure_message(t: float, failure, model: Model) -> str:
    """The message of a step that did not converge after its cuts at ``t``
    (``failure``: :class:`flexdeploy.compiled.stepper.StepFailure`)."""
    sv = model.solver
    if failure.reason == "max_iter":
        cause = (f"Newton's method used all solver.newton_max_iter = {sv.newton_max_iter} iterations without "
                 f"meeting its tolerance (last increment {failure.increment_norm:.3e}); raise "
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
        }.get(failure.reason, failure.reason)
    return (f"time integration failed at t = {t:.6f} s after {failure.cuts} step cuts "
            f"(last step {failure.h:.3e} s, solver.dt_s = {sv.dt_s:g}): {cause}; "
            f"residual {failure.residual_norm:.3e} after {failure.iterations} iterations.")


def singular_mass_message(t: float) -> str:
    """The message of a mass matrix found singular at ``t``."""
    return (f"the mass matrix is singular at t = {t:.6f} s: the inputs are valid one by one but numerically "
            "extreme together (masses or stiffnesses many orders of magnitude apart?)")


def stepping_failure(run, model: Model, what: list) -> str:
    """The message of a run that could not go on (:class:`flexdeploy.compiled.stepper.LoopRun`;
    ``what``: what its event targets are)."""
    from .compiled.loop import LOCATE_FAILED

    f = run.failure
    if run.code == LOCATE_FAILED:
        kind, x = what[run.target]
        j = (x if kind == "latch" else x.joint) + 1
        if f.reason == "converged":
            return (f"lock of joint {j} near t = {run.state.t:.6f} s not located to solver.lock_tol_rad = "
                    f"{model.solver.lock_tol_rad:g} rad")
        return (f"Newton failed while locating the lock of joint {j} (trial step {f.h:.3e} s from t = "
                f"{run.state.t:.6f} s): {f.reason}")
    return step_failure_message(run.state.t, f, model)
