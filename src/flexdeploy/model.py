"""Model description: frozen dataclasses, validated once at construction.

The chain (all angles in the horizontal plane, joint ``i`` unfolding in sense ``s_i``)::

        joint 1        joint 2                joint 3
    ////  o================o====================o=========== ...
    ground  \\_ link 1 _/   \\____ link 2 ____/    \\_ link 3
            beta_1 = s_1 theta_1
                           beta_2 = beta_1 + psi_1(l_1) + s_2 theta_2

Each link carries a floating frame at its root (clamped: ``w(0) = psi(0) = 0``),
a tip mass at ``x = l``; each joint a torsion spring with potential
``0.5 * k_s * (theta0 - theta)**2``, a torque, a rotary inertia that rotates with
the link it drives, and optionally a lock (latch) angle.

Units: SI throughout; angles that cross the configuration interface are in degrees
(``*_deg``) and converted to radians by the properties of these classes.
"""

from __future__ import annotations

import math
from dataclasses import MISSING as MISSING_FIELD
from dataclasses import dataclass, field, fields
from typing import Any

from .joint import DRIVE_PROFILES, DRIVES, FRICTION_PRESLIDING_DEG, LATCHES, TORQUE_MODELS, Joint
from .validation import (
    MISSING,
    ConfigError,
    _as_floats,
    _choice,
    _count,
    _finite,
    _finite_pair,
    _int_range,
    _nonneg,
    _positive,
)

__all__ = ["BEAM_THEORIES", "DRIVE_PROFILES", "DRIVES", "FRICTION_PRESLIDING_DEG", "LATCHES", "MISSING",
           "NEWTON_MATRIX", "NEWTON_STOP", "REDUCTIONS", "SCHEMES", "SHEAR_INTEGRATIONS", "TORQUE_MODELS", "Base",
           "CableLoop", "ConfigError", "Joint", "Link", "Mesh", "Model", "Output", "Solver"]

BEAM_THEORIES = ("timoshenko", "euler-bernoulli", "rigid")
NEWTON_MATRIX = ("fresh", "reuse")
NEWTON_STOP = ("increment", "estimate")
SCHEMES = ("newmark", "generalized-alpha")
SHEAR_INTEGRATIONS = ("reduced", "full")
REDUCTIONS = ("none", "modes")
#: the most time steps a run may take (``t_end_s / dt_s``), and the smallest step [s]:
#: a smaller step squares to values (dt^2 in the Newmark update) that leave double precision
#: once the step has been cut ``max_step_cuts`` times
MAX_STEPS = 10**9
MIN_DT_S = 1e-12
#: the range of a link's l, A, I, rho A, rho I, E I and k G A (SI units): far wider than any
#: structure, narrow enough that no matrix entry built from them leaves double precision
DERIVED_RANGE = (1e-100, 1e100)


