"""The error catalogue: bad input of every kind exits 2 with one line naming the field and the
value, no traceback, and nothing written. (More override cases: tests/test_config_cli.py.)

Each case is ``(argv, field, value)``; in ``argv`` the placeholders ``{W}`` (a scratch
directory holding bad files and result directories) and ``{O}`` (an output path inside it)
are filled in. The whole scratch tree is compared before and after: nothing may appear.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flexdeploy import load_model, simulate
from flexdeploy.cli import main

# a coarse model that is still resolved (1-element linear Timoshenko links blow up after the latch)
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]
GOOD = (Path(__file__).parents[1] / "src/flexdeploy/benchmarks/paper_natural.toml").read_text()


def _second_joint_removed(text: str) -> str:
    i = text.index("[[joints]]", text.index("[[joints]]") + 1)
    return text[:i] + text[text.index("[mesh]"):]


FILES = {
    "nonutf.toml": b"\xff\xfe title = 1",
    "empty.toml": b"",
    "links_not_tables.toml": b"links = 3\njoints = 3\n",
    "typo_section.toml": (GOOD + "\n[sovler]\n").encode(),
    "typo_mesh_key.toml": GOOD.replace("elements_per_link = 8", "elements_per_lnk = 8").encode(),
    "one_joint.toml": _second_joint_removed(GOOD).encode(),
    "string_length.toml": GOOD.replace("length_m = 1.0064", 'length_m = "1.0064"').encode(),
    "no_links.toml": b"links = []\njoints = []\n",
    "links_table.toml": GOOD.replace("[[links]]", "[links.a]", 1).replace("[[links]]", "[links.b]", 1).encode(),
}
# a top-level key must come before the tables; drop the [solver] table
_NO_SOLVER = GOOD[: GOOD.index("[solver]")] + GOOD[GOOD.index("[output]"):]
FILES["solver_not_table.toml"] = ("solver = 5\n" + _NO_SOLVER).encode()
FILES["links_not_tables_items.toml"] = b"links = [1, 2]\njoints = [1, 2]\n"
FILES["huge_int.toml"] = GOOD.replace("length_m = 1.0064", "length_m = 1" + "0" * 5000).encode()
FILES["no_modulus.toml"] = GOOD.replace("youngs_modulus_pa = 0.7e11\n", "", 1).encode()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    w = tmp_path_factory.mktemp("world")
    for name, data in FILES.items():
        (w / name).write_bytes(data)
    (w / "a_dir.toml").mkdir()
    (w / "afile").write_text("x")
    (w / "empty_dir").mkdir()
    model, title = load_model(overrides=QUICK)
    r = simulate(model)
    r.title = title
    r.write(w / "res")
    for variant in ("res_nonc", "res_badcsv", "res_badcfg", "res_badnc", "res_nosummary"):
        shutil.copytree(w / "res", w / variant)
    (w / "res_nonc" / "results.nc").unlink()
    with open(w / "res_badcsv" / "timeseries.csv", "a") as f:
        f.write("garbage,1,2\n")
    cfg = w / "res_badcfg" / "config.toml"
    cfg.write_text(cfg.read_text().replace("elements_per_link = 1", "elements_per_link = 0"))
    (w / "res_badnc" / "results.nc").write_text("not netcdf")
    (w / "res_nosummary" / "summary.json").unlink()
    return w


RUN = ["run", "--out", "{O}", "--quiet"]

CASES = [
    # --set overrides: wrong type, out of range, non-finite, unknown keys, bad paths
    (RUN + ["--set", "links.1.shear_coefficient=0"], "links[1].shear_coefficient", "0"),
    (RUN + ["--set", "links.2.width_m=true"], "links[2].width_m", "True"),
    (RUN + ["--set", "links.1.area_m2=1e-4"], "links[1].inertia_m4", "is missing"),
    (RUN + ["--set", "links.1.shear_modulus_pa=2e10"], "links[1].shear_modulus_pa", "20000000000.0"),
    (RUN + ["--set", "links.1.tip_rotary_inertia_kg_m2=-1"], "links[1].tip_rotary_inertia_kg_m2", "-1"),
    (RUN + ["--set", "links.1.length_m=1e400"], "links[1].length_m", "inf"),
    (RUN + ["--set", "links.1.length_m=1e308"], "links[1].length_m", "1e+308"),
    (RUN + ["--set", "links.2.thickness_m=1e-110"], "links[2].thickness_m", "1e-110"),
    (RUN + ["--set", "links.1.youngs_modulus_pa=1e305"], "links[1].youngs_modulus_pa", "1e+305"),
    (RUN + ["--set", "links.*.thickness_m={a=1}"], "links[1].thickness_m", "{'a': 1}"),
    (RUN + ["--set", "joints.1.sense=0"], "joints[1].sense", "0"),
    (RUN + ["--set", "joints.2.sense=true"], "joints[2].sense", "True"),
    (RUN + ["--set", "joints.1.spring_stiffness_nm_per_rad=-0.1"], "joints[1].spring_stiffness_nm_per_rad", "-0.1"),
    (RUN + ["--set", "joints.1.pre_rotation_deg=inf"], "joints[1].pre_rotation_deg", "inf"),
    (RUN + ["--set", "joints.2.torque_nm=nan"], "joints[2].torque_nm", "nan"),
    (RUN + ["--set", "joints.1.torque_model=friction"], "joints[1].torque_nm", "-0.03825"),
    (RUN + ["--set", 'joints.2.lock_angle_deg="zero"'], "joints[2].lock_angle_deg", "'zero'"),
    # hinge laws (docs/theory.md §Hinge laws)
    (RUN + ["--set", 'joints.2.latch="compliant"'], "joints[2].latch_stiffness_nm_per_rad", "is missing"),
    (RUN + ["--set", "joints.1.latch_backlash_deg=1"], "joints[1].latch_backlash_deg", "1"),
    (RUN + ["--set", 'joints.1.latch="compliant"'], "joints[1].latch", "'compliant'"),
    (RUN + ["--set", 'joints.2.latch="elastic"'], "joints[2].latch", "'elastic'"),
    (RUN + ["--set", "joints.2.latch_stiffness_nm_per_rad=50"], "joints[2].latch_stiffness_nm_per_rad", "50"),
    (RUN + ["--set", 'joints.2.latch="compliant"', "--set", "joints.2.latch_stiffness_nm_per_rad=50",
            "--set", "joints.2.latch_damping_nms_per_rad=-0.1"], "joints[2].latch_damping_nms_per_rad", "-0.1"),
    (RUN + ["--set", "joints.1.damping_nms_per_rad=-1"], "joints[1].damping_nms_per_rad", "-1"),
    # driven joints (docs/theory.md §Driven joints)
    (RUN + ["--set", 'joints.1.drive="motor"'], "joints[1].drive", "'motor'"),
    (RUN + ["--set", 'joints.1.drive="prescribed"'], "joints[1].drive", "drive_profile"),
    (RUN + ["--set", "joints.1.drive_ramp_s=2"], "joints[1].drive_ramp_s", "this joint is free"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", 'joints.1.drive_profile="spin-up"', "--set",
            "joints.1.drive_rate_deg_s=20", "--set", "joints.1.drive_ramp_s=0"], "joints[1].drive_ramp_s", "0"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", 'joints.1.drive_profile="spin-up"', "--set",
            "joints.1.drive_rate_deg_s=20", "--set", "joints.1.drive_ramp_s=-1"], "joints[1].drive_ramp_s", "-1"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", "joints.1.drive_times_s=[0, 0.5, 0.4]", "--set",
            "joints.1.drive_angles_deg=[0, 10, 20]"], "joints[1].drive_times_s", "increase strictly"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", "joints.1.drive_times_s=[0.1, 0.5]", "--set",
            "joints.1.drive_angles_deg=[0, 10]"], "joints[1].drive_times_s", "start at 0"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", "joints.1.drive_times_s=[0, 0.5]", "--set",
            "joints.1.drive_angles_deg=[0, 10, 20]"], "joints[1].drive_angles_deg", "as many entries"),
    (RUN + ["--set", 'joints.1.drive="prescribed"', "--set", "joints.1.drive_times_s=[0, 0.5]", "--set",
            "joints.1.drive_angles_deg=[0, 10]", "--set", "joints.1.drive_ramp_s=1"], "joints[1].drive_times_s",
     "not both"),
    (RUN + ["--set", "joints.1.friction_presliding_deg=0.01"], "joints[1].friction_presliding_deg", "0.01"),
    (RUN + ["--set", "joints.2.lock_angle_deg=nan"], "joints[2].lock_angle_deg", "nan"),
    (RUN + ["--set", "joints.1.initial_rate_deg_s=[1,2]"], "joints[1].initial_rate_deg_s", "[1, 2]"),
    (RUN + ["--set", "joints.*.spring_stifness_nm_per_rad=1"], 'did you mean "spring_stiffness_nm_per_rad"',
     "spring_stifness_nm_per_rad"),
    (RUN + ["--set", "links.0.length_m=1"], "--set", "links.0.length_m=1"),
    (RUN + ["--set", "links.x.length_m=1"], "--set", "links.x.length_m=1"),
    (RUN + ["--set", "links.length_m=1"], "--set", "links.length_m=1"),
    (RUN + ["--set", "foo.bar=1"], "--set", "foo.bar=1"),
    (RUN + ["--set", "mesh.shear_integration=selective"], "mesh.shear_integration", "'selective'"),
    (RUN + ["--set", 'mesh.element_order="3"'], "mesh.element_order", "'3'"),
    (RUN + ["--set", "mesh.elements_per_link=100000"], "mesh.elements_per_link", "100000"),
    (RUN + ["--set", "mesh.elements_per_link=true"], "mesh.elements_per_link", "True"),
    (RUN + ["--set", "solver.newton_max_iter=0"], "solver.newton_max_iter", "0"),
    (RUN + ["--set", "solver.max_step_cuts=100"], "solver.max_step_cuts", "100"),
    (RUN + ["--set", "solver.stop_at_lock=1"], "solver.stop_at_lock", "1"),
    (RUN + ["--set", "solver.newton_rtol=-1"], "solver.newton_rtol", "-1"),
    (RUN + ["--set", "solver.lock_tol_rad=0"], "solver.lock_tol_rad", "0"),
    (RUN + ["--set", "solver.rho_inf=-0.1"], "solver.rho_inf", "-0.1"),
    (RUN + ["--set", "solver.dt_s="], "solver.dt_s", "''"),
    (RUN + ["--set", "solver.scheme=newmark2"], "solver.scheme", "'newmark2'"),
    (RUN + ["--set", "solver.newton_matrix=sometimes"], "solver.newton_matrix", "'sometimes'"),
    (RUN + ["--set", "solver.newton_stop=early"], "solver.newton_stop", "'early'"),
    (RUN + ["--set", "output.every=1.5"], "output.every", "1.5"),
    (RUN + ["--set", "output.every=-3"], "output.every", "-3"),
    (RUN + ["--set", 'model.gravity_m_s2=[0, "down"]'], "model.gravity_m_s2", "'down'"),
    (RUN + ["--set", "model.gravity_m_s2=[0, inf]"], "model.gravity_m_s2", "inf"),
    (RUN + ["--set", "model.gravity_m_s2=9.81"], "model.gravity_m_s2", "9.81"),
    (RUN + ["--set", "model.rayleigh_mass_1_s=-1"], "model.rayleigh_mass_1_s", "-1"),
    (RUN + ["--set", "model.friction_rate_deg_s=0"], "model.friction_rate_deg_s", "0"),
    (RUN + ["--set", "model.beam_theory=Timoshenko"], "model.beam_theory", "'Timoshenko'"),
    (RUN + ["--set", "title=3"], "title", "3"),
    # found by tests/test_fuzz_input.py: values beyond the float range, digits, step counts
    (RUN + ["--set", "links.1.length_m=1" + "0" * 400], "links[1].length_m", "floating-point range"),
    (RUN + ["--set", "links.1.length_m=1" + "0" * 5000], "links.1.length_m", "more than 4300 digits"),
    (RUN + ["--set", "solver.dt_s=1e-300", "--set", "solver.t_end_s=1e-299"], "solver.dt_s", "1e-300"),
    (RUN + ["--set", "solver.dt_s=5e-324", "--set", "solver.t_end_s=1e300"], "solver.dt_s", "5e-324"),
    (RUN + ["--set", "solver.dt_s=1e-6", "--set", "solver.t_end_s=1e4"], "solver.dt_s", "1e+10 steps"),
    (RUN + ["--set", "output.every=1180591620717411303424"], "output.every", "1180591620717411303424"),
    (RUN + ["--set", "links.1.density_kg_m3=1e-300"], "links[1].density_kg_m3 = 1e-300", "outside 1e-100 to 1e+100"),
    (RUN + ["--set", "links.2.length_m=1e101"], "links[2].length_m = 1e+101", "outside 1e-100 to 1e+100"),
    (RUN + ["--set", "model.gravity_m_s2=[]"], "model.gravity_m_s2 = []", "two numbers"),
    (RUN + ["--set", "solver.dt_s=1e-3\nfoo = 2"], "solver.dt_s", "one TOML value"),
    (RUN + ["--set", "solver.dt_s=" + "[" * 100000 + "]" * 100000], "solver.dt_s", "nested too deeply"),
    (RUN + ["--set", 'model.reduction="modes"', "--set", "mesh.elements_per_link=1", "--set", "mesh.element_order=1"],
     "model.modes_per_link = 4", "2 elastic DOFs"),
    (["run", "{W}/solver_not_table.toml", "--set", "solver.dt_s=1", "--out", "{O}"], "solver = 5", "table"),
    (["run", "{W}/links_not_tables_items.toml", "--set", "links.2.length_m=1", "--out", "{O}"], "links[2] = 2",
     "must be a table"),
    (["run", "{W}/huge_int.toml", "--out", "{O}"], "CONFIG", "more than 4300 digits"),
    # messages: the value shown is the value, missing says so, did-you-mean for sections
    (RUN + ["--set", "links.1.lenght_m=1.5"], 'links[1].lenght_m = 1.5: unknown key; did you mean "length_m"', ""),
    (["run", "{W}/no_modulus.toml", "--out", "{O}"], "links[1].youngs_modulus_pa is missing", "required"),
    (RUN + ["--set", "solvr.dt_s=1e-3"], "--set", 'unknown section "solvr"; did you mean "solver"?'),
    (RUN + ["--set", "SOLVER.dt_s=1e-3"], "--set", 'did you mean "solver"?'),
    (RUN + ["--preset", "nope"], "--preset", "'nope'"),
    # files: unreadable, wrong structure, unknown keys, inconsistent counts
    (["run", "{W}/nonutf.toml", "--out", "{O}"], "CONFIG", "nonutf.toml"),
    (["run", "{W}/a_dir.toml", "--out", "{O}"], "CONFIG", "a_dir.toml"),
    (["run", "{W}/empty.toml", "--out", "{O}"], "links", "is missing"),
    (["run", "{W}/links_not_tables.toml", "--out", "{O}"], "links", "3"),
    (["run", "{W}/solver_not_table.toml", "--out", "{O}"], "solver", "5"),
    (["run", "{W}/typo_section.toml", "--out", "{O}"], "sovler = (a table): unknown section",
     'did you mean "solver"'),
    (["run", "{W}/typo_mesh_key.toml", "--out", "{O}"], "mesh.elements_per_lnk", 'did you mean "elements_per_link"'),
    (["run", "{W}/one_joint.toml", "--out", "{O}"], "joints = 1 table", "one [[joints]] table per link (2 links)"),
    (["run", "{W}/string_length.toml", "--out", "{O}"], "links[1].length_m", "'1.0064'"),
    (["run", "{W}/no_links.toml", "--out", "{O}"], "links = 0 tables", "at least one"),
    (["run", "{W}/links_table.toml", "--out", "{O}"], "links", "array of tables"),
    (["run", "{W}/typo_mesh_key.toml", "--preset", "paper-natural", "--out", "{O}"], "--preset", "paper-natural"),
    # output not writable
    (["run", "--out", "{W}/afile/sub", "--quiet"], "--out", "afile/sub"),
    # plot
    (["plot", "{W}/nowhere"], "RESULT_DIR", "nowhere"),
    (["plot", "{W}/afile"], "RESULT_DIR", "afile"),
    (["plot", "{W}/empty_dir"], "RESULT_DIR", "empty_dir"),
    (["plot", "{W}/res_nosummary", "--out", "{O}"], "RESULT_DIR", "summary.json"),
    (["plot", "{W}/res_badcsv", "--out", "{O}"], "RESULT_DIR", "res_badcsv"),
    (["plot", "{W}/res_badcfg", "--out", "{O}"], "mesh.elements_per_link", "0"),
    (["plot", "{W}/res_badnc", "--out", "{O}"], "RESULT_DIR", "res_badnc"),
    (["plot", "{W}/res", "--what", "bogus", "--out", "{O}"], "--what", "'bogus'"),
    (["plot", "{W}/res", "--format", "jpg", "--out", "{O}"], "--format", "'jpg'"),
    (["plot", "{W}/res", "--label", "a", "--label", "b", "--out", "{O}"], "--label", "a,b"),
    (["plot", "{W}/res", "--out", "{W}/afile"], "--out", "afile"),
    (["plot", "{W}/res", "--out", "{W}/afile/figs"], "--out", "afile/figs"),
    (["plot", "{W}/res", "--dpi", "0", "--out", "{O}"], "--dpi", "0"),
    (["plot", "{W}/res", "--dpi", "many", "--out", "{O}"], "--dpi", "'many'"),
    # animate
    (["animate", "{W}/res", "--out", "{O}/x.avi"], "--out", "x.avi"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--exaggerate", "-1"], "--exaggerate", "-1"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--exaggerate", "nan"], "--exaggerate", "nan"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--exaggerate", "big"], "--exaggerate", "'big'"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--fps", "0"], "--fps", "0"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--fps", "1000"], "--fps", "1000"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--fps", "ten"], "--fps", "'ten'"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--speed", "0"], "--speed", "0"),
    (["animate", "{W}/res", "--out", "{O}.gif", "--fps", "120", "--speed", "0.01"], "--fps", "120"),
    (["animate", "{W}/res_nonc", "--out", "{O}.gif"], "RESULT_DIR", "results.nc"),
    (["animate", "{W}/res", "--out", "{W}/afile/x.gif"], "--out", "afile"),
    # modes
    (["modes", "--n", "0"], "--n", "0"),
    (["modes", "--at-time", "99", "{W}/res"], "--at-time", "'99'"),
    (["modes", "--at-time", "abc", "{W}/res"], "--at-time", "'abc'"),
    (["modes", "--at-time", "nan", "{W}/res"], "--at-time", "'nan'"),
    (["modes", "{W}/typo_mesh_key.toml", "--at-time", "1", "{W}/res"], "CONFIG", "typo_mesh_key.toml"),
    (["modes", "--at-time", "1", "{W}/res", "--set", "mesh.element_order=2"], "--set", "mesh.element_order=2"),
    (["modes", "--locked", "--set", "model.beam_theory=rigid"], "modes", "nothing can vibrate"),
    (["modes", "--locked", "--at-time", "1", "{W}/res"], "--at-time", "--locked"),
    (["modes", "--at-time", "1", "{W}/res_nonc"], "RESULT_DIR", "results.nc"),
    (["modes", "--set", "mesh.element_order=9"], "mesh.element_order", "9"),
    (["modes", "--out", "{W}/afile", "--set", "mesh.elements_per_link=1"], "--out", "afile"),
    (["bogus"], "command", "'bogus'"),
]


def _tree(root: Path) -> dict[str, float]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


def _id(case) -> str:
    argv = case[0]
    return " ".join(a for a in argv if a not in ("--out", "{O}", "--quiet", "{O}.gif"))[:60]


def test_the_catalogue_is_large_enough():
    assert len(CASES) >= 30
    assert len({tuple(c[0]) for c in CASES}) == len(CASES)


@pytest.mark.parametrize("argv,field,value", CASES, ids=[_id(c) for c in CASES])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(argv, field, value, world, capsys):
    args = [a.replace("{W}", str(world)).replace("{O}", str(world / "out")) for a in argv]
    before = _tree(world)
    try:
        code = main(args)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "Warning" not in err
    assert err.startswith("flexdeploy")
    assert field in err and value in err, err
    assert cap.out == ""
    assert _tree(world) == before  # no partial output, no temporaries left behind


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can read any file")
def test_unreadable_config_file(tmp_path, capsys):
    p = tmp_path / "secret.toml"
    p.write_text(GOOD)
    p.chmod(0)
    try:
        assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    finally:
        p.chmod(0o644)
    err = capsys.readouterr().err
    assert "CONFIG" in err and "permission denied" in err and not (tmp_path / "o").exists()


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write anywhere")
def test_read_only_output_directory(tmp_path, world, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["plot", str(world / "res"), "--out", str(ro / "figs")]) == 2
    finally:
        ro.chmod(0o700)
    assert "--out" in capsys.readouterr().err and not (ro / "figs").exists()


@pytest.mark.parametrize("argv", [["plot", "{W}/res_badnc"], ["modes", "--locked", "--at-time", "1", "{W}/res"]])
def test_as_a_process_no_traceback(argv, world):
    args = [a.replace("{W}", str(world)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "flexdeploy.cli", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
