"""Modal analysis: exact cantilever frequencies (with tip mass), a rigid link on its spring, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import aluminium_link
from flexdeploy import Joint, Mesh, Model, load, load_model, simulate
from flexdeploy.cli import main
from flexdeploy.modes import linearized, modes
from reference import euler_bernoulli_cantilever_frequencies, timoshenko_cantilever_frequencies

# a coarse model that is still resolved (1-element linear Timoshenko links blow up after the latch)
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]

CANTILEVER = """
title = "clamped-free beam with a tip mass"
[model]
beam_theory = "{theory}"
[[links]]
length_m = 1.0
width_m = 0.04
thickness_m = 5e-3
density_kg_m3 = 2700.0
youngs_modulus_pa = 7e10
tip_mass_kg = 0.5
[[joints]]
spring_stiffness_nm_per_rad = 0.1
[mesh]
elements_per_link = 16
element_order = 3
"""


@pytest.mark.parametrize("theory", ["timoshenko", "euler-bernoulli"])
def test_locked_cantilever_with_tip_mass_matches_the_characteristic_equation(theory, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CANTILEVER.format(theory=theory))
    assert main(["modes", str(cfg), "--locked", "--json", "--n", "4"]) == 0
    f = np.array(json.loads(capsys.readouterr().out)["frequencies_hz"])
    lk = load_model(cfg)[0].links[0]
    if theory == "timoshenko":
        ref = timoshenko_cantilever_frequencies(lk.length_m, lk.EI, lk.kGA, lk.rhoA, lk.rhoI, m_tip=0.5, n_modes=4)
    else:
        ref = euler_bernoulli_cantilever_frequencies(lk.length_m, lk.EI, lk.rhoA, m_tip=0.5, n_modes=4)
    assert f.size == 4
    assert np.allclose(f, ref, rtol=1e-3)


def test_rigid_link_on_its_spring():
    lk = aluminium_link(length=0.8, tip_mass=0.3, tip_rotary_inertia_kg_m2=2e-3)
    k_s, J = 0.2, 1e-3
    model = Model(links=(lk,), joints=(Joint(spring_stiffness_nm_per_rad=k_s, rotary_inertia_kg_m2=J),),
                  beam_theory="rigid")
    I_root = lk.rhoA * lk.length_m**3 / 3 + lk.rhoI * lk.length_m + 0.3 * lk.length_m**2 + 2e-3 + J
    m = modes(model)
    assert m.frequencies_hz == pytest.approx([np.sqrt(k_s / I_root) / (2 * np.pi)], rel=1e-10)
    assert m.spring_share == pytest.approx([1.0])
    with pytest.raises(Exception, match="nothing can vibrate"):
        modes(model, locked="all")


def test_free_springless_joint_gives_a_zero_mode_and_shapes_are_mass_normalized():
    model = Model(links=(aluminium_link(),), joints=(Joint(),), mesh=Mesh(4, 2))
    m = modes(model, n_modes=3)
    assert m.frequencies_hz[0] == pytest.approx(0.0, abs=1e-6)
    ch, M, K, active, _ = linearized(model)
    phi = m.shapes[active]
    assert np.allclose(phi.T @ M @ phi, np.eye(3), atol=1e-8)
    # pinned-free: the flexible modes sit above the clamped-free ones
    clamped = modes(model, locked="all", n_modes=2).frequencies_hz
    assert m.frequencies_hz[1] > clamped[0]


def test_at_time_uses_the_saved_state_and_the_latched_joints(tmp_path, capsys):
    model, title = load_model(overrides=QUICK)
    r = simulate(model)
    r.title = title
    r.write(tmp_path / "res")
    t_lock = r.events[0]["t_s"]
    assert main(["modes", "--at-time", "1.0", str(tmp_path / "res"), "--json"]) == 0
    before = json.loads(capsys.readouterr().out)["frequencies_hz"]
    assert main(["modes", "--at-time", f"{t_lock + 0.1}", str(tmp_path / "res"), "--out", str(tmp_path / "m")]) == 0
    text = capsys.readouterr().out
    assert "locked joints: 2" in text and "frequency [Hz]" in text
    assert (tmp_path / "m" / "mode_shapes.png").is_file()
    csv = (tmp_path / "m" / "modes.csv").read_text().splitlines()
    assert csv[0] == "mode,frequency_hz,period_s,spring_share" and len(csv) == 1 + 5  # joint 1 + 2 x 2 elastic
    res = load(tmp_path / "res")
    row = int(np.searchsorted(res.t, 1.0, side="right") - 1)
    # (about the saved state with its rates: a moving structure's modes feel its motion)
    direct = modes(res.model, res.q[row], (), 6, rates=res.qd[row]).frequencies_hz
    assert np.allclose(before, direct, rtol=1e-12)
    at_rest = modes(res.model, res.q[row], (), 6).frequencies_hz
    assert not np.allclose(before, at_rest, rtol=1e-3)