@dataclass(frozen=True)
class Link:
    """One beam link.

    Give the section either as ``width_m`` + ``thickness_m`` (rectangle: ``A = b t``,
    ``I = b t^3 / 12``) or as ``area_m2`` + ``inertia_m4`` (then ``thickness_m`` is
    optional and only reported). Shear modulus: ``shear_modulus_pa`` if given, else
    ``E / (2 (1 + poisson_ratio))`` with ``poisson_ratio`` defaulting to 0.33. Each of
    ``l``, ``A``, ``I``, ``rho A``, ``rho I``, ``E I`` and ``k G A`` must lie within 1e-100 to
    1e100 (SI units), so that no matrix built from them leaves double precision.
    """

    length_m: float
    density_kg_m3: float
    youngs_modulus_pa: float
    width_m: float | None = None
    thickness_m: float | None = None
    area_m2: float | None = None
    inertia_m4: float | None = None
    poisson_ratio: float | None = None
    shear_modulus_pa: float | None = None
    shear_coefficient: float = 5.0 / 6.0
    tip_mass_kg: float = 0.0
    tip_rotary_inertia_kg_m2: float = 0.0
    name: str = "links[?]"  # used in error messages only

    def __post_init__(self) -> None:
        n = self.name
        _positive(f"{n}.length_m", self.length_m)
        _positive(f"{n}.density_kg_m3", self.density_kg_m3)
        _positive(f"{n}.youngs_modulus_pa", self.youngs_modulus_pa)
        _positive(f"{n}.shear_coefficient", self.shear_coefficient)
        _nonneg(f"{n}.tip_mass_kg", self.tip_mass_kg)
        _nonneg(f"{n}.tip_rotary_inertia_kg_m2", self.tip_rotary_inertia_kg_m2)
        has_bt = self.width_m is not None or self.thickness_m is not None
        has_ai = self.area_m2 is not None or self.inertia_m4 is not None
        if self.area_m2 is not None and self.inertia_m4 is not None:
            _positive(f"{n}.area_m2", self.area_m2)
            _positive(f"{n}.inertia_m4", self.inertia_m4)
            if self.width_m is not None:
                raise ConfigError(f"{n}.width_m", self.width_m,
                                  "give either width_m + thickness_m or area_m2 + inertia_m4, not both")
            if self.thickness_m is not None:
                _positive(f"{n}.thickness_m", self.thickness_m)
        elif has_ai:
            missing = "inertia_m4" if self.inertia_m4 is None else "area_m2"
            raise ConfigError(f"{n}.{missing}", MISSING, "area_m2 and inertia_m4 must be given together")
        elif has_bt:
            if self.width_m is None:
                raise ConfigError(f"{n}.width_m", MISSING, "width_m and thickness_m must be given together")
            if self.thickness_m is None:
                raise ConfigError(f"{n}.thickness_m", MISSING, "width_m and thickness_m must be given together")
            _positive(f"{n}.width_m", self.width_m)
            _positive(f"{n}.thickness_m", self.thickness_m)
        else:
            raise ConfigError(f"{n}.width_m", MISSING,
                              "the section is missing: give width_m + thickness_m or area_m2 + inertia_m4")
        if self.poisson_ratio is not None and self.shear_modulus_pa is not None:
            raise ConfigError(f"{n}.shear_modulus_pa", self.shear_modulus_pa,
                              "give either poisson_ratio or shear_modulus_pa, not both")
        if self.poisson_ratio is not None:
            nu = _finite(f"{n}.poisson_ratio", self.poisson_ratio)
            if not -1.0 < nu < 0.5:
                raise ConfigError(f"{n}.poisson_ratio", self.poisson_ratio, "must lie in (-1, 0.5)")
        if self.shear_modulus_pa is not None:
            _positive(f"{n}.shear_modulus_pa", self.shear_modulus_pa)
        self._check_derived()
        _as_floats(self, "length_m", "density_kg_m3", "youngs_modulus_pa", "width_m", "thickness_m", "area_m2",
                   "inertia_m4", "poisson_ratio", "shear_modulus_pa", "shear_coefficient", "tip_mass_kg",
                   "tip_rotary_inertia_kg_m2")

    def _check_derived(self) -> None:
        """Every value finite, yet a product (l^3, b t^3, E I, ...) may overflow or vanish, and
        a quantity far outside ``DERIVED_RANGE`` (rho I = 3e-310, say) leaves matrices whose
        factorization underflows to exactly singular."""
        n = self.name
        lo, hi = DERIVED_RANGE

        def guard(fn):
            try:
                return fn()
            except (OverflowError, ZeroDivisionError):
                return (math.inf,)

        l = float(self.length_m)
        units = "check the units (SI: m, kg/m^3, Pa)"
        sec = "inertia_m4" if self.inertia_m4 is not None else "thickness_m"
        checks = [  # field, what, (quantities in range), (products that must stay finite and > 0)
            ("length_m", "l", lambda: (l,), lambda: (l**3, 1.0 / l**3)),
            (sec, "the section (A, I)", lambda: (self.area, self.inertia), lambda: (1.0 / self.inertia,)),
            ("density_kg_m3", "the mass (rho A, rho I)", lambda: (self.rhoA, self.rhoI),
             lambda: (self.rhoA * l**3, self.tip_mass_kg + self.rhoA * l)),
            ("youngs_modulus_pa", "the stiffness (E I, k G A)", lambda: (self.EI, self.kGA),
             lambda: (self.EI / l**3, self.kGA / l, self.EI * self.kGA)),
        ]
        for key, what, ranged, products in checks:
            values = guard(ranged)
            if not all(lo <= v <= hi for v in values):
                raise ConfigError(f"{n}.{key}", getattr(self, key),
                                  f"is out of range: {what} lies outside {lo:g} to {hi:g}; {units}")
            if not all(math.isfinite(v) and v > 0 for v in guard(products)):
                raise ConfigError(f"{n}.{key}", getattr(self, key),
                                  f"is out of range: {what} overflows or vanishes in floating point; {units}")

    @property
    def area(self) -> float:
        """Cross-section area A [m^2]."""
        if self.area_m2 is not None:
            return float(self.area_m2)
        return float(self.width_m) * float(self.thickness_m)

    @property
    def inertia(self) -> float:
        """Second moment of area I [m^4] about the bending axis."""
        if self.inertia_m4 is not None:
            return float(self.inertia_m4)
        return float(self.width_m) * float(self.thickness_m) ** 3 / 12.0

    @property
    def shear_modulus(self) -> float:
        """G [Pa]; from ``poisson_ratio`` (default 0.33) when not given directly."""
        if self.shear_modulus_pa is not None:
            return float(self.shear_modulus_pa)
        nu = 0.33 if self.poisson_ratio is None else float(self.poisson_ratio)
        return self.youngs_modulus_pa / (2.0 * (1.0 + nu))

    @property
    def EI(self) -> float:
        return self.youngs_modulus_pa * self.inertia

    @property
    def kGA(self) -> float:
        return self.shear_coefficient * self.shear_modulus * self.area

    @property
    def rhoA(self) -> float:
        """Mass per unit length [kg/m]."""
        return self.density_kg_m3 * self.area

    @property
    def rhoI(self) -> float:
        """Section rotary inertia per unit length [kg m]."""
        return self.density_kg_m3 * self.inertia

    @property
    def mass(self) -> float:
        """Beam mass plus tip mass [kg]."""
        return self.rhoA * self.length_m + self.tip_mass_kg


