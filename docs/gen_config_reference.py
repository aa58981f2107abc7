"""Generate docs/config-reference.md from the configuration dataclasses (flexdeploy.model).

    python docs/gen_config_reference.py            # rewrite docs/config-reference.md
    python docs/gen_config_reference.py --check    # exit 1 if the committed file is stale

Keys, types and defaults come from the dataclass fields themselves; the one-line meanings
below must cover every field exactly (a field without a meaning, or a meaning without a
field, is an error), so the reference cannot drift from the code. tests/test_docs.py
checks that the committed file equals the generated one.
"""

from __future__ import annotations

import sys
from dataclasses import MISSING, fields
from pathlib import Path

from flexdeploy.config import _MODEL_KEYS
from flexdeploy.model import (
    BEAM_THEORIES,
    FRICTION_PRESLIDING_DEG,
    LATCHES,
    NEWTON_MATRIX,
    NEWTON_STOP,
    REDUCTIONS,
    SCHEMES,
    SHEAR_INTEGRATIONS,
    TORQUE_MODELS,
    Base,
    CableLoop,
    Joint,
    Link,
    Mesh,
    Model,
    Output,
    Solver,
)


def _one_of(values) -> str:
    return "one of " + ", ".join(f'`"{v}"`' for v in values)


MEANING = {
    "model": {
        "beam_theory": f"link model: {_one_of(BEAM_THEORIES)}",
        "gravity_m_s2": "in-plane gravity `[gx, gy]` [m/s^2] (the paper's chain is horizontal: `[0, 0]`)",
        "rayleigh_mass_1_s": "Rayleigh damping of the elastic coordinates, mass part `a` in "
                             "`C = a M + b K` [1/s], >= 0",
        "rayleigh_stiffness_s": "Rayleigh damping, stiffness part `b` [s], >= 0",
        "reduction": f"{_one_of(REDUCTIONS)}: `\"modes\"` replaces each link's elastic DOFs by its "
                     "lowest clamped-free modes (component-mode reduction of the same FE model)",
        "modes_per_link": "number of clamped-free modes kept per link with `reduction = \"modes\"`, >= 1 "
                          "(at most the link's elastic DOFs minus 2: `2 elements_per_link element_order` "
                          "for Timoshenko, `2 elements_per_link` for Euler-Bernoulli)",
        "geometric_stiffening": "`true`: a link's bending feels the axial force of its own acceleration field "
                                "and of the links beyond it (the centrifugal tension of a spinning link; "
                                "theory.md, Geometric stiffening); default `false`, the paper's linear beam",
    },
    "links": {
        "length_m": "length `l` [m], > 0 (required)",
        "density_kg_m3": "density `rho` [kg/m^3], > 0 (required)",
        "youngs_modulus_pa": "Young's modulus `E` [Pa], > 0 (required)",
        "width_m": "section width `b` [m]; with `thickness_m`: `A = b t`, `I = b t^3 / 12`",
        "thickness_m": "section thickness `t` [m] (bending direction); with `width_m`",
        "area_m2": "section area `A` [m^2], instead of width and thickness (with `inertia_m4`)",
        "inertia_m4": "second moment of area `I` [m^4] (with `area_m2`)",
        "poisson_ratio": "Poisson's ratio, in (-1, 0.5); `G = E / (2 (1 + nu))`; default 0.33 "
                         "(not with `shear_modulus_pa`)",
        "shear_modulus_pa": "shear modulus `G` [Pa], > 0, instead of `poisson_ratio`",
        "shear_coefficient": "Timoshenko shear coefficient `k`, > 0 (5/6: rectangle)",
        "tip_mass_kg": "lumped mass at `x = l` [kg], >= 0",
        "tip_rotary_inertia_kg_m2": "rotary inertia of the tip mass [kg m^2], >= 0",
    },
    "joints": {
        "sense": "fold sense `s_i`: `1` (counter-clockwise) or `-1`; every angle, rate, torque "
                 "and the lock angle of the joint are positive in this sense",
        "rotary_inertia_kg_m2": "hinge rotary inertia `J` [kg m^2], rotating with the link it drives, >= 0",
        "spring_stiffness_nm_per_rad": "torsion spring `k_s` [N m/rad], >= 0; potential "
                                       "`0.5 k_s (theta0 - theta)^2`",
        "pre_rotation_deg": "spring pre-rotation angle `theta0` [deg]",
        "torque_nm": "joint torque `tau` [N m]: signed with `constant`; with `friction` the Coulomb level "
                     "`F_c` (>= 0)",
        "torque_model": f"{_one_of(TORQUE_MODELS)}: `+tau` (paper Eq. 10) or Dahl's friction of level `F_c`, "
                        "opposing the motion (theory.md, Friction)",
        "friction_presliding_deg": f"Dahl friction's presliding angle `F_c / sigma` [deg], in (0, 10] "
                                   f"(default {FRICTION_PRESLIDING_DEG:g}: near Coulomb friction); only with "
                                   "`torque_model = \"friction\"`",
        "damping_nms_per_rad": "hinge damper `c` [N m s/rad], a torque `-c theta'` at all times, >= 0",
        "initial_angle_deg": "`theta_i(0)` [deg]; below `lock_angle_deg` when that is given",
        "initial_rate_deg_s": "`theta_i'(0)` [deg/s]",
        "lock_angle_deg": "latch angle [deg]: the joint latches when its angle rises to it; "
                          "absent: it never latches",
        "latch": f"{_one_of(LATCHES)} (default `\"plastic\"`: a plastic impact, the joint then locked; "
                 "`\"compliant\"`: a latch spring engaged for good; theory.md, Hinge laws); only with "
                 "`lock_angle_deg`",
        "latch_stiffness_nm_per_rad": "compliant latch spring `k` [N m/rad], > 0 (required with "
                                      "`latch = \"compliant\"`)",
        "latch_damping_nms_per_rad": "compliant latch damper `c_L` [N m s/rad], >= 0, default 0; acts while "
                                     "the latch is in contact",
        "latch_backlash_deg": "compliant latch play `b` [deg], in [0, 90), default 0: no torque between "
                              "`lock_angle_deg - b` and `lock_angle_deg`",
        "drive": "`\"free\"` (default) or `\"prescribed\"`: the joint's angle follows its drive, which "
                 "supplies the torque it needs (`drive_torque_{i}_nm`); its spring, torque and damper still act; "
                 "a lock angle ends the drive (drives.md)",
        "drive_profile": "`\"spin-up\"`: `theta(0) + (Omega/T) (t^2/2 + (T/(2 pi))^2 (cos(2 pi t/T) - 1))` "
                         "up to `T`, then `theta(0) + Omega (t - T/2)` (Kane's spin-up); with `drive_rate_deg_s` "
                         "and `drive_ramp_s`; not with a table",
        "drive_rate_deg_s": "the spin-up's final rate `Omega` [deg/s]",
        "drive_ramp_s": "the spin-up's ramp time `T` [s], > 0",
        "drive_times_s": "a table drive's times [s]: strictly increasing from 0, covering `solver.t_end_s`; "
                         "interpolated with `drive_angles_deg` by a C2 cubic spline (not-a-knot)",
        "drive_angles_deg": "a table drive's angles [deg], as many as `drive_times_s`, the first "
                            "`initial_angle_deg`",
    },
    "cable_loops": {
        "joints": "the two joints `[i, j]` the loop ties (1-based, different; required)",
        "stiffness_nm_per_rad": "the loop's stiffness `k` [N m/rad] on its stretch `e`, > 0 (required)",
        "ratio": "the pulley ratio `r` (`r_i / r_j`): `e = theta_j - r theta_i - e_0`; a finite number other "
                 "than 0, default 1",
        "damping_nms_per_rad": "the loop's damper `c` [N m s/rad] on `e'`, >= 0, default 0",
        "rest_offset_deg": "`e_0` [deg]; default `theta_j(0) - r theta_i(0)`: unstretched at the start",
    },
    "base": {
        "mass_kg": "the body's mass [kg], > 0 (required)",
        "inertia_kg_m2": "its moment of inertia about its centre of mass, normal to the plane [kg m^2], > 0 "
                         "(required)",
        "joint_offset_m": "joint 1 in the body's frame from its centre of mass, `[dx, dy]` [m]",
        "initial_attitude_deg": "the body's attitude `phi(0)` [deg] (`theta_1` is measured from it)",
        "initial_rate_deg_s": "`phi'(0)` [deg/s]; the body's centre of mass starts at rest",
    },
    "mesh": {
        "elements_per_link": "finite elements per link, 1 to 10000",
        "element_order": "Lagrange order of the Timoshenko element, 1 to 3 (3: the paper's four-node "
                         "element); Euler-Bernoulli links always use cubic Hermite elements",
        "shear_integration": f"{_one_of(SHEAR_INTEGRATIONS)}: `order` Gauss points for the shear "
                             "energy (no shear locking) or `order + 1` (locking-prone, for studies)",
    },
    "solver": {
        "dt_s": "time step [s], at least 1e-12 s and at most `t_end_s`; `t_end_s / dt_s` at most 1e9 steps",
        "t_end_s": "end time [s], > 0",
        "scheme": f"{_one_of(SCHEMES)}: average acceleration (no numerical damping) or "
                  "Chung-Hulbert generalized-alpha",
        "rho_inf": "generalized-alpha spectral radius at infinite frequency, in [0, 1]",
        "newton_rtol": "Newton tolerance on the increment, relative to max|q| + dt max|qd|, > 0",
        "newton_atol": "Newton absolute tolerance on the increment, > 0",
        "newton_max_iter": "Newton iterations per step before the step is cut, 1 to 1000",
        "max_step_cuts": "halvings of a failing step before the run stops, 0 to 60",
        "lock_tol_rad": "tolerance on the joint angle at a located lock [rad], > 0",
        "stop_at_lock": "`true`: end the run at the first lock (event kind `stop`, no latch applied)",
        "newton_matrix": f"{_one_of(NEWTON_MATRIX)}: Newton matrix evaluated at the iterates of every step "
                         "(results of full Newton), or kept across steps while it contracts fast (modified "
                         "Newton: fewer factorizations, leaves errors of up to 1e-3 of the Newton tolerance per "
                         "step, amplified ~2/dt in the rates; see performance.md)",
        "newton_stop": f"{_one_of(NEWTON_STOP)}: a step's Newton iteration stops at an increment below the "
                       "tolerance (the state converged far below it), or also where the error left, estimated "
                       "from the iteration's contraction, is below the tolerance (one linear solve fewer in "
                       "most steps of a flexible chain; errors of up to the tolerance a step, which a flexible "
                       "chain's phase 1 grows: the paper case's lock moves by 4e-6 s; see performance.md)",
        "max_energy_residual_ratio": "the run fails (`status = \"failed\"`, exit 1) when the energy-balance residual "
                                     "exceeds this fraction of the largest energy of the run; > 0 (converged runs "
                                     "stay below 0.004, runs that blow up reach 1; see outputs.md)",
        "max_tip_deflection_ratio": "the run fails when a link's tip deflection exceeds this fraction of its "
                                    "length, the small-deflection model's validity bound; > 0 (the shipped "
                                    "cases reach 0.15; see theory.md)",
    },
    "output": {
        "every": "keep every k-th step in the time series (events and the last step always), 1 to 1e9",
        "stream": "`true`: write the time series to disk as the run goes (memory-mapped files) instead of "
                  "holding it in memory, for very long runs",
    },
}

