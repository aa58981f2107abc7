"""System matrices against finite differences of the inertia force and of the Lagrangian."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import aluminium_link
from flexdeploy import Chain, Joint, Mesh, Model


def _model(theory, order=2, gravity=(0.0, 0.0), damping=(0.0, 0.0), torque_model="friction"):
    links = (aluminium_link(length=1.0, tip_mass=1.2, tip_rotary_inertia_kg_m2=2e-3),
             aluminium_link(length=0.9, tip_mass=0.3),
             aluminium_link(length=0.7, thickness=8e-3, tip_mass=0.2))
    latch = dict(lock_angle_deg=120.0, latch="compliant", latch_stiffness_nm_per_rad=40.0,
                 latch_damping_nms_per_rad=0.3, latch_backlash_deg=1.0)
    joints = tuple(Joint(sense=s, rotary_inertia_kg_m2=1e-3, spring_stiffness_nm_per_rad=0.08,
                         pre_rotation_deg=100.0, torque_nm=0.03, torque_model=torque_model,
                         friction_presliding_deg=5.0 if torque_model == "friction" else None,
                         damping_nms_per_rad=0.05, **(latch if i == 1 else {}))
                   for i, s in enumerate((1, -1, 1)))
    return Model(links=links, joints=joints, beam_theory=theory, mesh=Mesh(2, order),
                 gravity_m_s2=gravity, rayleigh_mass_1_s=damping[0], rayleigh_stiffness_s=damping[1])


def _state(ch, seed):
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.normal(size=(3, ch.n_q))
    q[: ch.n_links] *= 2.0
    q[ch.n_links:] *= 0.05
    return q, qd, qdd


def _jac(f, x, h=1e-6):
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = h
        cols.append((f(x + dx) - f(x - dx)) / (2 * h))
    return np.array(cols).T


THEORIES = [("timoshenko", 1), ("timoshenko", 3), ("euler-bernoulli", 3), ("rigid", 1)]


@pytest.mark.parametrize("theory,order", THEORIES)
def test_inertia_tangents_match_finite_differences(theory, order):
    ch = Chain(_model(theory, order, gravity=(0.4, -9.81)))
    for seed in (0, 1):
        q, qd, qdd = _state(ch, seed)
        Q, M, Ct, Kt = ch.inertia_tangents(q, qd, qdd)
        assert np.allclose(Q, ch.inertia_force(q, qd, qdd), rtol=0, atol=1e-13 * np.abs(Q).max())
        for A, f, x in ((M, lambda z: ch.inertia_force(q, qd, z), qdd),
                        (Ct, lambda z: ch.inertia_force(q, z, qdd), qd),
                        (Kt, lambda z: ch.inertia_force(z, qd, qdd), q)):
            A_fd = _jac(f, x)
            assert np.abs(A - A_fd).max() <= 1e-7 * np.abs(A_fd).max()


@pytest.mark.parametrize("theory,order", THEORIES)
def test_mass_matrix_and_inertia_force_follow_from_the_lagrangian(theory, order):
    """M = d2T/dqd2 and Q(q, qd, 0) = d/dt(dT/dqd) - dT/dq + dV_g/dq, all by differences of
    the kinetic energy computed from point velocities."""
    ch = Chain(_model(theory, order, gravity=(0.4, -9.81)))
    q, qd, qdd = _state(ch, 2)
    M = ch.mass_matrix(q)
    # T is quadratic in qd: a unit-step second difference is exact
    n = ch.n_q
    H = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            ea, eb = np.eye(n)[a], np.eye(n)[b]
            H[a, b] = (ch.kinetic_energy(q, ea + eb) - ch.kinetic_energy(q, ea)
                             - ch.kinetic_energy(q, eb))
    assert np.abs(H - M).max() <= 1e-12 * np.abs(M).max()
    assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0
    eps = 1e-6
    dpdt = (ch.mass_matrix(q + eps * qd) @ qd - ch.mass_matrix(q - eps * qd) @ qd) / (2 * eps)
    dTdq = _jac(lambda z: np.array([ch.kinetic_energy(z, qd)]), q).ravel()
    dVg = _jac(lambda z: np.array([ch.gravity_energy(z)]), q).ravel()
    Q_lag = dpdt - dTdq + dVg + M @ qdd
    Q = ch.inertia_force(q, qd, qdd)
    assert np.abs(Q - Q_lag).max() <= 1e-7 * np.abs(Q).max()


@pytest.mark.parametrize("theory,order", THEORIES)
def test_newton_matrix_of_the_full_residual(theory, order):
    """Every term, the joints' laws included: Dahl friction from a loaded bristle, hinge
    dampers, and joint 2's compliant latch engaged (at the stop, beyond its play)."""
    ch = Chain(_model(theory, order, gravity=(0.0, -3.0), damping=(0.3, 1e-3)))
    q, qd, qdd = _state(ch, 5)
    q[ch.n_links:] *= 1e-3  # realistic deflections keep the elastic force, and FD round-off, small
    q[1] = np.radians(123.0)  # joint 2 at its stop (lock angle 120 deg)
    ch.joint_state.engaged[1] = True
    ch.joint_state.friction[:] = [0.01, -0.02, 0.0]
    R, A, M = ch.residual_and_tangent(q, qd, qdd, 1.0, 2.0e3, 4.0e6)  # Newmark's weights, h = 1e-3
    assert np.allclose(R, ch.residual(q, qd, qdd), rtol=0, atol=1e-12 * np.abs(R).max())
    parts = []
    # R is affine in qdd: a large difference step is exact there and free of round-off
    for k, (f, x, h) in enumerate(((lambda z: ch.residual(z, qd, qdd), q, 1e-6),
                                   (lambda z: ch.residual(q, z, qdd), qd, 1e-6),
                                   (lambda z: ch.residual(q, qd, z), qdd, 1.0))):
        w = np.zeros(3)
        w[k] = 1.0
        Ak = ch.residual_and_tangent(q, qd, qdd, *w)[1]
        Ak_fd = _jac(f, x, h)
        assert np.abs(Ak - Ak_fd).max() <= 1e-7 * np.abs(Ak_fd).max()
        parts.append(Ak)
    combo = parts[0] + 2.0e3 * parts[1] + 4.0e6 * parts[2]
    assert np.abs(A - combo).max() <= 1e-13 * np.abs(combo).max()


def test_angular_momentum_is_the_momentum_conjugate_to_joint_1():
    for sense in (1, -1):
        m = _model("timoshenko", 2)
        m = m.replace(joints=(Joint(sense=sense, rotary_inertia_kg_m2=1e-3),) + m.joints[1:])
        ch = Chain(m)
        q, qd, _ = _state(ch, 7)
        p1 = (ch.mass_matrix(q) @ qd)[0]
        assert ch.angular_momentum(q, qd) == pytest.approx(sense * p1, rel=1e-12)


def test_kinematics_tip_positions_and_rigid_geometry():
    ch = Chain(_model("rigid"))
    q = np.array([0.3, 0.5, -0.2])
    tips = ch.tip_positions(q)
    b = np.cumsum(ch.sense * q)
    L = [lk.length_m for lk in ch.model.links]
    expect = np.cumsum([[L[i] * np.cos(b[i]), L[i] * np.sin(b[i])] for i in range(3)], axis=0)
    assert np.allclose(tips, expect, atol=1e-14)