@dataclass(frozen=True)
class Mesh:
    """Finite elements per link. ``element_order`` is the Lagrange order (1-3) of the
    Timoshenko element (3 = the paper's four-node element); Euler-Bernoulli links always
    use cubic Hermite elements and ignore it. ``shear_integration = "reduced"`` (default)
    integrates the shear energy with ``order`` Gauss points, which removes shear locking;
    ``"full"`` uses ``order + 1`` points and is deliberately locking-prone (for studies)."""

    elements_per_link: int = 8
    element_order: int = 3
    shear_integration: str = "reduced"

    def __post_init__(self) -> None:
        _int_range("mesh.elements_per_link", self.elements_per_link, 1, 10000)
        _int_range("mesh.element_order", self.element_order, 1, 3)
        _choice("mesh.shear_integration", self.shear_integration, SHEAR_INTEGRATIONS)

    def elastic_dofs_per_link(self, beam_theory: str) -> int:
        """Elastic coordinates of one link (root clamped): 2 per node beyond the root, cubic
        Hermite nodes for Euler-Bernoulli, ``element_order`` Lagrange intervals per element
        for Timoshenko; rigid links have none."""
        if beam_theory == "rigid":
            return 0
        per_element = 1 if beam_theory == "euler-bernoulli" else self.element_order
        return 2 * self.elements_per_link * per_element


