"""Component-mode reduction: an exact change of basis when complete, converging when truncated."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import eigh

from conftest import paper
from flexdeploy import Chain, ConfigError, simulate
from flexdeploy.analysis import vibration
from flexdeploy.elements import clamped_free_modes, discretize, modal_reduction

BASE = ("mesh.elements_per_link=2", "mesh.element_order=3", "solver.t_end_s=4.0")


def _numbers(r):
    ev = r.events[0]
    win = (r.t > ev["t_s"]) & (r.t <= ev["t_s"] + 1.0)
    return ev["t_s"], vibration(r.t[win], r["tip_w_1_m"][win]).amplitude


def test_complete_basis_reproduces_the_full_model():
    full = simulate(paper(*BASE))
    n_dof = Chain(full.model).fe[0].n_dof
    red = simulate(paper(*BASE, 'model.reduction="modes"', f"model.modes_per_link={n_dof - 2}"))
    assert red.events[0]["t_s"] == pytest.approx(full.events[0]["t_s"], abs=1e-9)
    assert np.allclose(red["tip_w_1_m"], full["tip_w_1_m"], rtol=0, atol=1e-7 * np.abs(full["tip_w_1_m"]).max())


def test_truncated_basis_converges_to_the_full_model():
    t_full, a_full = _numbers(simulate(paper(*BASE)))
    errs_t, errs_a = [], []
    for n in (1, 4, 8):
        t, a = _numbers(simulate(paper(*BASE, 'model.reduction="modes"', f"model.modes_per_link={n}")))
        errs_t.append(abs(t - t_full))
        errs_a.append(abs(a - a_full) / a_full)
    assert errs_a[-1] < 1e-3 and errs_t[-1] < 1e-4
    assert errs_a[-1] < errs_a[0]


def test_reduced_link_frequencies_bound_the_full_ones_from_above():
    lk = paper().links[0]
    fe = discretize(lk, "timoshenko", paper().mesh)
    # the full model's lowest frequencies from M phi = mu K phi (mu = 1 / omega^2): its
    # largest eigenvalues are resolved to round-off, while eigh(K, M) resolves omega_1 only
    # to about eps (omega_max / omega_1)^2 of itself (1e-7 here, a shear mode at 2.2e6
    # rad/s), which is more than the Rayleigh-Ritz margin checked
    mu = eigh(fe.mass_matrix(), fe.K, eigvals_only=True)[::-1]
    w_full = 1.0 / np.sqrt(mu)
    assert np.allclose(w_full, clamped_free_modes(fe)[0][:w_full.size], rtol=1e-6)
    red = modal_reduction(fe, 4)
    w2 = eigh(red.K, red.mass_matrix(), eigvals_only=True)
    w_red = np.sqrt(w2)
    assert np.all(w_red[:4] >= w_full[:4] * (1 - 1e-9))  # Rayleigh-Ritz
    assert w_red[0] == pytest.approx(w_full[0], rel=1e-6)  # the basis contains that mode


def test_too_many_modes_is_an_input_error():
    with pytest.raises(ConfigError, match="modes_per_link"):
        Chain(paper(*BASE, 'model.reduction="modes"', "model.modes_per_link=40"))