SECTIONS = (
    ("model", "[model]", Model, "The whole problem (top-level `Model` fields)."),
    ("links", "[[links]]", Link, None),
    ("joints", "[[joints]]", Joint, None),
    ("cable_loops", "[[cable_loops]]", CableLoop,
     "Optional: closed cable loops, each tying two joints. Its stretch `e = theta_j - r theta_i - e_0` (each "
     "angle in its own joint's sense) carries the cable torque `T = k e + c e'`, which acts as `-T` on joint "
     "`j` and `r T` on joint `i`, before and after either latches (potential `0.5 k e^2`; theory.md, Cable "
     "loops). Time series: `cable_loop_{n}_torque_nm`, `energy_cable_loop_j`, `energy_cable_loop_damped_j`."),
    ("base", "[base]", Base,
     "Optional: a free-floating spacecraft body carrying joint 1 (without it joint 1 is fixed to the ground). "
     "Its centre of mass `(x, y)` and attitude `phi` are three more coordinates, joint 1 starting at the origin; "
     "the root spring, torque, damper and latch of joint 1 act between the body and link 1, and a latch's "
     "momentum balance includes the body (theory.md, The free base). Time series: `base_x_m`, `base_y_m`, "
     "`base_attitude_deg`, `base_rate_deg_s`, `linear_momentum_x_ns`, `linear_momentum_y_ns`; "
     "`angular_momentum_nms` is then about the system's centre of mass."),
    ("mesh", "[mesh]", Mesh, None),
    ("solver", "[solver]", Solver, None),
    ("output", "[output]", Output, None),
)