@dataclass(frozen=True)
class Solver:
    """Time stepping. ``stop_at_lock``: end the run at the first lock (event kind ``stop``,
    no latch applied), for phase-1 studies. ``scheme = "newmark"`` is the average-acceleration rule
    (beta = 1/4, gamma = 1/2, no numerical damping); ``"generalized-alpha"`` (Chung-Hulbert,
    in the Arnold-Bruls form that enforces the equations of motion at t_{n+1}) damps the
    high-frequency ringing with spectral radius ``rho_inf`` at infinite frequency.
    ``newton_matrix = "fresh"``: Newton's matrix is evaluated and factored in every step,
    at the predictor (or, where the predictor is poor, after a first increment from the
    previous step's factors that is never the accepted one), so the accepted increments
    are Newton or chord steps of the step's own matrix and the results are those of full
    Newton to far below the tolerance;
    ``"reuse"`` keeps a factored matrix across steps while it contracts fast (modified
    Newton: fewer factorizations, but it leaves errors of up to 1e-3 of the Newton
    tolerance in q per step, which the step turns into ~2/dt larger errors in the rates;
    the convergence-order tests do not pass with it; see docs/performance.md).
    ``newton_stop = "increment"``: a step's iteration stops at an increment below the
    tolerance (an increment from a kept matrix also leaving an estimated error below
    1e-3 of it), so the state is converged far below the tolerance; ``"estimate"`` also
    stops where the error left, estimated from the iteration's contraction, is below the
    tolerance itself (the rule of simplified Newton in implicit Runge-Kutta codes): one
    linear solve fewer in most steps of a flexible chain (2.3 instead of 3.2 a step on the
    paper case), results that carry errors of up to the tolerance a step, which phase 1 of
    a flexible chain grows as it grows round-off (the paper case's lock moves by 4e-6 s,
    with 6 modes a link by 3e-5 s; see docs/performance.md).

    The run's verdict (``summary.json`` ``status``, docs/outputs.md): it has ``failed`` when
    the energy-balance residual exceeds ``max_energy_residual_ratio`` of the largest energy
    of the run (converged runs stay below 0.004, runs that blow up reach 1 and more), or
    when a link's tip deflection exceeds ``max_tip_deflection_ratio`` of its length (the
    small-deflection model's validity; the shipped cases reach at most 0.15); a residual
    above 1 % of the largest energy is a warning."""

    dt_s: float = 1e-3
    t_end_s: float = 5.0
    scheme: str = "newmark"
    rho_inf: float = 0.8
    newton_rtol: float = 1e-10
    newton_atol: float = 1e-12
    newton_max_iter: int = 20
    max_step_cuts: int = 8
    lock_tol_rad: float = 1e-10
    stop_at_lock: bool = False
    newton_matrix: str = "fresh"
    newton_stop: str = "increment"
    max_energy_residual_ratio: float = 0.1
    max_tip_deflection_ratio: float = 0.25

    def __post_init__(self) -> None:
        _positive("solver.dt_s", self.dt_s)
        _positive("solver.t_end_s", self.t_end_s)
        if self.dt_s > self.t_end_s:
            raise ConfigError("solver.dt_s", self.dt_s, f"must not exceed solver.t_end_s = {self.t_end_s}")
        if self.dt_s < MIN_DT_S:
            raise ConfigError("solver.dt_s", self.dt_s, f"must be at least {MIN_DT_S:g} s")
        if self.t_end_s / self.dt_s > MAX_STEPS:
            raise ConfigError("solver.dt_s", self.dt_s, f"gives {self.t_end_s / self.dt_s:.3g} steps to solver.t_end_s"
                              f" = {self.t_end_s}: at most {MAX_STEPS:.0e} steps are allowed")
        _choice("solver.scheme", self.scheme, SCHEMES)
        r = _finite("solver.rho_inf", self.rho_inf)
        if not 0.0 <= r <= 1.0:
            raise ConfigError("solver.rho_inf", self.rho_inf, "must lie in [0, 1]")
        _positive("solver.newton_rtol", self.newton_rtol)
        _positive("solver.newton_atol", self.newton_atol)
        _int_range("solver.newton_max_iter", self.newton_max_iter, 1, 1000)
        _int_range("solver.max_step_cuts", self.max_step_cuts, 0, 60)
        _positive("solver.lock_tol_rad", self.lock_tol_rad)
        if not isinstance(self.stop_at_lock, bool):
            raise ConfigError("solver.stop_at_lock", self.stop_at_lock, "must be true or false")
        _choice("solver.newton_matrix", self.newton_matrix, NEWTON_MATRIX)
        _choice("solver.newton_stop", self.newton_stop, NEWTON_STOP)
        _positive("solver.max_energy_residual_ratio", self.max_energy_residual_ratio)
        _positive("solver.max_tip_deflection_ratio", self.max_tip_deflection_ratio)
        _as_floats(self, "dt_s", "t_end_s", "rho_inf", "newton_rtol", "newton_atol", "lock_tol_rad",
                   "max_energy_residual_ratio", "max_tip_deflection_ratio")

    @property
    def n_steps_nominal(self) -> int:
        return int(math.ceil(self.t_end_s / self.dt_s - 1e-9))


