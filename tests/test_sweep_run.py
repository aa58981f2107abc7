"""Sweeps on Dask: a case equals the same ``flexdeploy run``, 2-worker LocalClusters, a
scheduler and worker started here on localhost (and a scheduler that cannot import
flexdeploy), ok, warning and failed cases, resume and --rerun-failed, a worker killed
mid-sweep, the same seed on 1 and 2 workers, the outputs and the plots of a sweep
directory. The faults of the cluster, the recoveries and Ctrl-C are in test_sweep_faults.py.

The cases are the paper benchmark with rigid links and short runs (milliseconds each);
the LocalClusters are few (their start and warm-up are most of the time), and every one is
closed with bounded waits, also when a test fails (``testkit.local_cluster``)."""

from __future__ import annotations

import json
import signal
import sys

import numpy as np
import pytest

import flexdeploy
from conftest import local_cluster
from flexdeploy.cli import main
from sweepkit import Processes, rows, signal_a_busy_worker, without_wall

GRID = '''title = "spring sizing"
base = "paper-natural"
set = ["model.beam_theory=rigid", "solver.t_end_s=3.2"]
mode = "grid"
[[parameters]]
key = "joints.2.spring_stiffness_nm_per_rad"
values = [0.07, 0.0768, 0.08, 0.09]
[[parameters]]
key = "joints.1.torque_nm"
values = [-0.04, -0.03]
'''

# ok, failed (a residual limit no run meets), warning (Newton's steps cut), failed
STATUS = '''title = "verdicts"
set = ["model.beam_theory=rigid", "solver.t_end_s=3.2", "solver.dt_s=2e-3"]
[[parameters]]
key = "solver.newton_max_iter"
values = [20, 1]
[[parameters]]
key = "solver.max_energy_residual_ratio"
values = [0.1, 1e-9]
'''

MC = '''title = "tolerances"
set = ["model.beam_theory=rigid", "solver.t_end_s=3.5"]
mode = "monte-carlo"
samples = 8
seed = 11
[[parameters]]
key = "joints.2.spring_stiffness_nm_per_rad"
distribution = "normal"
mean = 0.0768
std = 0.00384
[[parameters]]
key = "joints.2.pre_rotation_deg"
distribution = "uniform"
low = 58.0
high = 62.0
'''


@pytest.fixture(scope="module")
def grid_printed(tmp_path_factory):
    """The grid sweep through the CLI on a 2-worker LocalCluster, with --keep-series: its
    directory, stdout and stderr."""
    import contextlib
    import io

    d = tmp_path_factory.mktemp("grid")
    (d / "grid.toml").write_text(GRID)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["sweep", str(d / "grid.toml"), "--out", str(d / "out"), "--workers", "2", "--keep-series"])
    assert code == 0, err.getvalue()
    return d / "out", out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def grid_dir(grid_printed):
    return grid_printed[0]


@pytest.fixture(scope="module")
def client2():
    """A 2-worker LocalCluster shared by the API tests (closed with bounded waits)."""
    with local_cluster(2) as client:
        yield client


@pytest.fixture(scope="module")
def status_dir(tmp_path_factory, client2):
    """The verdicts sweep on the shared 2-worker client."""
    d = tmp_path_factory.mktemp("status")
    (d / "status.toml").write_text(STATUS)
    flexdeploy.sweep(d / "status.toml", out=d / "out", client=client2)
    return d


@pytest.fixture(scope="module")
def mc_tables(tmp_path_factory, client2):
    """The Monte Carlo sweep on 1 worker (its own LocalCluster) and on 2 (API)."""
    d = tmp_path_factory.mktemp("mc")
    (d / "mc.toml").write_text(MC)
    ds1 = flexdeploy.sweep(d / "mc.toml", out=d / "w1", workers=1)
    ds2 = flexdeploy.sweep(d / "mc.toml", out=d / "w2", client=client2)
    return d, ds1, ds2


