"""Running a sweep on Dask, and its output directory.

:func:`sweep` runs every case of a sweep file (:mod:`flexdeploy.sweep_file`) as one
``dask.distributed`` task (a LocalCluster of single-threaded worker processes by default,
or any cluster through a ``Client`` or a scheduler address) and writes into ``DIR``:

* ``sweep.toml`` - the sweep file as read (first thing written: it marks the directory);
* ``cases.csv`` - one row per case (:func:`table_columns`); each row is appended with a
  single write when its case finishes, so an interrupted sweep loses only the cases in
  flight; at the end the file is rewritten in case order;
* ``sweep.nc`` - the table as an xarray Dataset along ``case`` (:func:`load_sweep`);
* ``summary.json`` - counts, workers, wall time, cases per minute, the nominal case;
* ``cases/NNNN/`` with ``keep_series``: each case's full result directory.

A case whose values make an invalid model, or whose simulation raises or reports
``status = "failed"``, is a ``failed`` row with a one-line error; the others go on. Running
the same sweep into the same directory again runs only the cases without a row.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from distributed.diagnostics.plugin import WorkerPlugin

from .config import apply_overrides, model_from_dict
from .model import ConfigError
from .sweep_file import SweepSpec, read_sweep

LOST_WORKER = "worker lost"  # the error of a case whose worker died on every try (re-run on resume)


# ----------------------------------------------------------------------------- the table
def table_columns(spec: SweepSpec) -> tuple[list[str], list[str]]:
    """``(all columns of cases.csv, the result columns)``: ``case``, the parameter keys,
    ``status``, ``error``, then lock times (joints with a lock angle in the base model or
    swept), final angles, peak tip deflection and root moment per link, ``energy_lost_j``,
    ``steps``, ``wall_s``."""
    model = model_from_dict(spec.base_config)
    swept_locks = {int(k.split(".")[1]) for k in spec.keys
                   if k.startswith("joints.") and k.endswith(".lock_angle_deg") and k.split(".")[1] != "*"}
    all_locks = any(k == "joints.*.lock_angle_deg" for k in spec.keys)
    n = len(model.links)
    results = [f"lock_time_{j}_s" for j in range(1, n + 1)
               if model.joints[j - 1].lock_angle_deg is not None or j in swept_locks or all_locks]
    results += [f"theta_{i}_final_deg" for i in range(1, n + 1)]
    results += [f"max_tip_w_{i}_m" for i in range(1, n + 1)]
    results += [f"max_root_moment_{i}_nm" for i in range(1, n + 1)]
    results += ["energy_lost_j", "steps", "wall_s"]
    return ["case", *spec.keys, "status", "error", *results], results


def one_line(exc: BaseException) -> str:
    """An exception as one line: the message's first line (type name prefixed unless it is
    one of flexdeploy's own errors, whose messages name the field)."""
    from .simulate import SimulationError

    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, (ConfigError, SimulationError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _metrics(result, result_columns: list[str]) -> dict[str, float]:
    cols, n = result.columns, len(result.model.links)
    row: dict[str, float] = {}
    for name in result_columns:
        if name.startswith("lock_time_"):
            j = int(name.split("_")[2])
            times = [float(e["t_s"]) for e in result.events if e["kind"] in ("lock", "stop") and int(e["joint"]) == j]
            row[name] = times[0] if times else math.nan
    for i in range(1, n + 1):
        row[f"theta_{i}_final_deg"] = float(cols[f"theta_{i}_deg"][-1])
    peak = result.summary.get("max_abs_tip_deflection_m", {})
    for i in range(1, n + 1):  # over every step (the summary), not only the output rows
        vals = [float(links[f"link_{i}"]) for links in peak.values() if links.get(f"link_{i}") is not None]
        w = np.abs(np.asarray(cols[f"tip_w_{i}_m"], float))
        row[f"max_tip_w_{i}_m"] = max(vals) if vals else float(np.max(w)) if w.size else math.nan
    for i in range(1, n + 1):
        m = np.abs(np.asarray(cols[f"root_moment_{i}_nm"], float))
        row[f"max_root_moment_{i}_nm"] = float(np.max(m)) if m.size and np.isfinite(m).any() else math.nan
    row["energy_lost_j"] = float(sum(float(e.get("energy_lost_j", 0.0)) for e in result.events))
    row["steps"] = int(result.summary.get("steps", 0))
    return row


def run_case(case: int, base_config: dict, overrides: list[str], result_columns: list[str],
             title: str | None = None, keep_dir: str | None = None) -> dict[str, Any]:
    """One case (runs on a worker): the base configuration with ``overrides``, simulated;
    the row of cases.csv as a dict (without the parameter columns). Never raises for a bad
    case: the row says ``failed`` and why."""
    from .simulate import simulate

    t0 = time.perf_counter()
    row: dict[str, Any] = {"case": case, "status": "ok", "error": ""}
    try:
        model = model_from_dict(apply_overrides(base_config, overrides))
        result = simulate(model)
    except Exception as exc:  # a bad model or a failed run is this case's result, not the sweep's
        row.update(status="failed", error=one_line(exc))
        result = None
    if result is not None:
        if result.summary.get("status") == "failed":
            reasons = result.summary.get("status_reasons") or ["the simulation reported failure"]
            row.update(status="failed", error=str(reasons[0]).splitlines()[0])
        try:
            row.update(_metrics(result, result_columns))
        except (KeyError, IndexError, ValueError) as exc:
            row.update(status="failed", error=f"results incomplete ({one_line(exc)})")
        if keep_dir is not None:
            result.title = title
            result.write(Path(keep_dir) / f"{case:04d}")
        row["simulate_s"] = float(result.summary.get("wall_s", math.nan))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _cell(v: Any) -> str:
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def _csv_line(values: list[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
    return buf.getvalue()


def _read_rows(path: Path, header: list[str]) -> tuple[dict[int, dict[str, str]], bool]:
    """The complete rows of cases.csv by case (a partial last line is dropped) and whether
    the file needs rewriting (it had one)."""
    if not path.exists():
        return {}, False
    text = path.read_text("utf-8")
    torn = bool(text) and not text.endswith("\n")
    lines = text.splitlines(keepends=True)
    if torn:
        lines = lines[:-1]
    if not lines:
        return {}, True
    reader = csv.reader(lines)
    got = next(reader)
    if got != header:
        raise ConfigError("--out", str(path.parent), "holds a cases.csv with other columns than this sweep's")
    rows = {}
    for rec in reader:
        if len(rec) != len(header):
            continue
        rows[int(rec[0])] = dict(zip(header, rec))
    return rows, torn


def _write_table(path: Path, header: list[str], rows: dict[int, dict[str, str]]) -> None:
    """cases.csv with ``rows`` in case order (atomically)."""
    _atomic_text(path, "".join([_csv_line(header)] + [_csv_line([r[c] for c in header])
                                                      for _, r in sorted(rows.items())]))


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, "utf-8")
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- workers
def warm_up(base_config: dict) -> float:
    """Load the compiled kernels in this process (numba's on-disk cache) by running the
    base model for ten steps; returns the seconds it took."""
    import dataclasses

    from .simulate import simulate

    t0 = time.perf_counter()
    model = model_from_dict(base_config)
    sv = model.solver
    model = model.replace(solver=dataclasses.replace(sv, t_end_s=min(sv.t_end_s, 10 * sv.dt_s)))
    simulate(model)
    return time.perf_counter() - t0


class WarmUp(WorkerPlugin):
    """A worker plugin: :func:`warm_up` on every worker, also on one that joins later (a
    restarted worker). It runs in a thread beside the worker's event loop, which goes on
    answering the scheduler's heartbeats (a compile of minutes inside the event loop made
    the scheduler restart the worker)."""

    name = "flexdeploy-warm-up"

    def __init__(self, base_config: dict):
        self.base_config = base_config

    async def setup(self, worker) -> None:
        import asyncio

        try:
            await asyncio.get_running_loop().run_in_executor(None, warm_up, self.base_config)
        except Exception:  # a model that fails to run fails its cases, with their errors
            pass


def cache_is_warm() -> bool:
    """Whether this process would load the compiled kernels from numba's cache rather than
    compile them: the ``NUMBA_CACHE_DIR`` directory when that is set (numba keeps the files
    in a tree below it), otherwise the package's ``__pycache__``."""
    from .compiled import cache_is_warm as package_cache_is_warm

    where = os.environ.get("NUMBA_CACHE_DIR")
    if where:
        return any(Path(where).rglob("loop.advance-*.nbi"))
    return package_cache_is_warm()


def _check_scheduler(client, field_name: str) -> None:
    """Raise :class:`ConfigError` unless the scheduler can import flexdeploy. The scheduler
    unpickles the tasks, and so imports the module of their function; without flexdeploy
    in its environment every case would fail there."""

    def flexdeploy_importable() -> bool:  # a nested function: the scheduler gets its code, not a reference
        import importlib

        try:
            importlib.import_module("flexdeploy")
        except ImportError:
            return False
        return True

    if not client.run_on_scheduler(flexdeploy_importable):
        raise ConfigError(field_name, client.scheduler.address,
                          "is a scheduler that cannot import flexdeploy: install flexdeploy in its "
                          "environment too (the scheduler unpickles the cases, as the workers do)")


def _start_workers(client, base_config: dict) -> float:
    """Warm every worker (:class:`WarmUp`, which also warms workers that join later).
    Unless the first worker finds the kernel cache warm, it goes first: with a cold cache
    it compiles and writes the cache, and the others then load it instead of each
    compiling the same kernels. Returns the seconds spent."""
    t0 = time.perf_counter()
    addrs = sorted(client.nthreads())
    if addrs and not all(client.run(cache_is_warm, workers=addrs[:1]).values()):
        # a task (in the worker's thread pool, not its event loop) on the first worker; on
        # another if that one leaves (a task held to a worker that is gone would wait forever)
        first = client.submit(warm_up, base_config, workers=addrs[:1], allow_other_workers=True, pure=False)
        try:
            first.result()
        except Exception:  # a model that fails to run fails its cases, with their errors
            pass
    client.register_plugin(WarmUp(base_config), name=WarmUp.name)
    return time.perf_counter() - t0


def _freeze_collector() -> None:
    """On a worker before the cluster closes: the collections at the process exit walk
    numba's objects for seconds (see flexdeploy.cli.entry); a frozen collector skips them."""
    import gc

    gc.freeze()


# ----------------------------------------------------------------------------- the sweep
def _check_out(out: Path, spec: SweepSpec) -> bool:
    """Raise unless ``out`` is new, empty, or holds this same sweep; True when resuming."""
    import tomllib

    if out.exists() and not out.is_dir():
        raise ConfigError("--out", str(out), "exists and is not a directory")
    if not out.exists() or not any(out.iterdir()):
        return False
    marker = out / "sweep.toml"
    if not marker.is_file():
        raise ConfigError("--out", str(out), "is not empty and holds no sweep (no sweep.toml); "
                          "give a new or empty directory")
    try:
        same = tomllib.loads(marker.read_text("utf-8")) == tomllib.loads(spec.text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        same = False
    base_file = out / ".base-config.json"
    if same and base_file.is_file():
        same = json.loads(base_file.read_text("utf-8")) == json.loads(json.dumps(spec.base_config))
    if not same:
        raise ConfigError("--out", str(out), "holds a different sweep (its sweep.toml or base configuration "
                          "differs); give a new or empty directory")
    return True


def sweep(path_or_dict, out: str | Path = "sweep", client=None, workers: int | None = None,
          scheduler: str | None = None, keep_series: bool = False, progress: bool = False):
    """Run a sweep file (a path or its parsed dict) into ``out``; the table as an xarray
    Dataset (:func:`load_sweep`).

    ``client``: a ``distributed.Client`` to use (left open). Otherwise ``scheduler`` (an
    address such as ``tcp://host:8786``) connects to a running cluster, or a LocalCluster of
    ``workers`` single-threaded processes (default: the machine's cores) is started and
    closed at the end. Bad input raises :class:`ConfigError` before any case runs."""
    spec = read_sweep(path_or_dict)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError("--workers", workers, "must be an integer >= 1")
    out = Path(out)
    resuming = _check_out(out, spec)
    header, result_columns = table_columns(spec)
    cases = spec.cases()
    path = out / "cases.csv"
    found, torn = _read_rows(path, header) if resuming else ({}, False)
    done = {c: r for c, r in found.items() if c < len(cases) and not r["error"].startswith(LOST_WORKER)}
    out.mkdir(parents=True, exist_ok=True)
    if not resuming:
        _atomic_text(out / "sweep.toml", spec.text)
        _atomic_text(out / ".base-config.json", json.dumps(spec.base_config, sort_keys=True))
    if not path.exists() or torn or len(done) != len(found):
        _write_table(path, header, done)
    todo = [c for c in range(len(cases)) if c not in done]
    nominal = {"parameters": spec.nominal()}
    t0 = time.perf_counter()
    if not todo:  # nothing left to run: no cluster
        prev = _previous_nominal(out)
        if prev is None:
            row = run_case(-1, spec.base_config, [], result_columns)
            prev = _no_nan({k: row.get(k) for k in ["status", "error", *result_columns]})
        nominal["results"] = prev
        return _finish(spec, out, path, header, result_columns, cases, done, todo, nominal,
                       n_workers=0, t0=t0, t_cases=time.perf_counter(), cases_s=0.0, warm_s=0.0)
    own_client, own_cluster = client is None, None
    if client is None:
        from distributed import Client, LocalCluster

        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise ConfigError("--scheduler", scheduler, f"cannot be reached ({one_line(exc)})") from None
        else:
            n = workers or os.cpu_count() or 1
            own_cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address=":0")
            client = Client(own_cluster)
    counts = {"ok": 0, "failed": 0, "case_s": 0.0, "simulate_s": 0.0, "simulated": 0}
    try:
        _check_scheduler(client, "--scheduler" if scheduler is not None else "client")
        n_workers = len(client.nthreads())
        warm_s = _start_workers(client, spec.base_config)
        keep = str((out / "cases").resolve()) if keep_series else None
        t_cases = time.perf_counter()
        nominal_future = client.submit(run_case, -1, spec.base_config, [], result_columns, pure=False, retries=2)
        _run_cases(client, spec, cases, todo, header, result_columns, path, keep, counts, progress)
        cases_s = time.perf_counter() - t_cases
        try:
            nominal_row = nominal_future.result()
        except Exception as exc:
            nominal_row = {"status": "failed", "error": f"{LOST_WORKER}: {one_line(exc)}"}
        nominal["results"] = _no_nan({k: nominal_row.get(k) for k in ["status", "error", *result_columns]})
    finally:
        if own_cluster is not None:
            try:
                client.run(_freeze_collector)
            except Exception:  # closing goes on regardless
                pass
        if own_client:
            client.close()
        if own_cluster is not None:
            own_cluster.close()
    ran = max(counts["simulated"], 1)
    timing = {"case_wall_s_mean": counts["case_s"] / ran, "simulate_s_mean": counts["simulate_s"] / ran}
    return _finish(spec, out, path, header, result_columns, cases, done, todo, nominal,
                   n_workers=n_workers, t0=t0, t_cases=t_cases, cases_s=cases_s, warm_s=warm_s, timing=timing)


def _previous_nominal(out: Path) -> dict | None:
    try:
        return json.loads((out / "summary.json").read_text("utf-8"))["nominal"]["results"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _finish(spec, out, path, header, result_columns, cases, done, todo, nominal, *, n_workers, t0, t_cases,
            cases_s, warm_s, timing=None):
    """cases.csv in case order, sweep.nc and summary.json; the Dataset."""
    wall = time.perf_counter() - t0
    rows, _ = _read_rows(path, header)
    _write_table(path, header, rows)
    ds = _dataset(spec, header, result_columns, rows, cases, nominal)
    tmp = out / f".sweep-{os.getpid()}.tmp.nc"
    ds.to_netcdf(str(tmp), engine="scipy")
    os.replace(tmp, out / "sweep.nc")
    failed = sum(1 for r in rows.values() if r["status"] == "failed")
    summary = {"cases": len(cases), "ok": len(rows) - failed, "failed": failed, "skipped": len(done),
               "workers": n_workers, "wall_s": wall,
               "cases_per_minute": (len(todo) / cases_s * 60.0) if todo and cases_s > 0 else None,
               "startup_s": t_cases - t0, "warm_up_s": warm_s, "cases_s": cases_s, **(timing or {}),
               "nominal": nominal}
    _atomic_text(out / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    ds.attrs["sweep_summary_json"] = json.dumps(summary, default=_json_default)
    return ds


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def _no_nan(x: Any) -> Any:
    """JSON data with NaN as null (strict JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_no_nan(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _run_cases(client, spec, cases, todo, header, result_columns, path, keep, counts, progress) -> None:
    from distributed import as_completed

    futures = {}
    for c in todo:
        f = client.submit(run_case, c, spec.base_config, spec.overrides(cases[c]), result_columns,
                          spec.base_config.get("title"), keep, pure=False, retries=2)
        futures[f] = c
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="case", file=sys.stderr, dynamic_ncols=True)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        # (with_results: the results come with the completions, no round trip per case)
        for fut, row in as_completed(futures, with_results=True, raise_errors=False):
            c = futures[fut]
            if fut.status != "finished":  # the task itself died (its worker, on every retry)
                exc = row[1] if isinstance(row, tuple) and len(row) == 3 else row  # (type, value, traceback)
                msg = one_line(exc) if isinstance(exc, BaseException) else str(exc)
                row = {"case": c, "status": "failed", "error": f"{LOST_WORKER}: {msg}"}
            row.update(zip(spec.keys, cases[c]))
            os.write(fd, _csv_line([row.get(k, "") for k in header]).encode("utf-8"))  # one write per row
            counts[row["status"]] += 1
            if "simulate_s" in row:
                counts["case_s"] += row["wall_s"]
                counts["simulate_s"] += row["simulate_s"]
                counts["simulated"] += 1
            fut.release()
            if bar is not None:  # done (the bar's count), failed, left
                bar.set_postfix(failed=counts["failed"], left=len(todo) - counts["ok"] - counts["failed"],
                                refresh=False)
                bar.update(1)
    finally:
        os.close(fd)
        if bar is not None:
            bar.close()


# units by the suffix of a configuration key or result name (the longest suffix first)
_UNITS = (("_nm_per_rad", "N m/rad"), ("_kg_m2", "kg m^2"), ("_kg_m3", "kg/m^3"), ("_deg_s", "deg/s"),
          ("_m_s2", "m/s^2"), ("_1_s", "1/s"), ("_m4", "m^4"), ("_m2", "m^2"), ("_kg", "kg"), ("_pa", "Pa"),
          ("_deg", "deg"), ("_rad", "rad"), ("_nm", "N m"), ("_m", "m"), ("_j", "J"), ("_s", "s"))


def unit_of(name: str) -> str:
    """The unit of a swept key (its last part) or a result column, from its name's suffix."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return "1"


def _dataset(spec: SweepSpec, header, result_columns, rows, cases, nominal):
    import xarray as xr

    order = sorted(rows)
    coords: dict[str, Any] = {"case": ("case", np.array(order, dtype=np.int64))}
    for k, key in enumerate(spec.keys):
        vals = [cases[c][k] for c in order]
        arr = np.array(vals, dtype=object if any(isinstance(v, str) for v in vals) else None)
        coords[key] = ("case", arr.astype(str) if arr.dtype == object else arr,
                       {"units": unit_of(key.split(".")[-1])})
    data = {"status": ("case", np.array([rows[c]["status"] for c in order], dtype=str)),
            "error": ("case", np.array([rows[c]["error"] for c in order], dtype=str))}
    for name in result_columns:
        vals = [float(rows[c][name]) if rows[c][name] != "" else math.nan for c in order]
        data[name] = ("case", np.array(vals, dtype=np.float64), {"units": "1" if name == "steps" else unit_of(name)})
    ds = xr.Dataset(data, coords=coords)
    # (prefixed names: scipy's netcdf_file keeps global attributes as its own attributes,
    # and one named "mode" would replace the file's mode)
    ds.attrs.update({"sweep_toml": spec.text, "sweep_mode": spec.mode, "sweep_base": spec.base,
                     "sweep_title": spec.title or "", "sweep_parameters_json": json.dumps(spec.keys),
                     "sweep_nominal_json": json.dumps(nominal, default=_json_default)})
    return ds


def load_sweep(directory: str | Path, grid: bool = False):
    """The table of a sweep directory (``sweep.nc``) as an xarray Dataset along ``case``;
    ``grid=True`` (a grid sweep only): one dimension per parameter instead."""
    import xarray as xr

    d = Path(directory)
    nc = d / "sweep.nc"
    if not nc.is_file():
        raise ConfigError("SWEEP_DIR", str(d), "is not a finished sweep directory (no sweep.nc)")
    ds = xr.load_dataset(nc, engine="scipy")
    keys = json.loads(ds.attrs["sweep_parameters_json"])
    if not grid:
        return ds
    if ds.attrs.get("sweep_mode") != "grid":
        raise ConfigError("grid", True, f'needs a grid sweep (this one is mode "{ds.attrs.get("sweep_mode")}")')
    ds = ds.assign(case_number=("case", ds["case"].values)).drop_vars("case")
    if len(keys) == 1:
        return ds.swap_dims({"case": keys[0]})
    return ds.set_index(case=keys).unstack("case")