@dataclass(frozen=True)
class CableLoop:
    """A closed cable loop between two joints (``joints = [i, j]``, 1-based): a cable over a
    pulley on each hinge, stretched by ``e = theta_j - ratio theta_i - rest_offset``, each
    angle in its own joint's sense. Its potential is ``0.5 k e^2`` and its torques
    ``Q_j = -(k e + c e')``, ``Q_i = ratio (k e + c e')`` (``k = stiffness_nm_per_rad``,
    ``c = damping_nms_per_rad``); it keeps acting after either joint latches.
    ``rest_offset_deg`` defaults to ``theta_j(0) - ratio theta_i(0)``: unstretched at the
    start (:meth:`rest_offset`; docs/theory.md §Cable loops)::

        joint i  (pulley r_i)           joint j  (pulley r_j)
           .-( o )----- cable -------( o )-.      ratio = r_i / r_j
           '-------------------------------'
    """

    joints: tuple[int, int]
    stiffness_nm_per_rad: float
    ratio: float = 1.0
    damping_nms_per_rad: float = 0.0
    rest_offset_deg: float | None = None
    name: str = "cable_loops[?]"

    def __post_init__(self) -> None:
        n = self.name
        js = self.joints
        if (not isinstance(js, (tuple, list)) or len(js) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) for x in js)):
            raise ConfigError(f"{n}.joints", js, "must be two joint numbers [i, j] (integers from 1)")
        if js[0] == js[1]:
            raise ConfigError(f"{n}.joints", list(js), "must name two different joints")
        object.__setattr__(self, "joints", (int(js[0]), int(js[1])))
        _positive(f"{n}.stiffness_nm_per_rad", self.stiffness_nm_per_rad)
        r = _finite(f"{n}.ratio", self.ratio)
        if r == 0.0:
            raise ConfigError(f"{n}.ratio", self.ratio, "must be a finite number other than 0")
        _nonneg(f"{n}.damping_nms_per_rad", self.damping_nms_per_rad)
        if self.rest_offset_deg is not None:
            _finite(f"{n}.rest_offset_deg", self.rest_offset_deg)
        _as_floats(self, "stiffness_nm_per_rad", "ratio", "damping_nms_per_rad", "rest_offset_deg")

    def rest_offset(self, joints: tuple[Joint, ...]) -> float:
        """The rest offset [rad]: ``rest_offset_deg``, or the initial ``theta_j - ratio theta_i``."""
        if self.rest_offset_deg is not None:
            return math.radians(self.rest_offset_deg)
        i, j = self.joints
        return joints[j - 1].theta_init - self.ratio * joints[i - 1].theta_init