def test_grid_outputs_columns_order_and_files(grid_dir):
    table = rows(grid_dir / "cases.csv")
    assert list(table[0]) == [
        "case", "joints.2.spring_stiffness_nm_per_rad", "joints.1.torque_nm", "status", "reason", "lock_time_2_s",
        "theta_1_final_deg", "theta_2_final_deg", "max_tip_w_1_m", "max_tip_w_2_m", "max_root_moment_1_nm",
        "max_root_moment_2_nm", "max_moment_1_nm", "max_moment_2_nm", "max_latch_torque_2_nm", "energy_lost_j",
        "energy_latch_dissipated_j", "steps", "wall_s"]
    assert [r["case"] for r in table] == [str(i) for i in range(8)]
    assert [(float(r["joints.2.spring_stiffness_nm_per_rad"]), float(r["joints.1.torque_nm"])) for r in table] == \
        [(k, t) for k in (0.07, 0.0768, 0.08, 0.09) for t in (-0.04, -0.03)]
    assert all(r["status"] == "ok" and r["reason"] == "" for r in table)
    lock = [float(table[i]["lock_time_2_s"]) for i in (0, 2, 4, 6)]
    assert lock[0] > lock[1] > lock[2] > lock[3] > 2.0  # a stiffer spring latches joint 2 sooner
    assert all(r["max_root_moment_1_nm"] == "" for r in table)  # rigid links: no root moment
    assert all(r["max_moment_1_nm"] == "" and r["max_latch_torque_2_nm"] == "" for r in table)  # nor a compliant latch
    assert all(float(r["energy_latch_dissipated_j"]) == 0.0 for r in table)
    summary = json.loads((grid_dir / "summary.json").read_text())
    assert {k: summary[k] for k in ("cases", "ok", "warning", "failed", "skipped", "workers", "complete")} == \
        {"cases": 8, "ok": 8, "warning": 0, "failed": 0, "skipped": 0, "workers": 2, "complete": True}
    assert summary["recoveries"] == 0 and summary["recovery_lines"] == []
    assert summary["wall_s"] > 0 and summary["cases_per_minute"] > 0
    assert summary["nominal"]["parameters"] == {"joints.2.spring_stiffness_nm_per_rad": 0.0768,
                                                "joints.1.torque_nm": -0.03825}
    assert (grid_dir / "sweep.toml").read_text() == GRID
    assert sorted(p.name for p in (grid_dir / "cases").iterdir()) == [f"{i:04d}" for i in range(8)]


def test_the_cli_prints_the_cluster_and_the_counts(grid_printed):
    _, printed, err = grid_printed
    assert "8 cases, 8 ok, 0 warning, 0 failed, 0 already done; 2 workers" in printed
    assert err.splitlines()[0].startswith("flexdeploy sweep: a LocalCluster: 2 workers")


def test_ok_warning_and_failed_cases_are_recorded_with_their_reasons(status_dir):
    table = rows(status_dir / "out" / "cases.csv")
    assert [r["status"] for r in table] == ["ok", "failed", "warning", "failed"]
    assert table[0]["reason"] == ""
    assert table[1]["reason"].startswith("energy balance residual") and "solver.max_energy_residual_ratio = 1e-09" \
        in table[1]["reason"]
    assert table[2]["reason"].endswith("step(s) were cut to converge Newton's method")
    assert table[3]["reason"].startswith("energy balance residual")  # failed (and its steps cut): failed
    for r in table:  # a finished run keeps its numbers whatever its verdict
        assert r["lock_time_2_s"] != "" and int(r["steps"]) >= 1601
    summary = json.loads((status_dir / "out" / "summary.json").read_text())
    assert (summary["ok"], summary["warning"], summary["failed"]) == (1, 1, 2)
    ds = flexdeploy.load_sweep(status_dir / "out")
    assert list(ds["status"].values) == ["ok", "failed", "warning", "failed"]


def test_rerun_failed_runs_the_failed_rows_again_and_keeps_the_others(status_dir, client2):
    out = status_dir / "out"
    before = rows(out / "cases.csv")
    flexdeploy.sweep(status_dir / "status.toml", out=out, client=client2)  # nothing to run
    assert json.loads((out / "summary.json").read_text())["skipped"] == 4
    flexdeploy.sweep(status_dir / "status.toml", out=out, client=client2, rerun_failed=True)
    after = rows(out / "cases.csv")
    assert json.loads((out / "summary.json").read_text())["skipped"] == 2
    for b, a in zip(before, after):
        assert a["status"] == b["status"] and a["lock_time_2_s"] == b["lock_time_2_s"]
        assert (a["wall_s"] == b["wall_s"]) == (b["status"] != "failed")  # only the failed ones ran again


