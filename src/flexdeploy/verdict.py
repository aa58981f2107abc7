"""The verdict of a finished run: ``ok``, ``warning`` or ``failed``, with the reasons.

A run has ``failed`` when its energy balance residual or a tip deflection exceeds its limit
in ``model.solver`` (the reasons say which, with the value and the limit); it has a
``warning`` when there are warnings (a residual above 1 % of the largest energy, step cuts).
An energy balance that drifts means an unresolved or unstable integration (the undamped
Newmark rule can go energy-unstable on the stiff modes of a flexible chain when the step is
too large); a tip deflection of a sizeable fraction of the link leaves the small-deflection
model (docs/theory.md §Limits of the model); for a link that spun fast without geometric
stiffening the reason says so.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .model import Model

WARN_ENERGY_RESIDUAL_RATIO = 0.01  # a residual above 1 % of the largest energy: a warning


class Verdict(NamedTuple):
    """``status`` (``ok``, ``warning``, ``failed``), the reasons of a failure (or the
    warnings, when there is none), and the warnings."""

    status: str
    reasons: list[str]
    warnings: list[str]


def model_warnings(model: Model) -> list[str]:
    """Warnings about the model as it is stepped: a joint whose law depends on the relative
    rotation's path or rate (friction, a hinge or latch damper) at the tip section of a
    Timoshenko link that has no tip rotary inertia. That section's rotation is a mode far
    above any step, which the Newmark rule keeps alternating from step to step in the
    joint's angle and rate, and on which a damper makes generalized-alpha's rates and the
    damper's dissipation meaningless (docs/theory.md §Friction)."""
    out = []
    for i, j in enumerate(model.joints[1:], start=1):
        sensitive = (j.torque_model == "friction" and j.torque_nm > 0) or j.damping_nms_per_rad > 0 or \
            (j.latch_kind == "compliant" and (j.latch_damping_nms_per_rad or 0.0) > 0)
        if sensitive and massless_tip_section(model, i):
            out.append(f"joint {i + 1}'s friction or damper acts on link {i}'s tip section, which has no rotary "
                       f"inertia: that section's rotation is a mode far above the step, and the result depends on "
                       f"solver.dt_s; give links.{i}.tip_rotary_inertia_kg_m2 the inertia of the hinge's half on "
                       f"link {i}")
    return out


def massless_tip_section(model: Model, i: int) -> bool:
    """Whether joint ``i + 1`` (0-based ``i``) acts on a section of nearly no inertia: the tip
    section of a full Timoshenko link ``i`` without tip rotary inertia, whose own rotation
    is a degree of freedom with only the element's rotary inertia."""
    return i > 0 and model.beam_theory == "timoshenko" and model.reduction == "none" and \
        model.links[i - 1].tip_rotary_inertia_kg_m2 == 0.0


SPIN_HINT_RATIO = 0.5  # a link turning faster than this fraction of its first bending frequency


def _spin_hint(model: Model, i: int, rows: np.ndarray, names: list[str]) -> str:
    """Why link ``i`` may have deflected without bound: it turned at more than
    ``SPIN_HINT_RATIO`` of its first clamped-free bending frequency without geometric
    stiffening, so that the centrifugal softening (``omega^2``; see
    docs/theory.md §Geometric stiffening) took a large part of its bending stiffness ('' otherwise)."""
    if model.geometric_stiffening or model.beam_theory == "rigid":
        return ""
    from .elements import discretize
    from .elements.reduction import clamped_free_modes

    rate = sum(model.joints[j].sense * rows[:, names.index(f"omega_{j + 1}_deg_s")] for j in range(i + 1))
    spin = math.radians(float(np.max(np.abs(rate), initial=0.0)))
    fe = discretize(model.links[i], model.beam_theory, model.mesh)
    first = float(clamped_free_modes(fe, model.links[i].tip_rotary_inertia_kg_m2)[0][0])
    if not spin > SPIN_HINT_RATIO * first:
        return ""
    return (f"; link {i + 1} turned at up to {spin:.3g} rad/s, {spin / first:.3g} times its first bending frequency "
            f"{first:.3g} rad/s: without geometric stiffening (model.geometric_stiffening = false) a spinning beam "
            "softens as omega^2 and above that frequency deflects without bound; set model.geometric_stiffening = "
            "true")