@dataclass(frozen=True)
class Base:
    """A free-floating spacecraft body carrying joint 1 (``[base]``): its mass and its
    inertia about its centre of mass (normal to the plane), joint 1 at ``joint_offset_m``
    from the centre of mass in the body's frame, and its attitude and rate at the start.
    Its planar pose ``(x, y, phi)`` (the centre of mass and the attitude) is three more
    coordinates; ``theta_1`` is measured from the attitude
    (docs/theory.md §The free base)::

              y_body
               ^      d = joint_offset_m
               |   o------------o joint 1 ====== link 1 ...
               |  cm
               +------> x_body (at attitude phi)
    """

    mass_kg: float
    inertia_kg_m2: float
    joint_offset_m: tuple[float, float] = (0.0, 0.0)
    initial_attitude_deg: float = 0.0
    initial_rate_deg_s: float = 0.0

    def __post_init__(self) -> None:
        _positive("base.mass_kg", self.mass_kg)
        _positive("base.inertia_kg_m2", self.inertia_kg_m2)
        object.__setattr__(self, "joint_offset_m", _finite_pair("base.joint_offset_m", self.joint_offset_m,
                                                                "[dx, dy] (m)"))
        _finite("base.initial_attitude_deg", self.initial_attitude_deg)
        _finite("base.initial_rate_deg_s", self.initial_rate_deg_s)
        _as_floats(self, "mass_kg", "inertia_kg_m2", "initial_attitude_deg", "initial_rate_deg_s")


@dataclass(frozen=True)
class Output:
    """``every``: keep every k-th step in the time series (events and the last step always).
    ``stream``: write the series to disk as the run goes (memory-mapped raw files in a
    temporary directory that lives as long as the :class:`~flexdeploy.results.Result`)
    instead of holding it in memory, for runs whose series outgrow memory."""

    every: int = 1
    stream: bool = False

    def __post_init__(self) -> None:
        _int_range("output.every", self.every, 1, MAX_STEPS)
        if not isinstance(self.stream, bool):
            raise ConfigError("output.stream", self.stream, "must be true or false")


