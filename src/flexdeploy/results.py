"""Results: the in-memory :class:`Result`, its files, and :func:`load`.

Files written by :meth:`Result.write`, into a new directory beside the destination that
then replaces it whole (a directory holds one run, never a half-written set or files of
an earlier run; a directory that is not a flexdeploy result is never touched):

* ``timeseries.csv`` - one row per output time (two rows at a lock instant: just before
  and just after); columns from :func:`flexdeploy.columns.column_names`, every number in the shortest form
  that reads back to the same float64 (``phase`` an integer);
* ``events.csv`` - one row per event (``t_s, joint, kind, ...``);
* ``summary.json`` - the verdict (``status``), events, max |tip w| per link and phase,
  steps, Newton iterations, ``wall_s``, ``compile_s``, energy residual, version, and
  ``run_id`` (a hash of the series: :func:`load` checks that the files belong together);
* ``config.toml`` - the fully resolved configuration (runs repeat exactly from it);
* ``results.nc`` - NetCDF (v3, 64-bit offsets) with the same series plus the generalized
  coordinates ``q``, ``qd``, units as attributes and the configuration as an attribute:
  the file ``to_dataset().to_netcdf(path, engine="scipy")`` writes, byte for byte, written
  with numpy alone (:func:`_write_netcdf`: importing xarray and pandas, or scipy.io, for
  it cost a plain run more than the writing; docs/performance.md, "Process start");
  for a streamed run (``output.stream = true``) ``q.npy`` and ``qd.npy`` instead, written
  from the memory-mapped series without loading them.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .columns import column_names  # noqa: F401  (the public interface: flexdeploy.column_names)
from .model import Model

INTEGER_COLUMNS = ("phase",)
RESULT_FILES = ("timeseries.csv", "events.csv", "summary.json", "config.toml", "results.nc", "q.npy", "qd.npy")
# what the other commands write into a result directory by default (derived from its run)
DERIVED_FILES = ("figures", "deploy.gif", "deploy.mp4", "modes.csv", "mode_shapes.png", "mode_shapes.svg")

UNITS = {
    "t_s": "s", "phase": "1", "_deg_s": "deg/s", "_deg": "deg", "_m_s": "m/s", "_m": "m",
    "_nms": "N m s", "_nm": "N m", "_j": "J",
}


def unit_of(name: str) -> str:
    if name in UNITS:
        return UNITS[name]
    for suffix in ("_deg_s", "_deg", "_m_s", "_m", "_nms", "_nm", "_j"):
        if name.endswith(suffix):
            return UNITS[suffix]
    return "1"


@dataclass
class Result:
    """A finished run: ``columns`` (name -> array over output rows), ``events`` (list of
    dicts), ``summary`` (dict), the ``model``, and the coordinates ``q``/``qd`` per row."""

    model: Model
    columns: dict[str, np.ndarray]
    events: list[dict[str, Any]]
    summary: dict[str, Any]
    q: np.ndarray
    qd: np.ndarray
    title: str | None = None
    storage: Any = field(default=None, repr=False, compare=False)  # streamed files (output.stream)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        return self.columns["t_s"]

    @property
    def lock_events(self) -> list[dict[str, Any]]:
        """The latch events: plastic locks, compliant latches' engagements, and a stop at the first."""
        return [e for e in self.events if e["kind"] in ("lock", "engage", "stop")]

    def to_dataframe(self):
        """The time series as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.columns)

    def to_dataset(self):
        """The time series as an xarray Dataset (dimension ``row``; ``t_s`` a coordinate)."""
        import xarray as xr

        series, attrs = self._file_content()
        data_vars = {name: (dims, data, {"units": unit}) for name, dims, data, unit in series}
        ds = xr.Dataset(data_vars, coords={"t_s": ("row", self.t, {"units": "s"})})
        ds.attrs.update(attrs)
        return ds

    def _file_content(self) -> tuple[list[tuple[str, tuple[str, ...], np.ndarray, str]], dict[str, str]]:
        """What :meth:`to_dataset` and ``results.nc`` hold besides ``t_s``: the variables
        ``(name, dimensions, data, units)`` (every column but ``t_s``, then ``q``, ``qd``)
        and the global attributes."""
        from .config import dumps

        series = [(k, ("row",), v, unit_of(k)) for k, v in self.columns.items() if k != "t_s"]
        series += [("q", ("row", "dof"), self.q, "rad or m (see chain layout)"),
                   ("qd", ("row", "dof"), self.qd, "rad/s or m/s")]
        attrs = {"config_toml": dumps(self.model, self.title), "events_json": json.dumps(self.events),
                 "flexdeploy_version": str(self.summary.get("version", "")),
                 "run_id": str(self.summary.get("run_id", ""))}
        return series, attrs

    def plot(self, what: str = "angles", others=(), labels=None):
        """A matplotlib figure of kind ``what`` (angles, rates, tips, energy, events; see
        :mod:`flexdeploy.plotting`), overlaid with the results in ``others``. In a notebook
        the returned figure displays itself; ``what="all"`` returns a dict kind -> figure."""
        from .plotting import KINDS, figure

        results = [self, *others]
        if what == "all":
            return {k: figure(results, k, labels) for k in KINDS}
        return figure(results, what, labels)

    # ----------------------------------------------------------------- files
    def write(self, outdir: str | Path) -> Path:
        """Write all result files into a new directory that then replaces ``outdir`` whole
        (:func:`check_result_dir` first: ``outdir`` must be new, empty, or a result
        directory). Raises :class:`~flexdeploy.model.ConfigError` for any other ``outdir``."""
        from .config import dumps

        out = Path(outdir)
        check_result_dir("--out", out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.flexdeploy-", dir=out.parent))
        try:
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o777 & ~mask)
            _write_csv(tmp / "timeseries.csv", list(self.columns), list(self.columns.values()))
            ev_cols = _event_columns(self.events)
            with open(tmp / "events.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(ev_cols)
                for e in self.events:
                    w.writerow([_fmt(e.get(c, "")) for c in ev_cols])
            (tmp / "summary.json").write_text(json.dumps(_jsonable(self.summary), indent=2) + "\n")
            (tmp / "config.toml").write_text(dumps(self.model, self.title))
            if self.storage is None:
                _write_netcdf(tmp / "results.nc", self)
            else:  # streamed: the coordinates go as .npy, written from the memory map without a copy
                np.save(tmp / "q.npy", self.q)
                np.save(tmp / "qd.npy", self.qd)
            _replace_dir(tmp, out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return out


def check_result_dir(option: str, out: Path) -> None:
    """Raise :class:`~flexdeploy.model.ConfigError` unless ``out`` may receive a run: it
    does not exist, or is an empty directory, or a flexdeploy result directory holding
    nothing but a run's files and what other commands derived from it (figures, the
    animation, modes), all of which the new run replaces."""
    from .model import ConfigError

    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(out), "exists and is not a directory")
    if out.resolve() in (Path.cwd().resolve(), *Path.cwd().resolve().parents):
        raise ConfigError(option, str(out), "is the working directory or one above it: give a directory for the "
                          "results, e.g. results/")
    if not out.is_dir():
        return
    entries = sorted(p.name for p in out.iterdir() if not p.name.startswith(".flexdeploy-"))
    if not entries:
        return
    if not ((out / "summary.json").is_file() and (out / "config.toml").is_file()):
        raise ConfigError(option, str(out), f"is not empty and not a flexdeploy result directory (it holds "
                          f"{entries[0]!r}): give a new or empty directory")
    foreign = [e for e in entries if e not in RESULT_FILES + DERIVED_FILES]
    if foreign:
        raise ConfigError(option, str(out), f"holds {foreign[0]!r}, which flexdeploy did not write; a new run "
                          "replaces the whole directory: move it away or give another directory")


def _replace_dir(new: Path, out: Path) -> None:
    """Put the directory ``new`` in the place of ``out`` (renames: at no moment does ``out``
    hold a mix of the two)."""
    if not out.exists():
        os.rename(new, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.flexdeploy-old-", dir=out.parent))
    os.rename(out, old / out.name)
    try:
        os.rename(new, out)
    except OSError:
        os.rename(old / out.name, out)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def run_id(rows: np.ndarray) -> str:
    """A hash of the output rows of a run (``timeseries.csv``'s numbers): the same run gives
    the same id, and the files of one run carry it (summary.json, results.nc)."""
    h = hashlib.sha256()
    for a in range(0, len(rows), 4096):  # (a streamed series is read a block at a time, never copied whole)
        h.update(memoryview(np.ascontiguousarray(rows[a:a + 4096], dtype=np.float64)).cast("B"))
    return h.hexdigest()[:16]


def _write_netcdf(path: Path, result: Result) -> None:
    """``results.nc``: the file xarray writes for :meth:`Result.to_dataset` (``engine=
    "scipy"``), byte for byte (tests/test_results_api.py), by
    :func:`flexdeploy.netcdf3.write_netcdf3`, without importing xarray, pandas or scipy: a
    dimension ``row`` (and ``dof``), ``q``, ``qd`` and every column but ``t_s`` as variables
    with ``units``, ``coordinates = "t_s"`` and a NaN ``_FillValue`` (xarray's encoding),
    ``t_s`` with its units and fill value, the global attributes as UTF-8 text. Every
    variable is written as float64, as ``simulate`` and :func:`load` make them (xarray would
    keep another dtype of a hand-made result). netCDF 3 cannot hold a fixed dimension of
    length 0 beside others (it would be the record dimension): such a result goes through
    xarray."""
    from .netcdf3 import write_netcdf3

    m, n_dof = np.shape(result.q)
    if m == 0 or n_dof == 0:
        result.to_dataset().to_netcdf(path, engine="scipy")
        return
    series, attrs = result._file_content()
    variables = [(name, dims, data, {"units": unit.encode("utf-8"), "coordinates": b"t_s", "_FillValue": np.nan})
                 for name, dims, data, unit in series]
    variables.append(("t_s", ("row",), result.t, {"units": b"s", "_FillValue": np.nan}))
    write_netcdf3(path, {"row": m, "dof": n_dof}, {k: v.encode("utf-8") for k, v in attrs.items()}, variables)


def _read_coordinates(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """``(q, qd, run_id)`` of a ``results.nc`` (:func:`_write_netcdf`, or xarray's own), the
    coordinates as native float64 arrays (netCDF stores big-endian, and scipy returns it so)."""
    from scipy.io import netcdf_file

    with netcdf_file(path, "r", mmap=False) as f:
        rid = getattr(f, "run_id", b"")
        return (np.array(f.variables["q"][:], dtype=np.float64),
                np.array(f.variables["qd"][:], dtype=np.float64),
                rid.decode("utf-8") if isinstance(rid, bytes) else str(rid))


def _fmt(v: Any) -> str:
    if isinstance(v, np.generic):  # numpy >= 2 reprs scalars as "np.float64(...)"
        v = v.item()
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _write_csv(path: Path, names: list[str], columns: list[np.ndarray], rows_per_chunk: int = 20000) -> None:
    """CSV of equal-length columns, each float in the shortest form that reads back to the
    same float64 (``repr``), the :data:`INTEGER_COLUMNS` as integers; a chunk of rows at a
    time (bounded memory for long, streamed series)."""
    ints = [k for k, name in enumerate(names) if name in INTEGER_COLUMNS]
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        m = len(columns[0]) if columns else 0
        for a in range(0, m, rows_per_chunk):
            chunk = [np.asarray(c[a:a + rows_per_chunk], dtype=np.float64).tolist() for c in columns]
            for k in ints:
                chunk[k] = [int(v) for v in chunk[k]]
            f.writelines(",".join(map(repr, row)) + "\n" for row in zip(*chunk))


def _event_columns(events: list[dict]) -> list[str]:
    cols = ["t_s", "joint", "kind"]
    for e in events:
        for k in e:
            if k not in cols:
                cols.append(k)
    return cols


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def load(directory: str | Path) -> Result:
    """Load a result directory written by ``flexdeploy run`` (or :meth:`Result.write`), in
    memory or streamed alike; raises :class:`~flexdeploy.model.ConfigError` if its files do
    not belong together (another run's ``results.nc``, series of other lengths)."""
    from .config import model_from_dict, read_toml
    from .model import ConfigError

    d = Path(directory)
    data = read_toml(d / "config.toml")
    model = model_from_dict(data)
    with open(d / "timeseries.csv") as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(d / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    columns = {k: (arr[:, i].astype(np.int64) if k in INTEGER_COLUMNS else arr[:, i]) for i, k in enumerate(names)}
    summary = json.loads((d / "summary.json").read_text())
    events = summary.get("events", [])
    q = qd = np.zeros((arr.shape[0], 0))
    nc = d / "results.nc"
    if nc.exists():
        q, qd, nc_id = _read_coordinates(nc)
        if nc_id != str(summary.get("run_id", "")):
            raise ConfigError("RESULT_DIR", str(d), f"results.nc is of another run (run_id {nc_id or 'none'} against "
                              f"{summary.get('run_id', 'none')} in summary.json)")
    elif (d / "q.npy").exists():  # a streamed run
        q = np.load(d / "q.npy", mmap_mode="r")
        qd = np.load(d / "qd.npy", mmap_mode="r")
    for name, a in (("q", q), ("qd", qd)):
        if a.shape[1] and (a.shape[0] != arr.shape[0] or a.shape[1] != summary.get("n_dof", a.shape[1])):
            raise ConfigError("RESULT_DIR", str(d), f"its files do not belong together ({name} has {a.shape[0]} rows "
                              f"of {a.shape[1]} coordinates, timeseries.csv {arr.shape[0]} rows, summary.json "
                              f"{summary.get('n_dof')} coordinates)")
    return Result(model=model, columns=columns, events=events, summary=summary, q=q, qd=qd,
                  title=data.get("title"))
