"""System level: rigid model against an independent ODE solution, energy conservation at
second order, the stiff limit, the dissipative scheme, and failure reporting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import paper
from flexdeploy import SimulationError, simulate
from reference import paper_params, rigid_two_link


def _rigid(sense2, torque_model, dt, *extra):
    return paper('model.beam_theory="rigid"', f"joints.2.sense={sense2}", f'joints.*.torque_model="{torque_model}"',
                 "joints.1.torque_nm=3.825e-2", "joints.2.torque_nm=0.0225",
                 f"solver.dt_s={dt}", "solver.stop_at_lock=true", "solver.t_end_s=4", *extra)


@pytest.mark.parametrize("sense2", [-1, 1])
def test_rigid_two_link_matches_independent_lagrange_solution(sense2):
    """Constant opposing torques, against the closed-form Lagrange equations of
    tests/reference.py: the lock time converges at second order in dt to it."""
    ref = rigid_two_link(paper_params(sense=(1, sense2), torque_model="constant"), 4.0)
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        ev = simulate(_rigid(sense2, "constant", dt)).events[0]
        errs.append(abs(ev["t_s"] - ref["t_event"]))
        assert ev["theta_1_deg"] == pytest.approx(math.degrees(ref["theta_event"][0]), abs=1e-3)
        assert ev["omega_before_2_deg_s"] == pytest.approx(math.degrees(ref["omega_event"][1]), abs=5e-4)
    assert errs[-1] < 5e-7
    slope = np.polyfit(np.log([1e-3, 5e-4, 2.5e-4]), np.log(errs), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.15)


def test_rigid_friction_matches_coulomb_friction_solved_exactly():
    """``torque_model = "friction"`` (Dahl's model, default presliding angle) on the rigid
    benchmark (the Z-fold) against exact Coulomb friction solved with events at every
    reversal and sticking instant (tests/reference_mechanisms.py): no joint reverses, the
    bristles stay saturated from the start, and the lock times agree to the integration
    error (2e-6 s) at every dt."""
    import reference_mechanisms as rm

    exact = rm.simulate(rm.paper_mechanism(coulomb_friction=True), 4.0, stop_at_first_lock=True)
    assert not any(e.kind == "reverse" for e in exact.events)
    for dt in (1e-3, 2.5e-4):
        t = simulate(_rigid(-1, "friction", dt)).events[0]["t_s"]
        assert abs(t - exact.lock_time(2)) < 2e-6, (dt, t)


def test_dahl_friction_tends_to_coulomb_friction_where_a_joint_reverses():
    """The same-sense fold: joint 1 reverses before the lock, and Dahl's bristle takes its
    presliding angle to reverse the friction torque that Coulomb's law flips at once. The
    lock time tends to exact Coulomb friction's as the presliding angle shrinks, as its
    square root (the angle the bristle needs, turned at the joint's rate, which itself grows
    as the time since the reversal), the same at both steps: slope fitted, the offset at the
    default angle about 1e-4 s (docs/theory.md §Friction)."""
    import reference_mechanisms as rm

    exact = rm.simulate(rm.paper_mechanism(coulomb_friction=True).with_joint(1, sense=1), 4.0,
                        stop_at_first_lock=True)
    assert any(e.kind == "reverse" for e in exact.events)
    angles = np.array([2.5e-4, 5e-4, 1e-3])
    for dt in (1e-3, 2.5e-4):
        offsets = [abs(simulate(_rigid(1, "friction", dt, f"joints.*.friction_presliding_deg={a}")).events[0]["t_s"]
                       - exact.lock_time(2)) for a in angles]
        assert np.polyfit(np.log(angles), np.log(offsets), 1)[0] == pytest.approx(0.5, abs=0.05), offsets
        assert offsets[-1] < 1.1e-4, offsets


def test_rigid_trajectory_matches_reference_at_all_times():
    ref = rigid_two_link(paper_params(sense=(1, -1), torque_model="constant"), 2.5, event_theta2_zero=False,
                         t_eval=np.linspace(0, 2.5, 11))
    r = simulate(_rigid(-1, "constant", 5e-4, "solver.t_end_s=2.5", "output.every=500"))
    assert np.allclose(r.t, ref["t"], atol=1e-12)
    assert np.allclose(r["theta_1_deg"], np.degrees(ref["theta"][0]), atol=1e-5)
    assert np.allclose(r["theta_2_deg"], np.degrees(ref["theta"][1]), atol=1e-5)
    assert np.allclose(r["omega_2_deg_s"], np.degrees(ref["omega"][1]), atol=1e-3)


def _free_vibration(theory, dt, newton_stop="increment"):
    # links 1000 x softer than aluminium: the bending modes are resolved by every step
    # tried, which is where the asymptotic order shows (with the paper's stiff links the
    # error is smaller still but irregular in dt: unresolved modes, omega dt >> 1)
    return paper(f'model.beam_theory="{theory}"', "joints.*.torque_nm=0", f"solver.dt_s={dt}",
                 "solver.t_end_s=0.4", "mesh.elements_per_link=2", "mesh.element_order=2",
                 "links.*.youngs_modulus_pa=7e7", f'solver.newton_stop="{newton_stop}"')


@pytest.mark.parametrize("theory, newton_stop", [("rigid", "increment"), ("timoshenko", "increment"),
                                                 ("euler-bernoulli", "increment"), ("timoshenko", "estimate")])
def test_energy_is_conserved_at_second_order_without_torques(theory, newton_stop):
    """The energy residual of a free vibration falls at second order in dt, also with the
    Newton iteration stopped on its error estimate (``solver.newton_stop = "estimate"``)."""
    dts = np.array([4e-3, 2e-3, 1e-3, 5e-4])
    errs = []
    for dt in dts:
        r = simulate(_free_vibration(theory, dt, newton_stop))
        assert r.summary["energy_residual_final_j"] == pytest.approx(r["energy_residual_j"][-1])
        assert np.all(r["work_torque_j"] == 0.0)
        errs.append(r.summary["energy_residual_max_j"])
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.1), errs
    e_total = r["energy_spring_j"][0]
    assert errs[-1] < 1e-4 * e_total


def test_very_stiff_flexible_model_tends_to_the_rigid_one():
    rigid = simulate(paper('model.beam_theory="rigid"', "solver.stop_at_lock=true", "solver.t_end_s=3.2"))
    t_r = rigid.events[0]["t_s"]
    gaps = []
    for factor in (1e2, 1e4):
        flex = simulate(paper(f"links.*.youngs_modulus_pa={0.7e11 * factor}", "mesh.elements_per_link=2",
                              "solver.stop_at_lock=true", "solver.t_end_s=3.2",
                              'solver.scheme="generalized-alpha"'))
        gaps.append(abs(flex.events[0]["t_s"] - t_r))
    assert gaps[1] < 2e-4
    assert gaps[1] < gaps[0]


def test_generalized_alpha_is_second_order_and_damps_the_ringing():
    ref = rigid_two_link(paper_params(sense=(1, -1), torque_model="constant"), 4.0)
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        m = _rigid(-1, "constant", dt, 'solver.scheme="generalized-alpha"', "solver.rho_inf=0.6")
        errs.append(abs(simulate(m).events[0]["t_s"] - ref["t_event"]))
    slope = np.polyfit(np.log([1e-3, 5e-4, 2.5e-4]), np.log(errs), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.15)
    # the joint-2 rate of the flexible model rings (it is measured from the deformed tip of
    # link 1); numerical dissipation removes the unresolved part of that ringing
    base = ("mesh.elements_per_link=2", "solver.t_end_s=0.3")
    nm = simulate(paper(*base))
    ga = simulate(paper(*base, 'solver.scheme="generalized-alpha"', "solver.rho_inf=0.5"))
    late = nm.t > 0.2
    ring_nm = np.std(np.diff(nm["omega_2_deg_s"][late]))
    ring_ga = np.std(np.diff(ga["omega_2_deg_s"][late]))
    assert ring_ga < 0.1 * ring_nm


def test_newton_failure_stops_with_a_clear_message():
    m = paper("mesh.elements_per_link=2", "solver.newton_max_iter=1", "solver.max_step_cuts=1",
              "solver.newton_rtol=1e-16", "solver.newton_atol=1e-300")
    with pytest.raises(SimulationError) as info:
        simulate(m)
    msg = str(info.value)
    assert "t = 0.000000 s" in msg and "residual" in msg and "solver.dt_s" in msg


def test_update_formulas_compiled_and_interpreted_are_the_same():
    """The update formulas of the scheme (integrate.newmark), compiled (the numba backend)
    and run by the interpreter (the numpy backend): the same numbers bit for bit, on random
    states with two coordinates locked, for Newmark and generalized-alpha."""
    from flexdeploy.integrate import GeneralizedAlpha, newmark

    rng = np.random.default_rng(4)
    nq = 9
    perm = np.array([k for k in range(nq) if k not in (1, 4)], dtype=np.int64)
    for rho in (None, 0.6):
        c = GeneralizedAlpha.from_rho_inf(rho)
        sq, sqd, sqdd, saux = (rng.normal(size=nq) for _ in range(4))
        h = 1e-3
        outs = []
        for f in (newmark.newmark_predictor, newmark.newmark_predictor.py_func):
            outs.append(f(sq, sqd, sqdd, saux, h, c.beta, c.gamma, c.alpha_m, perm, np.empty(perm.size),
                          np.empty(nq), np.empty(nq)))
        for a, b in zip(*outs):
            assert np.array_equal(a, b)
        xf = outs[0][0] + rng.normal(0, 1e-6, perm.size)
        states = []
        for f in (newmark.state_from_free, newmark.state_from_free.py_func):
            q, qd, qdd, aux = sq.copy(), np.zeros(nq), np.zeros(nq), np.zeros(nq)
            f(xf, perm, outs[0][1], outs[0][2], sqdd, saux, h, c.beta, c.gamma, c.alpha_m, c.alpha_f, q, qd, qdd, aux)
            states.append((q, qd, qdd, aux))
        for a, b in zip(*states):
            assert np.array_equal(a, b)
        assert states[0][0][1] == sq[1] and states[0][1][1] == 0.0
        assert newmark.newton_weights(h, c.beta, c.gamma, c.alpha_m, c.alpha_f) == \
            newmark.newton_weights.py_func(h, c.beta, c.gamma, c.alpha_m, c.alpha_f)