@dataclass(frozen=True)
class Model:
    """A whole deployment problem: the chain, its discretization, the solver and the output.

    ``beam_theory``: ``"timoshenko"``, ``"euler-bernoulli"`` or ``"rigid"``.
    ``gravity_m_s2``: in-plane gravity (the paper's chain lies in the horizontal plane: 0).
    ``rayleigh_mass_1_s`` / ``rayleigh_stiffness_s``: structural damping of the elastic
    coordinates, ``C = a M_ee + b K_ee`` per link (0 = the paper's undamped links).
    ``reduction = "modes"``: each flexible link's elastic DOFs are replaced by its lowest
    ``modes_per_link`` clamped-free modes (with its tip mass and tip rotary inertia), a
    component-mode reduction of the same finite-element model; ``"none"``: the full model.
    ``geometric_stiffening``: a link's bending feels the axial force of its own acceleration
    field (centrifugal tension when it spins; docs/theory.md §Geometric stiffening).
    ``cable_loops``: closed cable loops tying pairs of joints (:class:`CableLoop`).
    ``base``: a free-floating body carrying joint 1 (:class:`Base`); None: joint 1 is fixed
    to the ground.
    """

    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    beam_theory: str = "timoshenko"
    mesh: Mesh = field(default_factory=Mesh)
    solver: Solver = field(default_factory=Solver)
    output: Output = field(default_factory=Output)
    gravity_m_s2: tuple[float, float] = (0.0, 0.0)
    rayleigh_mass_1_s: float = 0.0
    rayleigh_stiffness_s: float = 0.0
    reduction: str = "none"
    modes_per_link: int = 4
    geometric_stiffening: bool = False
    cable_loops: tuple[CableLoop, ...] = ()
    base: Base | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "links", tuple(self.links))
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "cable_loops", tuple(self.cable_loops))
        if len(self.links) < 1:
            raise ConfigError("links", len(self.links), "at least one [[links]] table is required",
                              shown="0 tables")
        if len(self.joints) != len(self.links):
            raise ConfigError("joints", len(self.joints),
                              f"there must be one [[joints]] table per link ({_count(len(self.links), 'link')})",
                              shown=_count(len(self.joints), "table"))
        _choice("model.beam_theory", self.beam_theory, BEAM_THEORIES)
        object.__setattr__(self, "gravity_m_s2", _finite_pair("model.gravity_m_s2", self.gravity_m_s2, "[gx, gy]"))
        _nonneg("model.rayleigh_mass_1_s", self.rayleigh_mass_1_s)
        _nonneg("model.rayleigh_stiffness_s", self.rayleigh_stiffness_s)
        _as_floats(self, "rayleigh_mass_1_s", "rayleigh_stiffness_s")
        _choice("model.reduction", self.reduction, REDUCTIONS)
        _int_range("model.modes_per_link", self.modes_per_link, 1, 10000)
        if self.reduction == "modes" and self.beam_theory != "rigid":
            n_dof = self.mesh.elastic_dofs_per_link(self.beam_theory)
            if self.modes_per_link + 2 > n_dof:
                allowed = (f"must be at most {n_dof - 2}" if n_dof > 2 else
                           "cannot be met (use more mesh.elements_per_link)")
                raise ConfigError("model.modes_per_link", self.modes_per_link,
                                  f"{allowed}: the mesh has {n_dof} elastic DOFs per link and the "
                                  "reduced basis adds two static tip shapes")
        if not isinstance(self.geometric_stiffening, bool):
            raise ConfigError("model.geometric_stiffening", self.geometric_stiffening, "must be true or false")
        for loop in self.cable_loops:
            for x in loop.joints:
                if not 1 <= x <= len(self.joints):
                    raise ConfigError(f"{loop.name}.joints", list(loop.joints),
                                      f"joint {x} does not exist: joints are numbered 1 to {len(self.joints)}")
        for j in self.joints:
            if j.drive_times_s is not None and j.drive_times_s[-1] < self.solver.t_end_s:
                raise ConfigError(f"{j.name}.drive_times_s", list(j.drive_times_s),
                                  f"must cover the run: its last time {j.drive_times_s[-1]:g} s is before "
                                  f"solver.t_end_s = {self.solver.t_end_s:g} s")

    @property
    def n_links(self) -> int:
        return len(self.links)

    def unused_options(self) -> list[str]:
        """One line for each option set away from its default that has no effect on this model
        (for example Rayleigh damping of rigid links, ``rho_inf`` with Newmark's rule)."""
        notes = []
        defaults = {f.name: f.default for f in fields(Model) if f.default is not MISSING_FIELD}
        rigid = self.beam_theory == "rigid"
        if rigid:
            for key in ("rayleigh_mass_1_s", "rayleigh_stiffness_s"):
                if getattr(self, key) != 0.0:
                    notes.append(f"model.{key} = {getattr(self, key)} has no effect: rigid links have no "
                                 "elastic coordinates to damp")
            if self.reduction != "none":
                notes.append(f'model.reduction = "{self.reduction}" has no effect: rigid links have no elastic '
                             "coordinates to reduce")
            if self.mesh != Mesh():
                notes.append("[mesh] has no effect: rigid links are not discretized")
        else:
            if self.beam_theory == "euler-bernoulli":
                for key in ("element_order", "shear_integration"):
                    if getattr(self.mesh, key) != getattr(Mesh(), key):
                        notes.append(f"mesh.{key} = {getattr(self.mesh, key)!r} has no effect: Euler-Bernoulli "
                                     "links use cubic Hermite elements")
            if self.reduction == "none" and self.modes_per_link != defaults["modes_per_link"]:
                notes.append(f"model.modes_per_link = {self.modes_per_link} has no effect without "
                             'model.reduction = "modes"')
        if self.solver.scheme == "newmark" and self.solver.rho_inf != Solver().rho_inf:
            notes.append(f'solver.rho_inf = {self.solver.rho_inf} has no effect with solver.scheme = "newmark" '
                         '(it sets the damping of "generalized-alpha")')
        if all(j.lock_angle_deg is None for j in self.joints):
            if self.solver.stop_at_lock:
                notes.append("solver.stop_at_lock = true has no effect: no joint has a lock_angle_deg")
            if self.solver.lock_tol_rad != Solver().lock_tol_rad:
                notes.append(f"solver.lock_tol_rad = {self.solver.lock_tol_rad} has no effect: no joint has "
                             "a lock_angle_deg")
        return notes

    def replace(self, **changes: Any) -> Model:
        """A copy with some top-level fields changed (validated again)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        kw.update(changes)
        return Model(**kw)
