"""Latch events: exact location, momentum balance, energy and angular momentum, any order."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import aluminium_link, chain_model, paper
from flexdeploy import Chain, Joint, Model, Solver, simulate
from reference import paper_params, rigid_two_link_lock_rates


def _check_lock_physics(result, rel_h=1e-10):
    ch = Chain(result.model)
    n = ch.n_links
    for ev in result.events:
        j = ev["joint"]
        assert ev["kind"] == "lock"
        assert ev[f"omega_after_{j}_deg_s"] == 0.0
        assert abs(ev["lock_error_rad"]) <= result.model.solver.lock_tol_rad
        assert ev["energy_lost_j"] >= 0.0
        assert ev["kinetic_before_j"] - ev["kinetic_after_j"] == pytest.approx(
            ev["energy_lost_j"], abs=1e-10 * ev["kinetic_before_j"])
        root_free = not any(e["joint"] == 1 and e["t_s"] <= ev["t_s"] for e in result.events)
        if j >= 2 and root_free:
            assert ev["angular_momentum_after_nms"] == pytest.approx(ev["angular_momentum_before_nms"], rel=rel_h)
        # the locked joint stays on its lock angle with zero rate afterwards
        after = result.t > ev["t_s"]
        lock = result.model.joints[j - 1].lock_angle_deg
        assert np.allclose(result[f"theta_{j}_deg"][after], lock, atol=1e-12)
        assert np.all(result[f"omega_{j}_deg_s"][after] == 0.0)
    assert len({e["joint"] for e in result.events}) == len(result.events)  # each joint once
    # phase = 1 + number of locks so far
    for k, ev in enumerate(result.events):
        assert np.all(result["phase"][result.t > ev["t_s"]] >= k + 2)
    assert n == len(result.model.joints)


@pytest.mark.parametrize("theory", ["rigid", "timoshenko", "euler-bernoulli"])
def test_paper_case_lock_conserves_angular_momentum_and_accounts_energy(theory):
    r = simulate(paper(f'model.beam_theory="{theory}"', "mesh.elements_per_link=2", "mesh.element_order=2",
                       "solver.t_end_s=3.4"))
    assert [e["joint"] for e in r.events] == [2]
    _check_lock_physics(r)
    # the balance kinetic + strain + spring - work + lost stays constant to the integrator's error
    e_scale = r["energy_spring_j"][0]
    assert r.summary["energy_residual_max_j"] < 2e-3 * e_scale
    assert r["energy_lost_j"][-1] == pytest.approx(r.events[0]["energy_lost_j"])


def test_energy_lost_equals_half_dqd_M_dqd():
    r = simulate(paper('model.beam_theory="rigid"', "solver.t_end_s=3.0"))
    ev = r.events[0]
    ch = Chain(r.model)
    k = int(np.flatnonzero(r.t == ev["t_s"])[0])  # the pre-lock row
    q = r.q[k]
    dv = r.qd[k + 1] - r.qd[k]
    assert 0.5 * dv @ ch.mass_matrix(q) @ dv == pytest.approx(ev["energy_lost_j"], rel=1e-12)


def test_rigid_post_lock_rate_matches_closed_form_momentum_balance():
    r = simulate(paper('model.beam_theory="rigid"', "solver.t_end_s=3.0"))
    ev = r.events[0]
    p = paper_params(sense=(1, -1))
    w_after = rigid_two_link_lock_rates(p, [math.radians(ev["theta_1_deg"]), 0.0],
                                        [math.radians(ev["omega_before_1_deg_s"]),
                                         math.radians(ev["omega_before_2_deg_s"])])
    assert ev["omega_after_1_deg_s"] == pytest.approx(math.degrees(w_after[0]), rel=1e-12)


def test_lock_time_converges_at_second_order_with_dt():
    """Rigid and a flexible model whose modes every step resolves (soft links): the lock
    time converges at the integrator's order and dt -> dt/2 moves it by far less than dt."""
    for extra in (['model.beam_theory="rigid"'],
                  ['model.beam_theory="euler-bernoulli"', "mesh.elements_per_link=1",
                   "links.*.youngs_modulus_pa=7e8"]):
        dts = np.array([2e-3, 1e-3, 5e-4, 2.5e-4])
        ts = np.array([simulate(paper(*extra, f"solver.dt_s={dt}", "solver.stop_at_lock=true",
                                      "solver.t_end_s=4")).events[0]["t_s"] for dt in dts])
        d = np.abs(np.diff(ts))
        assert np.all(d < 0.15 * dts[1:])
        rates = np.log2(d[:-1] / d[1:])
        assert np.all(rates > 1.7), (extra, ts, rates)