def verdict(model: Model, max_residual: float, max_tip: dict, step_cuts: int, rows: np.ndarray,
            names: list[str], more_warnings: list[str] = ()) -> Verdict:
    """The :class:`Verdict` of a run with the largest energy-balance residual
    ``max_residual`` [J], the largest tip deflections ``max_tip`` (``(phase, link) -> m``),
    ``step_cuts``, the output ``rows`` (columns ``names``) and the warnings of its events
    (``more_warnings``: an engaged latch the step does not resolve)."""
    sv = model.solver
    scale = max(float(np.max(np.abs(rows[:, names.index(k)]), initial=0.0)) for k in
                ("energy_kinetic_j", "energy_strain_j", "energy_spring_j"))
    if sv.scheme == "newmark":
        advice = "reduce solver.dt_s"
    else:
        advice = ("reduce solver.dt_s (the numerical dissipation of generalized-alpha counts in this "
                  "residual too: solver.rho_inf closer to 1 dissipates less)")
    failed, warnings = [], []
    ratio = max_residual / scale if scale > 0 else 0.0
    if not math.isfinite(max_residual) or ratio > sv.max_energy_residual_ratio:
        failed.append(f"energy balance residual {max_residual:.3e} J is {100 * ratio:.3g} % of the largest "
                      f"energy ({scale:.3e} J), beyond solver.max_energy_residual_ratio = "
                      f"{sv.max_energy_residual_ratio:g}: the integration is unstable or unresolved; {advice}")
    elif ratio > WARN_ENERGY_RESIDUAL_RATIO:
        warnings.append(f"energy balance residual {max_residual:.3e} J exceeds "
                        f"{100 * WARN_ENERGY_RESIDUAL_RATIO:g} % of the largest energy ({scale:.3e} J): the step "
                        f"is too large for this motion; {advice}")
    worst = None
    for (phase, i), w in max_tip.items():
        r = w / model.links[i].length_m
        if not math.isfinite(r) or r > sv.max_tip_deflection_ratio:
            if worst is None or not r <= worst[0]:
                worst = (r, w, phase, i)
    if worst is not None:
        r, w, phase, i = worst
        failed.append(f"tip deflection of link {i + 1} reached {w * 1e3:.4g} mm = {100 * r:.3g} % of its length "
                      f"in phase {phase}, beyond solver.max_tip_deflection_ratio = {sv.max_tip_deflection_ratio:g} "
                      "(the small-deflection model's validity)" + _spin_hint(model, i, rows, names))
    if step_cuts:
        warnings.append(f"{step_cuts} step(s) were cut to converge Newton's method")
    warnings += list(more_warnings) + model_warnings(model)
    if failed:
        return Verdict("failed", failed, warnings)
    return Verdict("warning" if warnings else "ok", warnings, warnings)


def latch_resolution_warnings(model: Model, n_links: int, q: np.ndarray, free: np.ndarray, j: int) -> list[str]:
    """Warnings when ``solver.dt_s`` does not resolve joint ``j``'s latch, engaged at ``q``:
    the mode it holds (more than a tenth of its period), or its damper's time constant on
    the tip section it acts on (``J / c_L``, ``J`` that section's rotary inertia: more than a
    tenth of it), each naming the step that would (docs/theory.md §Hinge laws)."""
    from .modes import latched_mode

    out = []
    dt = model.solver.dt_s
    f_hz, share = latched_mode(model, q, [i + 1 for i in range(n_links) if i not in free], j + 1)
    if f_hz > 0 and dt > 0.1 / f_hz:
        out.append(f"the latch of joint {j + 1} holds a mode of {f_hz:.4g} Hz (its spring {100 * share:.3g} % of "
                   f"the mode's stiffness energy), period {1 / f_hz:.3g} s: solver.dt_s = {dt:g} does not resolve it; "
                   f"solver.dt_s = {0.1 / f_hz:.2g} (a tenth of the period) would")
    c = model.joints[j].latch_damping_nms_per_rad or 0.0
    inertia = model.links[j - 1].tip_rotary_inertia_kg_m2 if j > 0 else 0.0
    if c > 0 and inertia > 0 and dt > 0.1 * inertia / c:
        out.append(f"the latch damper of joint {j + 1} acts on link {j}'s tip section with the time constant "
                   f"J / c = {inertia / c:.3g} s (its rotary inertia over the damping): solver.dt_s = {dt:g} does not "
                   f"resolve it, and the peak latch torque, set at the contact, depends on the step; "
                   f"solver.dt_s = {0.1 * inertia / c:.2g} would")
    return out