def test_sweep_case_equals_the_same_run(grid_dir, tmp_path):
    case = rows(grid_dir / "cases.csv")[3]  # k2 = 0.0768, tau1 = -0.03
    run_dir = tmp_path / "run"
    assert main(["run", "--out", str(run_dir), "--quiet", "--set", "model.beam_theory=rigid",
                 "--set", "solver.t_end_s=3.2", "--set", "joints.2.spring_stiffness_nm_per_rad=0.0768",
                 "--set", "joints.1.torque_nm=-0.03"]) == 0
    run = flexdeploy.load(run_dir)
    lock = [e for e in run.events if e["kind"] == "lock" and e["joint"] == 2][0]
    assert float(case["lock_time_2_s"]) == pytest.approx(float(lock["t_s"]), rel=1e-12)
    assert float(case["theta_1_final_deg"]) == pytest.approx(run["theta_1_deg"][-1], rel=1e-10)
    assert int(case["steps"]) == run.summary["steps"]
    kept = flexdeploy.load(grid_dir / "cases" / "0003")
    np.testing.assert_allclose(kept["theta_1_deg"], run["theta_1_deg"], rtol=1e-12, atol=1e-12)
    assert (grid_dir / "cases" / "0003" / "config.toml").read_text() == (run_dir / "config.toml").read_text()


def test_grid_dataset_unstacks_to_one_dimension_per_parameter(grid_dir):
    ds = flexdeploy.load_sweep(grid_dir)
    assert ds.sizes["case"] == 8
    assert ds["lock_time_2_s"].attrs["units"] == "s"
    assert ds["joints.2.spring_stiffness_nm_per_rad"].attrs["units"] == "N m/rad"
    assert ds["max_root_moment_1_nm"].attrs["units"] == "N m" and ds["steps"].attrs["units"] == "1"
    assert ds.attrs["sweep_toml"] == GRID
    grid = flexdeploy.load_sweep(grid_dir, grid=True)
    assert dict(grid["lock_time_2_s"].sizes) == {"joints.2.spring_stiffness_nm_per_rad": 4, "joints.1.torque_nm": 2}
    table = rows(grid_dir / "cases.csv")
    cell = grid.sel({"joints.2.spring_stiffness_nm_per_rad": 0.09, "joints.1.torque_nm": -0.04})
    assert float(cell["lock_time_2_s"]) == float(table[6]["lock_time_2_s"]) and int(cell["case_number"]) == 6


def test_same_seed_gives_identical_tables_on_1_and_2_workers(mc_tables):
    d, ds1, ds2 = mc_tables
    t1, t2 = rows(d / "w1" / "cases.csv"), rows(d / "w2" / "cases.csv")
    assert len(t1) == 8 and all(r["status"] == "ok" for r in t1)
    assert without_wall(t1) == without_wall(t2)
    assert json.loads((d / "w1" / "summary.json").read_text())["workers"] == 1
    for name in ("lock_time_2_s", "energy_lost_j", "joints.2.pre_rotation_deg"):
        np.testing.assert_array_equal(ds1[name].values, ds2[name].values)


def test_resume_after_an_interruption_runs_only_the_rest(mc_tables, client2):
    d, _, _ = mc_tables
    out = d / "w1"
    full = rows(out / "cases.csv")
    lines = (out / "cases.csv").read_text().splitlines(keepends=True)
    # what an interrupted sweep leaves: the rows done so far, in finishing order, and a torn last line
    (out / "cases.csv").write_text(lines[0] + lines[5] + lines[2] + lines[7][:20])
    (out / "sweep.nc").unlink()
    (out / "summary.json").unlink()
    ds = flexdeploy.sweep(d / "mc.toml", out=out, client=client2)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped"] == 2 and summary["cases"] == 8 and summary["ok"] == 8
    assert without_wall(rows(out / "cases.csv")) == without_wall(full)
    assert ds.sizes["case"] == 8
    # run again: everything done, nothing runs (and no cluster starts)
    flexdeploy.sweep(d / "mc.toml", out=out, scheduler="tcp://127.0.0.1:1")
    assert json.loads((out / "summary.json").read_text())["skipped"] == 8


