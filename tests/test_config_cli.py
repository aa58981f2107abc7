"""Configuration, overrides, result files and the command line (exit codes, no partial output)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexdeploy import column_names, load, load_model, model_from_dict, model_to_dict, simulate
from flexdeploy.cli import main
from flexdeploy.config import preset_dict

# a coarse model that is still resolved (1-element linear Timoshenko links blow up after the latch)
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]


def test_embedded_default_is_the_natural_paper_configuration():
    m, title = load_model()
    assert "Table 1" in title
    assert [j.sense for j in m.joints] == [1, -1]
    assert [j.initial_angle_deg for j in m.joints] == [0.0, -180.0]
    assert [j.torque_nm for j in m.joints] == [-3.825e-2, -0.0225]  # opposing the motion
    assert m.joints[0].lock_angle_deg is None and m.joints[1].lock_angle_deg == 0.0
    assert m.links[0].area == pytest.approx(1.7808e-4, rel=1e-4)
    assert m.links[0].inertia == pytest.approx(2.9411e-10, rel=1e-4)
    assert m.links[1].inertia == pytest.approx(2.9117e-10, rel=1e-4)
    assert m.mesh.elements_per_link == 8 and m.mesh.element_order == 3


def test_resolved_config_round_trips():
    m, _ = load_model(overrides=["links.2.thickness_m=9e-3", "joints.*.torque_nm=0", 'model.beam_theory="rigid"'])
    again = model_from_dict(model_to_dict(m))
    assert again == m
    assert m.links[1].thickness_m == 9e-3 and all(j.torque_nm == 0 for j in m.joints)


BAD_OVERRIDES = [
    ("links.1.length_m=-1", "links[1].length_m"),
    ("links.2.length_m=0", "links[2].length_m"),
    ("links.1.density_kg_m3=nan", "links[1].density_kg_m3"),
    ("links.1.youngs_modulus_pa=inf", "links[1].youngs_modulus_pa"),
    ('links.1.thickness_m="thick"', "links[1].thickness_m"),
    ("links.1.tip_mass_kg=-0.1", "links[1].tip_mass_kg"),
    ("links.1.poisson_ratio=0.7", "links[1].poisson_ratio"),
    ("links.1.lenght_m=1", 'did you mean "length_m"'),
    ("joints.1.sense=2", "joints[1].sense"),
    ("joints.2.rotary_inertia_kg_m2=-1e-3", "joints[2].rotary_inertia_kg_m2"),
    ('joints.1.torque_model="viscous"', "joints[1].torque_model"),
    ("joints.2.initial_angle_deg=10", "joints[2].initial_angle_deg"),
    ("joints.2.initial_angle_deg=0", "joints[2].initial_angle_deg"),
    ("joints.3.sense=1", "links index must be from 1 to 2".replace("links", "joints")),
    ("mesh.element_order=4", "mesh.element_order"),
    ("mesh.elements_per_link=0", "mesh.elements_per_link"),
    ("mesh.elements_per_link=2.5", "mesh.elements_per_link"),
    ("solver.dt_s=0", "solver.dt_s"),
    ("solver.dt_s=-1e-3", "solver.dt_s"),
    ("solver.t_end_s=nan", "solver.t_end_s"),
    ('solver.scheme="rk4"', "solver.scheme"),
    ("solver.rho_inf=1.5", "solver.rho_inf"),
    ("solver.dt_s=10", "solver.dt_s"),
    ("output.every=0", "output.every"),
    ('model.beam_theory="kirchhoff"', "model.beam_theory"),
    ("model.gravity_m_s2=[1]", "model.gravity_m_s2"),
    ("model.dampin=1", "unknown"),
    ("solver", "--set"),
]


@pytest.mark.parametrize("override,needle", BAD_OVERRIDES)
def test_bad_overrides_exit_2_with_one_line_and_write_nothing(override, needle, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", "--out", str(out), "--set", override, "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def _write(tmp_path, text):
    p = tmp_path / f"c{len(list(tmp_path.glob('c*.toml')))}.toml"
    p.write_text(text)
    return p


def test_bad_files(tmp_path, capsys):
    good = (Path(__file__).parents[1] / "src/flexdeploy/benchmarks/paper_natural.toml").read_text()
    cases = [
        (tmp_path / "missing.toml", "file not found"),
        (_write(tmp_path, "this is = = not toml"), "not valid TOML"),
        (_write(tmp_path, good.replace("[[joints]]\nsense = -1", "[[joint]]\nsense = -1")), "joint"),
        (_write(tmp_path, good + "\n[[joints]]\nsense = 1\n"), "one [[joints]] table per link"),
        (_write(tmp_path, good.replace("length_m = 0.945\n", "")), "links[2].length_m"),
        (_write(tmp_path, good.replace("width_m = 0.04\nthickness_m = 4.4370e-3", "area_m2 = 1e-4")),
         "inertia_m4"),
    ]
    for path, needle in cases:
        code = main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert code == 2, path
        assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_unwritable_output(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["run", "--out", str(f), "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err


def test_run_writes_every_file_and_load_reads_them(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["run", "--out", str(out), *sum((["--set", s] for s in QUICK), [])]) == 0
    text = capsys.readouterr().out
    assert "joint 2 lock" in text and "max |tip w|" in text
    for name in ("timeseries.csv", "events.csv", "summary.json", "config.toml", "results.nc"):
        assert (out / name).is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header == column_names(load(out).model)
    ev_header = (out / "events.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "joint", "kind", "theta_deg", "omega_before_1_deg_s", "omega_after_2_deg_s",
                "kinetic_before_j", "kinetic_after_j", "energy_lost_j", "latch_angular_impulse_nms",
                "angular_momentum_before_nms", "angular_momentum_after_nms"):
        assert col in ev_header
    summary = json.loads((out / "summary.json").read_text())
    for key in ("events", "max_abs_tip_deflection_m", "steps", "newton_iterations", "wall_s", "version",
                "energy_residual_max_j"):
        assert key in summary
    res = load(out)
    assert res.to_dataframe().shape[1] == len(header)
    ds = res.to_dataset()
    assert ds["theta_1_deg"].attrs["units"] == "deg" and "config_toml" in ds.attrs
    assert res.q.shape[0] == res.t.size
    # the resolved config repeats the run exactly
    out2 = tmp_path / "again"
    assert main(["run", str(out / "config.toml"), "--out", str(out2), "--quiet"]) == 0
    again = load(out2)
    assert np.array_equal(again["theta_1_deg"], res["theta_1_deg"])


def test_api_matches_cli(tmp_path):
    m, _ = load_model(overrides=QUICK)
    r = simulate(m)
    assert main(["run", "--out", str(tmp_path / "x"), "--quiet", *sum((["--set", s] for s in QUICK), [])]) == 0
    f = load(tmp_path / "x")
    assert np.allclose(f["theta_2_deg"], r["theta_2_deg"], rtol=1e-11, atol=1e-9)
    assert f.events[0]["t_s"] == pytest.approx(r.events[0]["t_s"], rel=1e-14)


def test_simulation_failure_exit_1_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["run", "--out", str(out), "--quiet", "--set", "solver.newton_max_iter=1",
                 "--set", "solver.max_step_cuts=0", "--set", "solver.newton_rtol=1e-16",
                 "--set", "solver.newton_atol=1e-300", "--set", "mesh.elements_per_link=1"])
    err = capsys.readouterr().err
    assert code == 1 and "simulation failed" in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_console_script_runs_as_a_process(tmp_path):
    cmd = [sys.executable, "-m", "flexdeploy.cli", "run", "--out", str(tmp_path / "p"), "--set", "solver.dt_s=-1"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "flexdeploy: error: solver.dt_s = -1: must be a finite number > 0"


def test_console_entry_exits_with_the_code_of_main_and_freezes_the_collector(monkeypatch, tmp_path, capsys):
    """``entry`` (the console script) exits with ``main``'s code after ``gc.freeze()``,
    which spares the interpreter's last collections over numba's objects (0.4-0.5 s of a
    cold run); ``main`` alone leaves the collector as it was."""
    import gc

    from flexdeploy.cli import entry

    gc.unfreeze()
    assert main(["run", "--out", str(tmp_path / "a"), "--set", "solver.dt_s=-1"]) == 2
    assert gc.get_freeze_count() == 0
    monkeypatch.setattr(sys, "argv", ["flexdeploy", "run", "--out", str(tmp_path / "b"), "--set", "solver.dt_s=-1"])
    try:
        with pytest.raises(SystemExit) as exc:
            entry()
        assert exc.value.code == 2 and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    assert "solver.dt_s = -1" in capsys.readouterr().err


def test_presets_exist():
    assert preset_dict("paper-natural")["mesh"]["element_order"] == 3


def test_a_missing_required_key_says_missing(tmp_path, capsys):
    good = (Path(__file__).parents[1] / "src/flexdeploy/benchmarks/paper_natural.toml").read_text()
    p = _write(tmp_path, good.replace("youngs_modulus_pa = 0.7e11\n", "", 1))
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "flexdeploy: error: links[1].youngs_modulus_pa is missing: it is required (a finite number > 0)"


def test_an_unknown_key_shows_its_value_and_the_nearest_key(capsys):
    assert main(["run", "--out", "unused", "--quiet", "--set", "links.1.lenght_m=1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == 'flexdeploy: error: links[1].lenght_m = 1.5: unknown key; did you mean "length_m"?'


def test_help_is_plain_text_and_run_has_a_description(capsys):
    for argv in (["--help"], ["run", "--help"], ["modes", "--help"], ["plot", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = capsys.readouterr().out
        assert "``" not in text, argv
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    assert "Simulate a deployment" in text and "summary.json" in text


def test_options_without_effect_are_noted_once_and_rigid_runs_print_no_tip_deflection(tmp_path, capsys):
    m = load_model(overrides=['model.beam_theory="rigid"', "model.rayleigh_mass_1_s=0.5",
                              "solver.rho_inf=0.5", "mesh.elements_per_link=2"])[0]
    notes = m.unused_options()
    assert [n.split(" ")[0] for n in notes] == ["model.rayleigh_mass_1_s", "[mesh]", "solver.rho_inf"]
    assert load_model()[0].unused_options() == []  # the benchmark sets nothing in vain
    flexible = load_model(overrides=QUICK + ['model.beam_theory="euler-bernoulli"', "mesh.element_order=1",
                                            "model.modes_per_link=3"])[0]
    assert [n.split(" ")[0] for n in flexible.unused_options()] == ["mesh.element_order", "model.modes_per_link"]
    out = tmp_path / "rigid"
    assert main(["run", "--out", str(out), "--set", 'model.beam_theory="rigid"', "--set", "model.rayleigh_mass_1_s=0.5",
                 "--set", "solver.t_end_s=0.5"]) == 0
    cap = capsys.readouterr()
    assert cap.out.count("note: model.rayleigh_mass_1_s = 0.5 has no effect: rigid links") == 1
    assert "max |tip w|" not in cap.out and "energy balance residual" in cap.out
    assert json.loads((out / "summary.json").read_text())["notes"] == [
        "model.rayleigh_mass_1_s = 0.5 has no effect: rigid links have no elastic coordinates to damp"]


def test_validated_numbers_are_floats():
    """A TOML integer (of any size) reaches the numerical code as a float."""
    m = load_model(overrides=["links.1.length_m=1", "links.1.density_kg_m3=2700", "joints.1.torque_nm=0",
                              "solver.t_end_s=3", "model.rayleigh_mass_1_s=0"])[0]
    values = (m.links[0].length_m, m.links[0].density_kg_m3, m.joints[0].torque_nm, m.solver.t_end_s,
              m.rayleigh_mass_1_s)
    assert all(type(v) is float for v in values)
    assert type(load_model(overrides=["links.1.length_m=" + "1" + "0" * 30])[0].links[0].length_m) is float


def test_a_singular_numerical_solution_exits_1_with_one_line(tmp_path, capsys):
    """Valid one by one, extreme together (30-digit lengths on a one-element mesh): the mass
    matrix is singular to working precision; exit 1 and a diagnosis, not a traceback."""
    out = tmp_path / "o"
    code = main(["run", "--out", str(out), "--quiet", "--set", "links.*.length_m=1e30", "--set", "solver.t_end_s=0.05",
                 "--set", "mesh.elements_per_link=1", "--set", "mesh.element_order=1"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1 and "simulation failed" in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())
