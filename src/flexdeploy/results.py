"""Results: the in-memory :class:`Result`, its files, and :func:`load`.

Files written by :meth:`Result.write` (all written to temporary names first, then moved
into place, so a directory never holds a half-written set):

* ``timeseries.csv`` - one row per output time (two rows at a lock instant: just before
  and just after); columns from :func:`column_names`;
* ``events.csv`` - one row per event (``t_s, joint, kind, ...``);
* ``summary.json`` - events, max |tip w| per link and phase, steps, Newton iterations,
  ``wall_s``, energy residual, version;
* ``config.toml`` - the fully resolved configuration (runs repeat exactly from it);
* ``results.nc`` - NetCDF (v3, 64-bit offsets) with the same series plus the generalized
  coordinates ``q``, ``qd``, units as attributes and the configuration as an attribute:
  the file ``to_dataset().to_netcdf(path, engine="scipy")`` writes, byte for byte, by
  ``scipy.io.netcdf_file`` directly (:func:`_write_netcdf`: importing xarray and pandas
  took 0.5-0.7 s of a cold ``flexdeploy run``);
  for a streamed run (``output.stream = true``) ``q.npy`` and ``qd.npy`` instead, written
  from the memory-mapped series without loading them.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .model import Model

UNITS = {
    "t_s": "s", "phase": "1", "_deg_s": "deg/s", "_deg": "deg", "_m_s": "m/s", "_m": "m",
    "_nms": "N m s", "_nm": "N m", "_j": "J",
}


def column_names(n: int) -> list[str]:
    """Time-series columns for ``n`` links (the public interface; docs/theory.md §Outputs)."""
    names = ["t_s", "phase"]
    for pat in ("theta_{i}_deg", "omega_{i}_deg_s", "tip_w_{i}_m", "tip_wdot_{i}_m_s",
                "tip_x_{i}_m", "tip_y_{i}_m", "root_moment_{i}_nm"):
        names += [pat.format(i=i) for i in range(1, n + 1)]
    names += ["energy_kinetic_j", "energy_strain_j", "energy_spring_j", "work_torque_j",
              "energy_lost_j", "energy_gravity_j", "energy_damped_j", "energy_residual_j",
              "angular_momentum_nms"]
    return names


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
        return [e for e in self.events if e["kind"] in ("lock", "stop")]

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
                 "flexdeploy_version": str(self.summary.get("version", ""))}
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
        """Write all result files into ``outdir`` atomically (temporary names, then rename)."""
        from .config import dumps

        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".flexdeploy-", dir=out))
        try:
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
            for p in tmp.iterdir():
                os.replace(p, out / p.name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return out


def _write_netcdf(path: Path, result: Result) -> None:
    """``results.nc``: the file xarray writes for :meth:`Result.to_dataset` (``engine=
    "scipy"``), byte for byte (tests/test_results_api.py), by ``scipy.io.netcdf_file``
    without importing xarray and pandas: a dimension ``row`` (and ``dof``), ``q``, ``qd``
    and every column but ``t_s`` as variables with ``units``, ``coordinates = "t_s"`` and a
    NaN ``_FillValue`` (xarray's encoding), ``t_s`` with its units and fill value, the
    global attributes as UTF-8 text. Every variable is written as float64, as ``simulate``
    and :func:`load` make them (xarray would keep another dtype of a hand-made result).
    netCDF 3 cannot hold a fixed dimension of length 0 beside others (it would be the
    record dimension): such a result goes through xarray."""
    from scipy.io import netcdf_file

    m, n_dof = np.shape(result.q)
    if m == 0 or n_dof == 0:
        result.to_dataset().to_netcdf(path, engine="scipy")
        return
    series, attrs = result._file_content()
    # (scipy lays the variables out by shape, larger first, as xarray's file has them)
    series.append(("t_s", ("row",), result.t, "s"))
    with netcdf_file(path, "w", version=2) as f:
        f.createDimension("row", m)
        f.createDimension("dof", n_dof)
        for k, v in attrs.items():
            setattr(f, k, v.encode("utf-8"))
        for name, dims, data, unit in series:
            var = f.createVariable(name, "d", dims)
            var[:] = data
            var.units = unit.encode("utf-8")
            if name != "t_s":
                var.coordinates = b"t_s"
            var._FillValue = np.float64(np.nan)


def _read_coordinates(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(q, qd)`` of a ``results.nc`` (:func:`_write_netcdf`, or xarray's own), as native
    float64 arrays (netCDF stores big-endian, and scipy returns it so)."""
    from scipy.io import netcdf_file

    with netcdf_file(path, "r", mmap=False) as f:
        return (np.array(f.variables["q"][:], dtype=np.float64),
                np.array(f.variables["qd"][:], dtype=np.float64))


def _fmt(v: Any) -> str:
    if isinstance(v, np.generic):  # numpy >= 2 reprs scalars as "np.float64(...)"
        v = v.item()
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _write_csv(path: Path, names: list[str], columns: list[np.ndarray], rows_per_chunk: int = 20000) -> None:
    """CSV of equal-length columns, a chunk of rows at a time (bounded memory for long,
    streamed series)."""
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        m = len(columns[0]) if columns else 0
        for a in range(0, m, rows_per_chunk):
            buf = io.StringIO()
            np.savetxt(buf, np.column_stack([c[a:a + rows_per_chunk] for c in columns]), delimiter=",", fmt="%.12g")
            f.write(buf.getvalue())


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
    """Load a result directory written by ``flexdeploy run`` (or :meth:`Result.write`)."""
    from .config import model_from_dict, read_toml

    d = Path(directory)
    data = read_toml(d / "config.toml")
    model = model_from_dict(data)
    with open(d / "timeseries.csv") as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(d / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    columns = {k: arr[:, i] for i, k in enumerate(names)}
    summary = json.loads((d / "summary.json").read_text())
    events = summary.get("events", [])
    q = qd = np.zeros((arr.shape[0], 0))
    nc = d / "results.nc"
    if (d / "q.npy").exists() and not nc.exists():  # a streamed run
        q = np.load(d / "q.npy", mmap_mode="r")
        qd = np.load(d / "qd.npy", mmap_mode="r")
    elif nc.exists():
        q, qd = _read_coordinates(nc)
    return Result(model=model, columns=columns, events=events, summary=summary, q=q, qd=qd,
                  title=data.get("title"))
