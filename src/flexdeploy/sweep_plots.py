"""Figures of a sweep directory (``flexdeploy plot DIR`` on a directory written by ``flexdeploy sweep``).

* ``vs_<parameter>.<fmt>`` - every result against each parameter (one panel per result);
* ``heatmap_<p1>__<p2>.<fmt>`` - grid sweeps with two or more parameters: each result
  over two of them (any others at their middle value);
* ``distributions.<fmt>`` - monte-carlo and latin-hypercube: a histogram of each result
  with its empirical CDF.

The nominal case (the base configuration) is marked (a star, or a dashed line); failed
cases are drawn apart: red crosses on a strip below the data, grey cells in a heat map,
and counted in the titles (cases with a ``warning`` verdict are data like ``ok`` ones).
Results that are the same in every case (such as a rigid link's zero tip deflection) or
never defined (a rigid link's root moment) are left out. Legends sit below the panels;
the figures are drawn without numpy or matplotlib warnings (an empty or all-NaN result is
simply not drawn).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .model import ConfigError

_LABELS = (
    (r"lock_time_(\d+)_s", "lock time, joint {0} [s]"),
    (r"theta_(\d+)_final_deg", "final angle, joint {0} [deg]"),
    (r"max_tip_w_(\d+)_m", "peak |tip w|, link {0} [mm]"),
    (r"max_root_moment_(\d+)_nm", "peak |root moment|, link {0} [N m]"),
    (r"max_moment_(\d+)_nm", "peak |moment| along link {0} [N m]"),
    (r"max_latch_torque_(\d+)_nm", "peak |latch torque|, joint {0} [N m]"),
    (r"max_drive_torque_(\d+)_nm", "peak |drive torque|, joint {0} [N m]"),
    (r"energy_lost_j", "energy lost in latches [{unit}]"),
    (r"energy_latch_dissipated_j", "energy of the latch dampers [J]"),
)


def is_sweep_dir(path: str | Path) -> bool:
    d = Path(path)
    return d.is_dir() and (d / "sweep.toml").is_file() and (d / "cases.csv").is_file()


def _energy_unit(ds) -> tuple[float, str]:
    """The scale and prefixed unit of the latch energies (no common factor on the axis)."""
    from .plotting import _prefixed

    if "energy_lost_j" not in ds:
        return 1.0, "J"
    return _prefixed(np.asarray(ds["energy_lost_j"].values, float), "J")


def label(name: str, ds=None) -> str:
    for pat, text in _LABELS:
        m = re.fullmatch(pat, name)
        if m:
            return text.format(*m.groups(), unit=_energy_unit(ds)[1] if ds is not None else "J")
    return name


def _scale(name: str, ds=None) -> float:
    if name == "energy_lost_j" and ds is not None:
        return _energy_unit(ds)[0]
    return 1e3 if name.startswith("max_tip_w_") else 1.0


def _ran(ds) -> np.ndarray:
    """The cases that ran to their end (``ok`` or ``warning``), as a mask."""
    return ds["status"].values != "failed"


def _results(ds) -> list[str]:
    """The result variables worth a panel: defined somewhere and not the same everywhere."""
    names = []
    ok = _ran(ds)
    for name in ds.data_vars:
        if name in ("status", "reason", "steps", "wall_s"):
            continue
        v = np.asarray(ds[name].values, float)[ok]
        v = v[np.isfinite(v)]
        if v.size and np.ptp(v) > 1e-12 * max(1.0, np.max(np.abs(v))):
            names.append(name)
    return names


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")


def _panels(n: int):
    """A figure of ``n`` panels, three a row, on an Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = min(3, n)
    rows = -(-n // cols)
    fig = Figure(figsize=(4.2 * cols, 3.3 * rows + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _numeric(values) -> bool:
    return np.asarray(values).dtype.kind in "iuf"


def _legend_below(fig, ax) -> None:
    """The legend of the panels' markers below them (never on the data)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=len(handles), frameon=False, fontsize=8)


def _same_precision(values) -> list[str]:
    """Numbers with one number of decimals, enough to tell their spread apart (three
    significant digits of it); values over more than two decades get three digits each."""
    v = np.asarray(values, float)
    a = np.abs(v[v != 0])
    if a.size > 1 and a.max() > 100 * a.min():  # values over decades (a log grid): three digits each
        return [f"{x:.3g}" for x in v]
    spread = float(np.ptp(v)) if v.size else 0.0
    scale = spread if spread > 0 else float(np.max(np.abs(v), initial=0.0))
    decimals = 0 if scale == 0 else int(min(12, max(0, 2 - np.floor(np.log10(scale)))))
    return [f"{x:.{decimals}f}" for x in v]


MAX_TICK_LABELS = 8


def _ticks(ax, axis: str, values) -> None:
    """Tick labels of a heat map's axis: at most MAX_TICK_LABELS of them (every k-th
    value), numbers at one precision."""
    vals = np.asarray(values)
    text = _same_precision(vals) if _numeric(vals) else [str(v) for v in vals]
    step = -(-len(vals) // MAX_TICK_LABELS)
    where = list(range(0, len(vals), step))
    if axis == "x":
        ax.set_xticks(where, [text[i] for i in where], rotation=30, ha="right", fontsize=7)
    else:
        ax.set_yticks(where, [text[i] for i in where], fontsize=7)


def _title(ds) -> str:
    return ds.attrs.get("sweep_title") or "sweep"


def _failed_note(n_failed: int, how: str) -> str:
    return f"; {n_failed} failed ({how})" if n_failed else ""


def _vs_parameter(ds, key: str, names, nominal: dict, n_failed: int):
    ok = _ran(ds)
    x_all = np.asarray(ds[key].values)
    numeric = _numeric(x_all)
    cats = sorted(set(x_all.tolist())) if not numeric else None
    xpos = x_all.astype(float) if numeric else np.array([cats.index(v) for v in x_all.tolist()], float)
    one = len(json.loads(ds.attrs["sweep_parameters_json"])) == 1
    fig, axes = _panels(len(names))
    x_nom = nominal["parameters"].get(key)
    for ax, name in zip(axes, names):
        y = np.asarray(ds[name].values, float) * _scale(name, ds)
        order = np.argsort(xpos[ok], kind="stable")
        if one:
            ax.plot(xpos[ok][order], y[ok][order], "o-", ms=3.5, lw=1.0, color="C0", label="cases")
        else:
            ax.plot(xpos[ok], y[ok], "o", ms=2.5, alpha=0.5, color="C0", label="cases")
        y_nom = nominal.get("results", {}).get(name)
        if x_nom is not None and y_nom is not None and numeric:
            ax.plot([x_nom], [y_nom * _scale(name, ds)], "*", ms=13, color="C3", mec="k", mew=0.6, label="nominal")
        if (~ok).any():
            ax.plot(xpos[~ok], np.zeros((~ok).sum()), "x", color="red", ms=6,
                    transform=ax.get_xaxis_transform(), clip_on=False, label="failed")
        ax.set_ylabel(label(name, ds))
        ax.set_xlabel(key)
        if cats is not None:
            ax.set_xticks(range(len(cats)), [str(c) for c in cats], rotation=30 if len(cats) > 4 else 0)
        ax.grid(alpha=0.3)
    _legend_below(fig, axes[0])
    fig.suptitle(f"{_title(ds)}: results against {key}" + _failed_note(n_failed, "crosses on the axis"), fontsize=10)
    return fig


def _heatmap(grid, keys, pair, names, nominal: dict, n_failed: int):
    import matplotlib

    k1, k2 = pair
    sel = {k: grid[k].values[len(grid[k]) // 2] for k in keys if k not in pair}
    sub = grid.sel(sel) if sel else grid
    fig, axes = _panels(len(names))
    x, y = np.asarray(sub[k2].values), np.asarray(sub[k1].values)
    for ax, name in zip(axes, names):
        z = np.asarray(sub[name].transpose(k1, k2).values, float) * _scale(name, grid)
        failed = np.asarray(sub["status"].transpose(k1, k2).values) == "failed"
        z = np.where(failed, np.nan, z)
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.8")
        im = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap)
        fig.colorbar(im, ax=ax, label=label(name, grid))
        for i, j in zip(*np.nonzero(failed)):
            ax.plot(j, i, "x", color="red", ms=8)
        _ticks(ax, "x", x)
        _ticks(ax, "y", y)
        ax.set_xlabel(k2)
        ax.set_ylabel(k1)
        xn, yn = nominal["parameters"].get(k2), nominal["parameters"].get(k1)
        if xn is not None and yn is not None and _numeric(x) and _numeric(y) and len(x) > 1 and len(y) > 1:
            ax.plot(np.interp(xn, x, np.arange(len(x)), left=np.nan, right=np.nan),
                    np.interp(yn, y, np.arange(len(y)), left=np.nan, right=np.nan),
                    "*", ms=13, color="C3", mec="k", mew=0.6)
    others = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in sel.items())
    fig.suptitle(f"{_title(grid)}: {k1} x {k2}" + (f" ({others})" if others else "") + "; nominal: star"
                 + _failed_note(n_failed, "grey, with a cross"), fontsize=10)
    return fig


def _distributions(ds, names, nominal: dict, n_failed: int):
    ok = _ran(ds)
    fig, axes = _panels(len(names))
    for ax, name in zip(axes, names):
        v = np.asarray(ds[name].values, float)[ok] * _scale(name, ds)
        v = np.sort(v[np.isfinite(v)])
        ax.hist(v, bins=max(10, min(40, v.size // 12)), color="C0", alpha=0.6)
        ax.set_ylabel("cases")
        ax.set_xlabel(label(name, ds))
        twin = ax.twinx()
        twin.step(v, np.arange(1, v.size + 1) / v.size, where="post", color="k", lw=1.2)
        twin.set_ylim(0, 1.02)
        twin.set_ylabel("empirical CDF")
        y_nom = nominal.get("results", {}).get(name)
        if y_nom is not None:
            ax.axvline(y_nom * _scale(name, ds), color="C3", ls="--", lw=1.3, label="nominal")
        p5, p50, p95 = _same_precision(np.percentile(v, [5, 50, 95]))
        ax.set_title(f"median {p50}, 5-95 % {p5} to {p95}", fontsize=8)
        ax.grid(alpha=0.3)
    _legend_below(fig, axes[0])
    fig.suptitle(f"{_title(ds)}: {int(ok.sum())} cases" + _failed_note(n_failed, "not in the histograms"),
                 fontsize=10)
    return fig


def sweep_figures(directory: str | Path) -> dict[str, object]:
    """The figures of a sweep directory, by file stem (see the module docstring)."""
    from .sweep_table import load_sweep

    ds = load_sweep(directory)
    keys = json.loads(ds.attrs["sweep_parameters_json"])
    nominal = json.loads(ds.attrs.get("sweep_nominal_json", "{}")) or {"parameters": {}}
    names = _results(ds)
    if not names:
        raise ConfigError("SWEEP_DIR", str(directory), "has no result that varies over its ok cases (nothing to plot)")
    n_failed = int((~_ran(ds)).sum())
    figs: dict[str, object] = {}
    for key in keys:
        figs[f"vs_{_safe(key)}"] = _vs_parameter(ds, key, names, nominal, n_failed)
    mode = ds.attrs.get("sweep_mode")
    if mode == "grid" and len(keys) >= 2:
        grid = load_sweep(directory, grid=True)
        for a in range(len(keys)):
            for b in range(a + 1, len(keys)):
                figs[f"heatmap_{_safe(keys[a])}__{_safe(keys[b])}"] = _heatmap(grid, keys, (keys[a], keys[b]),
                                                                                names, nominal, n_failed)
    if mode in ("monte-carlo", "latin-hypercube"):
        figs["distributions"] = _distributions(ds, names, nominal, n_failed)
    from .plotting import _plain_tick_labels

    for fig in figs.values():
        _plain_tick_labels(fig)
    return figs


def save_sweep_figures(directory: str | Path, out: str | Path, fmt: str = "png", dpi: int = 150) -> list[Path]:
    """Render every figure of a sweep directory, then write them into ``out`` (each to a
    temporary name first); the paths written."""
    from .commands._common import atomic_write

    figs = sweep_figures(directory)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, fig in figs.items():
        p = out / f"{stem}.{fmt}"
        atomic_write(p, lambda q, fig=fig: fig.savefig(q, dpi=dpi, format=fmt, bbox_inches="tight"))
        written.append(p)
    return written
