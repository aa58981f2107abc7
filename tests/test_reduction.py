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


def _arrays(fe):
    """Every array of a LinkFE (its grams' and its full discretization's too), by name."""
    out = {}
    for name, v in vars(fe).items():
        if isinstance(v, np.ndarray):
            out[name] = v
        elif name == "grams" and v is not None:
            out.update({f"grams.{k}": g for k, g in v._asdict().items()})
        elif name == "full" and v is not None:
            out.update({f"full.{k}": g for k, g in _arrays(v).items()})
    return out


def test_kept_links_are_the_same_numbers_shared_read_only():
    from flexdeploy.elements.kept import link_fe

    model = paper('model.reduction="modes"', "model.modes_per_link=3")
    lk = model.links[1]
    anew = modal_reduction(discretize(lk, "timoshenko", model.mesh), 3, lk.tip_rotary_inertia_kg_m2)
    kept = link_fe(lk, "timoshenko", model.mesh, 3)
    assert link_fe(lk, "timoshenko", model.mesh, 3) is kept  # the second model's link is the first's
    assert link_fe(lk, "timoshenko", model.mesh, None) is kept.full
    a, b = _arrays(anew), _arrays(kept)
    assert a.keys() == b.keys() and "basis" in b and "full.K" in b and "grams.mass" in b
    for name in a:
        assert np.array_equal(a[name], b[name]), name  # bit for bit
        assert not b[name].flags.writeable, name
    with pytest.raises(ValueError, match="read-only"):
        kept.K[0, 0] = 1.0
    # another link, mesh or mode count is another entry
    assert link_fe(model.links[0], "timoshenko", model.mesh, 3) is not kept
    assert link_fe(lk, "timoshenko", paper("mesh.elements_per_link=4").mesh, 3) is not kept
    assert link_fe(lk, "timoshenko", model.mesh, 4).n_dof == 6
    assert link_fe(lk, "rigid", model.mesh, 3) is link_fe(lk, "rigid", model.mesh)  # nothing to reduce
    # a link's name (for messages only) is not part of the key: identical panels share one entry
    import dataclasses

    assert link_fe(dataclasses.replace(lk, name="links[7]"), "timoshenko", model.mesh, 3) is kept


def test_chains_of_equal_links_share_them_and_run_the_same():
    import dataclasses

    overrides = (*BASE, 'model.reduction="modes"', "model.modes_per_link=2", "solver.t_end_s=0.5")
    first = paper(*overrides)
    other = dataclasses.replace(first, joints=(dataclasses.replace(first.joints[0], torque_nm=-0.03),
                                               *first.joints[1:]))
    a, b = Chain(first), Chain(other)
    assert all(x is y for x, y in zip(a.fe, b.fe))
    from flexdeploy.elements import kept

    kept.forget()
    anew = simulate(first)  # its links built anew
    again = simulate(first)  # its links kept
    for name in ("tip_w_1_m", "tip_w_2_m", "theta_2_deg", "energy_residual_j"):
        assert np.array_equal(anew[name], again[name]), name
    assert anew.summary["run_id"] == again.summary["run_id"]


def test_kept_links_are_bounded_least_recently_used_first_out(monkeypatch):
    import dataclasses

    from flexdeploy.elements import kept

    monkeypatch.setattr(kept, "KEPT", 2)
    kept.forget()
    model = paper()
    a, b, c = (dataclasses.replace(model.links[0], length_m=x) for x in (0.5, 0.6, 0.7))
    fa = kept.link_fe(a, "euler-bernoulli", model.mesh)
    fb = kept.link_fe(b, "euler-bernoulli", model.mesh)
    assert kept.link_fe(a, "euler-bernoulli", model.mesh) is fa  # a used last: b goes first
    kept.link_fe(c, "euler-bernoulli", model.mesh)
    assert len(kept._KEPT) == 2
    assert kept.link_fe(a, "euler-bernoulli", model.mesh) is fa
    again = kept.link_fe(b, "euler-bernoulli", model.mesh)
    assert again is not fb and np.array_equal(again.K, fb.K)  # built again, the same numbers
    kept.forget()