def _fields(section: str, cls) -> list:
    fs = [f for f in fields(cls) if f.name != "name"]
    if section == "model":
        fs = [f for f in fs if f.name in _MODEL_KEYS]
    return fs


def _default(f) -> str:
    if f.default is not MISSING:
        v = f.default
    elif f.default_factory is not MISSING:  # type: ignore[misc]
        v = f.default_factory()  # type: ignore[misc]
    else:
        return "required"
    if v is None:
        return "(none)"
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, tuple):
        return "`[" + ", ".join(repr(x) for x in v) + "]`"
    return f"`{v!r}`"


def _type(f) -> str:
    t = str(f.type).replace("tuple[float, float]", "[float, float]").replace(" | None", " (optional)")
    return t.replace("str", "string").replace("float", "number").replace("int", "integer").replace(
        "bool", "boolean")


def generate() -> str:
    out = ["# Configuration reference", "",
           "<!-- GENERATED by docs/gen_config_reference.py from the dataclasses in "
           "src/flexdeploy/model.py: do not edit by hand. -->", "",
           "A configuration is a TOML file (see `src/flexdeploy/benchmarks/paper_natural.toml`, the default, "
           "and `examples/`). Every key below may also be overridden on the command line with "
           "`--set section.key=value` (TOML values; bare words are strings), `--set links.N.key=value` "
           "(N from 1), `--set cable_loops.N.key=value` or `--set joints.*.key=value` (every joint). "
           "Unknown keys and sections are errors "
           'with a "did you mean" suggestion; bad values exit with code 2 and one line naming the field, '
           "the value and what is allowed (a key that must be given and is not: `is missing`). An option "
           "that has no effect on the model at hand (Rayleigh damping or `[mesh]` of rigid links, "
           "`rho_inf` with Newmark's rule, ...) is noted in the run's summary and in summary.json "
           '`"notes"`.', "",
           "Top level: `title` (string, optional) and the sections below; `[[links]]`, `[[joints]]` and "
           "`[[cable_loops]]` are arrays of tables, one joint per link (joint `i` drives link `i`).", ""]
    for section, header, cls, note in SECTIONS:
        meanings = MEANING[section]
        names = [f.name for f in _fields(section, cls)]
        missing = [n for n in names if n not in meanings]
        extra = [n for n in meanings if n not in names]
        if missing or extra:
            raise SystemExit(f"gen_config_reference: {header}: no meaning for {missing}; no field for {extra}")
        doc = note or " ".join((cls.__doc__ or "").split())
        out += [f"## `{header}`", "", doc, "", "| key | type | default | meaning |", "|---|---|---|---|"]
        for f in _fields(section, cls):
            out.append(f"| `{f.name}` | {_type(f)} | {_default(f)} | {meanings[f.name]} |")
        out.append("")
    return "\n".join(out)


TARGET = Path(__file__).with_name("config-reference.md")

if __name__ == "__main__":
    text = generate()
    if "--check" in sys.argv[1:]:
        sys.exit(0 if TARGET.exists() and TARGET.read_text() == text else 1)
    TARGET.write_text(text)
    print(f"wrote {TARGET}")