@pytest.mark.parametrize("n_links", [3, 4])
@pytest.mark.parametrize("theory", ["rigid", "timoshenko"])
def test_chains_lock_in_sequence_from_the_tip(n_links, theory):
    # (flexible: a step that resolves the motion after the latches; at dt 2e-3 the undamped
    # Newmark rule goes energy-unstable on this chain's stiff modes there)
    r = simulate(chain_model(n_links, theory=theory, t_end=2.5, dt=2e-3 if theory == "rigid" else 5e-4))
    assert r.summary["status"] == "ok", r.summary["status_reasons"]
    assert [e["joint"] for e in r.events] == list(range(n_links, 1, -1))
    _check_lock_physics(r, rel_h=1e-9)
    assert r["phase"][-1] == n_links


@pytest.mark.parametrize("theory", ["rigid", "timoshenko"])
def test_locks_out_of_order(theory):
    # (flexible: a step that resolves the motion after the first latch)
    m = chain_model(3, theory=theory, t_end=4.0) if theory == "rigid" else \
        chain_model(3, theory=theory, t_end=5.0, dt=5e-4)
    js = list(m.joints)
    js[1] = replace(js[1], spring_stiffness_nm_per_rad=0.3)  # the middle hinge is much stronger
    js[2] = replace(js[2], spring_stiffness_nm_per_rad=0.02)
    r = simulate(m.replace(joints=tuple(js)))
    assert [e["joint"] for e in r.events] == [2, 3]
    _check_lock_physics(r)


def test_root_hinge_stop_and_fully_locked_structure():
    m = chain_model(2, theory="rigid", t_end=2.0)
    js = list(m.joints)
    js[0] = replace(js[0], lock_angle_deg=90.0)
    r = simulate(m.replace(joints=tuple(js)))
    assert [e["joint"] for e in r.events] == [1, 2]
    _check_lock_physics(r)
    assert r["theta_1_deg"][-1] == 90.0 and r["omega_1_deg_s"][-1] == 0.0
    # a joint-1 stop takes angular momentum out through the ground: it is not conserved
    ev1 = r.events[0]
    assert abs(ev1["angular_momentum_after_nms"]) < abs(ev1["angular_momentum_before_nms"])


def test_flexible_structure_rings_as_a_cantilever_after_all_locks():
    m = chain_model(2, theory="euler-bernoulli", t_end=2.0)
    r = simulate(m)
    assert r["phase"][-1] == 2
    after = r.t > r.events[-1]["t_s"]
    assert np.ptp(r["tip_w_2_m"][after]) > 0  # it vibrates
    _check_lock_physics(r)


def _pendulum(lock_deg, dt=1e-3):
    """One rigid link on a spring: from 0 deg at rest it swings to exactly 2*theta0 = 60 deg."""
    link = aluminium_link(length=0.5)
    j = Joint(spring_stiffness_nm_per_rad=0.05, pre_rotation_deg=30.0, lock_angle_deg=lock_deg)
    return Model(links=(link,), joints=(j,), beam_theory="rigid", solver=Solver(dt_s=dt, t_end_s=6.0))


def test_stop_just_beyond_the_turning_point_never_locks():
    r = simulate(_pendulum(60.0 + 1e-6))
    assert r.events == []
    assert r["theta_1_deg"].max() == pytest.approx(60.0, abs=1e-4)  # sampled at the steps


def test_stop_at_the_turning_point_does_not_chatter():
    r = simulate(_pendulum(60.0))
    assert len(r.events) <= 1
    for ev in r.events:  # if it engages at all, it does so once, at (almost) zero rate
        assert abs(ev["omega_before_1_deg_s"]) < 0.05
        assert ev["energy_lost_j"] < 1e-9


def test_two_stops_within_one_step_are_taken_in_time_order():
    m = chain_model(3, theory="rigid", dt=0.05, t_end=2.0)  # a very long step
    r = simulate(m)
    assert [e["joint"] for e in r.events] == [3, 2]
    assert r.events[0]["t_s"] < r.events[1]["t_s"]
    _check_lock_physics(r)


@pytest.mark.parametrize("theory", ["rigid", "euler-bernoulli"])
def test_steps_return_to_the_grid_after_a_lock(theory):
    """A lock splits the step it falls in, and the run goes back onto the grid t_k = k dt:
    without step cuts it takes exactly the grid's steps plus one per lock."""
    model = paper(f'model.beam_theory="{theory}"', "mesh.elements_per_link=2", "solver.t_end_s=3.2")
    for backend in ("numba", "numpy"):
        r = simulate(model, backend=backend)
        s = r.summary
        assert s["step_cuts"] == 0 and len(r.events) == 1
        assert s["steps"] == model.solver.n_steps_nominal + 1, (backend, s["steps"])
        on_grid = r.t[np.isclose(r.t % model.solver.dt_s, 0.0, atol=1e-9) |
                      np.isclose(r.t % model.solver.dt_s, model.solver.dt_s, atol=1e-9)]
        assert len(on_grid) == len(r.t) - 2  # every row but the two at the lock instant