def test_a_different_sweep_into_a_non_empty_dir_exits_2(mc_tables, tmp_path, capsys):
    d, _, _ = mc_tables
    other = tmp_path / "other.toml"
    other.write_text(MC.replace("seed = 11", "seed = 12"))
    before = (d / "w2" / "cases.csv").read_text()
    assert main(["sweep", str(other), "--out", str(d / "w2"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "holds a different sweep" in err
    assert (d / "w2" / "cases.csv").read_text() == before
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("x")
    assert main(["sweep", str(other), "--out", str(stray), "--workers", "1"]) == 2
    assert "holds no sweep" in capsys.readouterr().err


def test_a_worker_killed_mid_sweep_costs_a_retry_not_the_sweep(tmp_path):
    f = tmp_path / "slow.toml"  # rigid, small steps: about 0.2 s a case
    f.write_text('set = ["model.beam_theory=rigid", "solver.t_end_s=3.2", "solver.dt_s=1e-4"]\n'
                 '[[parameters]]\nkey = "joints.1.torque_nm"\nstart = -0.04\nstop = -0.03\nnum = 8\n')
    with local_cluster(2) as client, signal_a_busy_worker(client, tmp_path / "out" / "cases.csv", signal.SIGKILL) \
            as killed:
        ds = flexdeploy.sweep(f, out=tmp_path / "out", client=client)
    assert killed, "no worker was killed while it held a case"
    table = rows(tmp_path / "out" / "cases.csv")
    assert [r["case"] for r in table] == [str(i) for i in range(8)]
    assert all(r["status"] == "ok" for r in table), [r["reason"] for r in table]
    lock = ds["lock_time_2_s"].values
    assert np.all(np.isfinite(lock)) and np.all(np.diff(lock) != 0)


def test_against_a_scheduler_and_worker_started_on_localhost(tmp_path, mc_tables):
    """``flexdeploy sweep --scheduler`` in a process of its own, as a user runs it, against a
    ``dask scheduler`` and a ``dask worker`` started here (it takes a few seconds). No Dask
    client runs in the test's process (it holds the module's LocalCluster client)."""
    with Processes(tmp_path) as run:
        address = run.scheduler("-m", "dask", "scheduler")
        run.start("worker", "-m", "dask", "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard")
        wait = f"from distributed import Client; Client({address!r}, timeout='30s').wait_for_workers(1, timeout=60)"
        assert run.run("wait_for_worker", "-c", wait, timeout_s=120) == 0, run.logs["wait_for_worker"].read_text()
        (tmp_path / "mc.toml").write_text(MC)
        out = tmp_path / "out"
        assert run.sweep(str(tmp_path / "mc.toml"), "--out", str(out), "--scheduler", address, "--quiet") == 0, \
            run.logs["sweep"].read_text()
    table = rows(out / "cases.csv")
    assert len(table) == 8 and all(r["status"] == "ok" for r in table)
    assert without_wall(table) == without_wall(rows(mc_tables[0] / "w2" / "cases.csv"))  # a LocalCluster's
    assert json.loads((out / "summary.json").read_text())["workers"] == 1


def test_a_scheduler_that_cannot_import_flexdeploy_exits_2_before_any_case(tmp_path):
    """The scheduler unpickles the cases: one without flexdeploy in its environment (here,
    one whose imports of it fail) is refused before a case is submitted."""
    without = "import sys; sys.modules['flexdeploy'] = None; from distributed.cli.dask_scheduler import main; main()"
    with Processes(tmp_path) as run:
        address = run.scheduler("-c", without)
        (tmp_path / "mc.toml").write_text(MC)
        code = run.sweep(str(tmp_path / "mc.toml"), "--out", str(tmp_path / "out"), "--scheduler", address,
                         timeout_s=120)
    err = run.logs["sweep"].read_text().strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert address in err[0] and "cannot import flexdeploy" in err[0] and "--scheduler" in err[0]
    assert not (tmp_path / "out").exists()  # nothing written before a case is submitted


def test_plot_on_a_sweep_directory(grid_dir, mc_tables, tmp_path, capsys):
    assert main(["plot", str(grid_dir), "--out", str(tmp_path / "g"), "--dpi", "40", "--quiet"]) == 0
    names = sorted(p.name for p in (tmp_path / "g").iterdir())
    assert names == ["heatmap_joints_2_spring_stiffness_nm_per_rad__joints_1_torque_nm.png",
                     "vs_joints_1_torque_nm.png", "vs_joints_2_spring_stiffness_nm_per_rad.png"]
    d, _, _ = mc_tables
    assert main(["plot", str(d / "w2"), "--out", str(tmp_path / "m"), "--dpi", "40", "--quiet"]) == 0
    assert "distributions.png" in {p.name for p in (tmp_path / "m").iterdir()}
    assert main(["plot", str(d / "w2"), "--what", "angles"]) == 2
    assert "not to a sweep directory" in capsys.readouterr().err


def test_a_case_whose_task_dies_on_every_try_is_failed_then_rerun_on_resume(tmp_path, monkeypatch):
    """The task of case 1 raises outside run_case (as when its worker dies on every retry):
    the row says 'worker lost', the others are ok, and a resumed sweep runs case 1 again."""
    from flexdeploy import sweep_run

    real = sweep_run.run_case

    def dying(case, *args, **kw):
        if case == 1:
            raise MemoryError("the worker ran out of memory")
        return real(case, *args, **kw)

    f = tmp_path / "s.toml"
    f.write_text('set = ["model.beam_theory=rigid", "solver.t_end_s=0.05"]\n'
                 '[[parameters]]\nkey = "joints.1.torque_nm"\nvalues = [-0.04, -0.035, -0.03]\n')
    with local_cluster(1, processes=False) as client:
        monkeypatch.setattr(sweep_run, "run_case", dying)
        flexdeploy.sweep(f, out=tmp_path / "out", client=client)
        table = rows(tmp_path / "out" / "cases.csv")
        assert [r["status"] for r in table] == ["ok", "failed", "ok"]
        assert table[1]["reason"] == "worker lost: MemoryError: the worker ran out of memory"
        monkeypatch.setattr(sweep_run, "run_case", real)
        flexdeploy.sweep(f, out=tmp_path / "out", client=client)
    assert [r["status"] for r in rows(tmp_path / "out" / "cases.csv")] == ["ok", "ok", "ok"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["skipped"] == 2


def test_a_run_that_reports_failure_is_a_failed_row(monkeypatch):
    """simulate's summary may say status = "failed" (a blown-up run returns its result
    instead of raising): the row is failed with its reasons (the first line of each), its
    numbers kept."""
    from flexdeploy import sweep_run
    from flexdeploy.sweep_file import read_sweep

    sim_module = sys.modules["flexdeploy.simulate"]
    real = sim_module.simulate

    def reporting_failure(model, progress=False):
        result = real(model, progress)
        result.summary.update(status="failed", status_reasons=["energy residual 3.1 J at t = 0.04 s\nmore", "b"])
        return result

    spec = read_sweep({"set": ["model.beam_theory=rigid", "solver.t_end_s=0.05"],
                       "parameters": [{"key": "joints.1.torque_nm", "values": [-0.03]}]})
    _, result_columns = sweep_run.table_columns(spec)
    ok = sweep_run.run_case(0, spec.base_config, spec.overrides((-0.03,)), result_columns)
    assert ok["status"] == "ok" and ok["reason"] == ""
    monkeypatch.setattr(sim_module, "simulate", reporting_failure)
    row = sweep_run.run_case(0, spec.base_config, spec.overrides((-0.03,)), result_columns)
    assert row["status"] == "failed" and row["reason"] == "energy residual 3.1 J at t = 0.04 s; b"
    assert row["theta_1_final_deg"] == ok["theta_1_final_deg"] and row["steps"] == ok["steps"]


def test_progress_lines_when_stderr_is_not_a_terminal(mc_tables, client2, tmp_path, capsys, monkeypatch):
    from flexdeploy import sweep_run

    monkeypatch.setattr(sweep_run, "PROGRESS_S", 0.0)  # a line every tick (every few seconds otherwise)
    d, _, _ = mc_tables
    flexdeploy.sweep(d / "mc.toml", out=tmp_path / "out", client=client2, progress=None)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if " cases done " in ln]
    assert lines and lines[-1].startswith("flexdeploy sweep: ")
    assert " of 8 cases done (0 failed, 0 warning), " in lines[-1]


def test_sweep_figures_draw_without_warnings_legends_below_and_titles_that_count(status_dir, mc_tables, capsys):
    import warnings

    from flexdeploy.sweep_plots import sweep_figures

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's and matplotlib's (fonts, empty slices) among them
        grid = sweep_figures(status_dir / "out")
        mc = sweep_figures(mc_tables[0] / "w2")
        for fig in [*grid.values(), *mc.values()]:
            fig.canvas.draw()
    assert capsys.readouterr().err == ""
    heat = grid["heatmap_solver_newton_max_iter__solver_max_energy_residual_ratio"]
    assert heat._suptitle.get_text().startswith("verdicts: solver.newton_max_iter x solver.max_energy_residual_ratio")
    assert "2 failed" in heat._suptitle.get_text()
    assert [t.get_text() for t in heat.axes[0].get_xticklabels()] == ["1e-09", "0.1"]
    for fig in (grid["vs_solver_newton_max_iter"], mc["distributions"]):
        legend = fig.legends[0].get_window_extent()
        assert all(legend.y1 <= ax.get_window_extent().y0 for ax in fig.axes if ax.get_visible())  # below the data
    for ax in mc["distributions"].axes[::2]:  # (each histogram's twin axis follows it)
        numbers = ax.get_title().replace("median ", "").replace("5-95 % ", "").replace(" to ", ", ").split(", ")
        assert len({len(n.split(".")[-1]) for n in numbers}) == 1, ax.get_title()  # one number of decimals


def test_the_design_loads_of_a_case_are_its_summary_s():
    """A flexible case with a compliant latch and a driven joint: the row's peak moments,
    latch torque, drive torque and latch dissipation are those of the run's summary."""
    from flexdeploy import simulate, sweep_run
    from flexdeploy.config import model_from_dict
    from flexdeploy.sweep_file import read_sweep

    sets = ["mesh.elements_per_link=2", "solver.dt_s=1e-3", "solver.t_end_s=3.6", 'joints.1.drive="prescribed"',
            'joints.1.drive_profile="spin-up"', "joints.1.drive_rate_deg_s=22.918311805232928",
            "joints.1.drive_ramp_s=2", 'joints.2.latch="compliant"', "joints.2.latch_stiffness_nm_per_rad=50",
            "joints.2.latch_damping_nms_per_rad=0.6"]
    spec = read_sweep({"set": sets, "parameters": [{"key": "joints.2.torque_nm", "values": [-0.0225]}]})
    _, result_columns = sweep_run.table_columns(spec)
    row = sweep_run.run_case(0, spec.base_config, spec.overrides((-0.0225,)), result_columns)
    run = simulate(model_from_dict(spec.base_config))
    (latch,), (drive,) = run.summary["latches"], run.summary["drives"]
    assert latch["t_engage_s"] is not None
    assert float(row["max_latch_torque_2_nm"]) == pytest.approx(abs(latch["peak_torque_nm"]), rel=1e-12)
    assert float(row["energy_latch_dissipated_j"]) == pytest.approx(latch["energy_dissipated_j"], rel=1e-12)
    assert latch["energy_dissipated_j"] > 0
    assert float(row["max_drive_torque_1_nm"]) == pytest.approx(abs(drive["peak_torque_nm"]), rel=1e-12)
    for i in (1, 2):
        peak = run.summary["max_moment"][f"link_{i}"]["peak_nm"]
        assert float(row[f"max_moment_{i}_nm"]) == pytest.approx(abs(peak), rel=1e-12) and peak != 0
