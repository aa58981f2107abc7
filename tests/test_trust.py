"""Results a user can trust and reuse: a verdict on every run, one run per directory,
streamed and in-memory results used alike, numbers independent of how a run is watched,
deployed modes, and time series that round-trip exactly."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import flexdeploy as fd
from flexdeploy.cli import main
from flexdeploy.modes import deployed, modes
from reference import euler_bernoulli_cantilever_frequencies

# a coarse model that is still resolved: cheap runs through the latch
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]


def _summary(d):
    return json.loads((d / "summary.json").read_text())


# ----------------------------------------------------------------- verdict
def test_a_run_that_blows_up_fails_with_exit_1_and_keeps_its_files(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--set", "solver.dt_s=0.05", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "energy balance residual" in err[0] and "solver.max_energy_residual_ratio = 0.1" in err[0]
    s = _summary(out)
    assert s["status"] == "failed"
    assert any("max_energy_residual_ratio" in r for r in s["status_reasons"])
    assert (out / "timeseries.csv").is_file() and (out / "results.nc").is_file()


def test_gravity_beyond_the_small_deflection_bound_fails(tmp_path, capsys):
    out = tmp_path / "g"
    assert main(["run", "--quiet", "--set", "model.gravity_m_s2=[0,-9.81]", "--set", "solver.t_end_s=0.85",
                 "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "tip deflection of link" in err and "solver.max_tip_deflection_ratio = 0.25" in err
    assert _summary(out)["status"] == "failed"


def test_the_tip_deflection_limit_is_a_solver_key():
    m, _ = fd.load_model(overrides=[*QUICK, "solver.max_tip_deflection_ratio=0.05"])
    r = fd.simulate(m)  # the benchmark's phase-2 tips reach 11 % of the link
    assert r.summary["status"] == "failed"
    assert "link 2" in r.summary["status_reasons"][0] and "0.05" in r.summary["status_reasons"][0]
    with pytest.raises(fd.ConfigError, match="max_tip_deflection_ratio"):
        fd.load_model(overrides=["solver.max_tip_deflection_ratio=0"])


def test_the_benchmark_is_ok_and_a_coarse_step_warns_with_advice_for_its_scheme():
    r = fd.simulate(fd.load_model(overrides=["solver.t_end_s=3.2"])[0])
    assert (r.summary["status"], r.summary["status_reasons"], r.summary["warnings"]) == ("ok", [], [])
    nm = fd.simulate(fd.load_model(overrides=["solver.dt_s=1e-2"])[0]).summary
    assert nm["status"] == "warning"
    assert "reduce solver.dt_s" in nm["status_reasons"][0] and "generalized-alpha" not in nm["status_reasons"][0]
    ga = fd.simulate(fd.load_model(overrides=["solver.dt_s=1e-2",
                                              'solver.scheme="generalized-alpha"', "solver.rho_inf=0.5"])[0]).summary
    assert ga["status"] != "ok" and "rho_inf" in ga["status_reasons"][0]


def test_newton_iteration_cap_is_named_as_the_cause(capsys, tmp_path):
    assert main(["run", "--quiet", "--set", "solver.newton_max_iter=1", "--set", "solver.max_step_cuts=1",
                 "--out", str(tmp_path / "n")]) == 1
    err = capsys.readouterr().err
    assert "solver.newton_max_iter = 1" in err and "too large" not in err
    assert not (tmp_path / "n").exists()


def test_compile_time_is_reported_apart_from_the_run():
    r = fd.simulate(fd.load_model(overrides=QUICK)[0])
    assert r.summary["backend"] == "numba"
    assert r.summary["compile_s"] >= 0.0 and r.summary["wall_s"] > 0.0
    n = fd.simulate(fd.load_model(overrides=[*QUICK, "model.beam_theory=rigid"])[0], backend="numpy")
    assert (n.summary["backend"], n.summary["compile_s"]) == ("numpy", 0.0)
    with pytest.raises(ValueError, match="backend"):
        fd.simulate(fd.load_model(overrides=QUICK)[0], backend="cuda")


# ------------------------------------------------------- one run per directory
def test_a_reused_directory_holds_only_the_new_run(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--quiet", *sum((["--set", o] for o in QUICK), []), "--out", str(out)]) == 0
    (out / "deploy.gif").write_bytes(b"stale")
    assert main(["run", "--quiet", *sum((["--set", o] for o in QUICK), []), "--set", "output.stream=true",
                 "--set", "mesh.elements_per_link=2", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "events.csv", "q.npy", "qd.npy",
                                                    "summary.json", "timeseries.csv"]
    r = fd.load(out)
    assert r.q.shape == (r.t.size, _summary(out)["n_dof"])


def test_a_directory_that_is_not_a_result_is_never_touched(tmp_path, capsys):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    assert main(["run", "--quiet", "--out", str(other)]) == 2
    assert "not a flexdeploy result directory" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    res = tmp_path / "res"
    assert main(["run", "--quiet", *sum((["--set", o] for o in QUICK), []), "--out", str(res)]) == 0
    (res / "notes.txt").write_text("keep")
    before = sorted(p.name for p in res.iterdir())
    assert main(["run", "--quiet", "--out", str(res)]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert sorted(p.name for p in res.iterdir()) == before


def test_load_refuses_files_of_two_runs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    fd.simulate(fd.load_model(overrides=QUICK)[0]).write(a)
    fd.simulate(fd.load_model(overrides=[*QUICK, "solver.t_end_s=3.0"])[0]).write(b)
    (a / "results.nc").write_bytes((b / "results.nc").read_bytes())
    with pytest.raises(fd.ConfigError, match="another run"):
        fd.load(a)


# ------------------------------------------------- streamed results alike
def test_streamed_results_animate_and_give_modes_at_a_time(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["run", "--quiet", *sum((["--set", o] for o in QUICK), []), "--set", "output.stream=true",
                 "--out", str(out)]) == 0
    assert not (out / "results.nc").exists()
    assert main(["modes", "--at-time", "3.1", str(out), "--json"]) == 0
    streamed = json.loads(capsys.readouterr().out)["frequencies_hz"]
    mem = tmp_path / "m"
    assert main(["run", "--quiet", *sum((["--set", o] for o in QUICK), []), "--out", str(mem)]) == 0
    assert main(["modes", "--at-time", "3.1", str(mem), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frequencies_hz"] == streamed
    assert main(["animate", str(out), "--out", str(tmp_path / "s.gif"), "--fps", "2"]) == 0
    assert (tmp_path / "s.gif").stat().st_size > 0


# ------------------------------------------- numbers independent of watching
def test_progress_bar_and_chunks_change_no_number(tmp_path, monkeypatch):
    """Progress bar or not, and the compiled loop's call boundaries: the same files."""
    from flexdeploy.compiled import stepper

    model = fd.load_model(overrides=["solver.t_end_s=3.2"])[0]
    runs = {"quiet": fd.simulate(model), "bar": fd.simulate(model, progress=True)}
    monkeypatch.setattr(stepper, "ROWS_PER_CALL", 37)
    monkeypatch.setattr(stepper.Stepper.__init__, "__defaults__", (37,))
    runs["small buffers"] = fd.simulate(model)
    files = {}
    for name, r in runs.items():
        r.write(tmp_path / name.replace(" ", "_"))
        files[name] = {f: (tmp_path / name.replace(" ", "_") / f).read_bytes()
                       for f in ("timeseries.csv", "events.csv", "results.nc")}
    assert runs["bar"].summary["newton_iterations"] == runs["quiet"].summary["newton_iterations"]
    assert files["bar"] == files["quiet"]
    assert files["small buffers"] == files["quiet"]


