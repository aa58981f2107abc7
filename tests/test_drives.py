"""Driven joints (flexdeploy.drives): the drive torque against closed forms and the
independent solution of the rigid chain, the drive's impulse at a latch, the ledger."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import reference_mechanisms as rm
from conftest import paper
from flexdeploy import simulate

SPIN = ('joints.1.drive="prescribed"', 'joints.1.drive_profile="spin-up"')


def test_a_rigid_link_spun_up_needs_its_inertia_times_the_acceleration():
    """One rigid link with no spring, torque or gravity, spun up by the profile: the drive
    torque is ``I theta''`` with ``I`` the link's inertia about the hinge (the hinge's rotary
    inertia, the beam's ``rho A l^3 / 3 + rho I l``, the tip mass and its rotary inertia)."""
    omega, ramp = 1.5, 2.0
    m = paper('model.beam_theory="rigid"', *SPIN, f"joints.1.drive_rate_deg_s={math.degrees(omega)!r}",
              f"joints.1.drive_ramp_s={ramp}", "joints.1.spring_stiffness_nm_per_rad=0", "joints.1.torque_nm=0",
              "solver.t_end_s=3", "links.1.tip_rotary_inertia_kg_m2=2e-3")
    m = replace(m, links=m.links[:1], joints=m.joints[:1])
    r = simulate(m)
    lk, jt = m.links[0], m.joints[0]
    ell = lk.length_m
    inertia = (jt.rotary_inertia_kg_m2 + lk.rhoA * ell**3 / 3 + lk.rhoI * ell + lk.tip_mass_kg * ell**2
               + lk.tip_rotary_inertia_kg_m2)
    a = 2 * np.pi / ramp
    alpha = np.where(r.t <= ramp, omega / ramp * (1 - np.cos(a * r.t)), 0.0)
    np.testing.assert_allclose(r["drive_torque_1_nm"], inertia * alpha, atol=1e-9 * inertia * omega)
    drive = r.summary["drives"][0]
    assert drive["peak_torque_nm"] == pytest.approx(2 * inertia * omega / ramp, rel=1e-6)
    assert drive["t_peak_s"] == pytest.approx(ramp / 2, abs=m.solver.dt_s)
    assert drive["work_j"] == pytest.approx(0.5 * inertia * omega**2, rel=1e-6)
    # (the drive's work is the trapezoidal rule over each step: exact at the end of the ramp,
    # within its O(dt^2) error on the way)
    assert np.max(np.abs(r["energy_residual_j"])) < 1e-5 * np.max(r["energy_kinetic_j"])
    assert abs(r["energy_residual_j"][-1]) < 1e-12


MOTOR = ("joints.1.drive_rate_deg_s=22.918311805232928", "joints.1.drive_ramp_s=2.0",
         "joints.1.spring_stiffness_nm_per_rad=0", "joints.1.torque_nm=0")


def test_rigid_chain_driven_at_joint_1_matches_the_independent_solution():
    """The paper chain, rigid, joint 1 spun up to 0.4 rad/s over 2 s (no spring), joint 2
    free on its spring: the drive torque over the run and the latch instant against the
    independent solution (closed-form Lagrange equations, the latch located by root
    finding), converging at second order in dt; the drive's impulse at the latch and its
    work, which the ledger holds."""
    mech = rm.paper_mechanism().with_joint(0, drive=rm.SpinUpProfile(0.0, 0.4, 2.0), spring_stiffness_nm_per_rad=0.0,
                                           torque_nm=0.0)
    sol = rm.simulate(mech, 4.0)
    (lock,) = sol.events
    errs = []
    for dt in (2e-3, 1e-3, 5e-4):
        r = simulate(paper('model.beam_theory="rigid"', *SPIN, *MOTOR, f"solver.dt_s={dt}", "solver.t_end_s=4"))
        (ev,) = r.events
        errs.append(abs(ev["t_s"] - lock.t_s))
        before = r.t < ev["t_s"] - 1e-9
        tau = sol.sample(r.t[before]).drive_torque_nm[0]
        assert np.max(np.abs(r["drive_torque_1_nm"][before] - tau)) < 2e-3 * np.max(np.abs(tau))
        assert ev["drive_impulse_1_nms"] == pytest.approx(lock.impulse[0], rel=1e-3)
        assert ev["drive_work_j"] == pytest.approx(lock.drive_work_j, rel=1e-3)
        assert np.max(np.abs(r["energy_residual_j"])) < 1e-4 * np.max(r["energy_kinetic_j"])
    slope = np.polyfit(np.log([2e-3, 1e-3, 5e-4]), np.log(errs), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.15)
    assert errs[-1] < 1e-6
    peak = r.summary["drives"][0]
    t_ref = np.linspace(0.0, lock.t_s, 20001)
    tau_ref = sol.sample(t_ref).drive_torque_nm[0]
    k = int(np.argmax(np.abs(tau_ref)))
    assert peak["peak_torque_nm"] == pytest.approx(tau_ref[k], rel=1e-3)
    assert peak["t_peak_s"] == pytest.approx(t_ref[k], abs=2e-3)


def test_flexible_motor_deployment_ledger_and_drive_impulse():
    """The motor-driven deployment (flexible links): the ledger closes through the latch;
    the plastic latch stops the hinge hardware only (see
    docs/theory.md §Latch loads in mesh and step), so the drive takes no impulse there,
    unlike on the rigid chain; the latch shock reaches the drive through the structure
    instead: after the latch the drive holds the vibrating structure at its rate with a
    torque far above the rigid chain's zero."""
    r = simulate(paper(*SPIN, *MOTOR, "solver.t_end_s=3.6"))
    (ev,) = r.events
    assert abs(ev["drive_impulse_1_nms"]) < 1e-9 and abs(ev["drive_work_j"]) < 1e-9
    assert np.max(np.abs(r["energy_residual_j"])) < 2e-3 * np.max(r["energy_kinetic_j"])
    after = r.t > ev["t_s"] + 0.05
    assert np.max(np.abs(r["drive_torque_1_nm"][after])) > 0.1