# ------------------------------------------------------------ deployed modes
def test_deployed_modes_of_a_folded_chain_are_those_of_the_straight_cantilever():
    """Two equal Euler-Bernoulli links folded flat, latched straight and clamped: the
    clamped-free beam of twice the length with the tip mass (characteristic equation)."""
    m, _ = fd.load_model(overrides=["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=12",
                                    "links.*.tip_mass_kg=0", "links.2.tip_mass_kg=0.05",
                                    "joints.*.rotary_inertia_kg_m2=0", "links.2.length_m=1.0064",
                                    "links.2.thickness_m=4.4519e-3"])
    q, latched = deployed(m)
    assert latched == (2,) and q[1] == 0.0
    f = modes(m, q, "all", 4).frequencies_hz
    lk = m.links[0]
    ref = euler_bernoulli_cantilever_frequencies(2 * lk.length_m, lk.EI, lk.rhoA, m_tip=0.05, n_modes=4)
    assert np.allclose(f, ref, rtol=1e-4)
    stowed = modes(m, None, "all", 4).frequencies_hz
    assert not np.allclose(stowed, ref, rtol=1e-2)


def test_deployed_rigid_chain_turns_as_one_body_on_the_root_spring(capsys):
    ov = ["model.beam_theory=rigid", "joints.*.rotary_inertia_kg_m2=0", "links.*.tip_rotary_inertia_kg_m2=0"]
    assert main(["modes", "--deployed", "--json", *sum((["--set", o] for o in ov), [])]) == 0
    f = json.loads(capsys.readouterr().out)["frequencies_hz"]
    m, _ = fd.load_model(overrides=ov)
    l1, l2 = (lk.length_m for lk in m.links)
    a, b = m.links
    inertia = (a.rhoA * l1**3 / 3 + a.rhoI * l1 + a.tip_mass_kg * l1**2
               + b.rhoA * l2 * (l2**2 / 12 + (l1 + l2 / 2) ** 2) + b.rhoI * l2 + b.tip_mass_kg * (l1 + l2) ** 2)
    k1 = m.joints[0].spring_stiffness_nm_per_rad
    assert f == pytest.approx([math.sqrt(k1 / inertia) / (2 * math.pi)], rel=1e-10)


# ---------------------------------------------------------------- round trip
def test_time_series_round_trip_exactly(tmp_path):
    r = fd.simulate(fd.load_model(overrides=QUICK)[0])
    r.write(tmp_path / "r")
    back = fd.load(tmp_path / "r")
    for k, v in r.columns.items():
        assert np.array_equal(back[k], v, equal_nan=True), k
    assert back["phase"].dtype.kind == "i"
    t_lock = r.events[0]["t_s"]
    ds = back.to_dataset().swap_dims({"row": "t_s"})
    assert ds.sel(t_s=t_lock)["phase"].values.tolist() == [1, 2]
