"""Figures of a sweep directory (``flexdeploy plot DIR`` on a directory written by ``flexdeploy sweep``).

* ``vs_<parameter>.<fmt>`` - every result against each parameter (one panel per result);
* ``heatmap_<p1>__<p2>.<fmt>`` - grid sweeps with two or more parameters: each result
  over two of them (any others at their middle value);
* ``distributions.<fmt>`` - monte-carlo and latin-hypercube: a histogram of each result
  with its empirical CDF.

The nominal case (the base configuration) is marked (a star, or a dashed line); failed
cases are drawn apart: red crosses on a strip below the data, grey cells in a heat map,
and counted in the titles. Results that are the same in every case (such as a rigid
link's zero tip deflection) or never defined (a rigid link's root moment) are left out.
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
    (r"energy_lost_j", "energy lost in latches [{unit}]"),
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


def _results(ds) -> list[str]:
    """The result variables worth a panel: defined somewhere and not the same everywhere."""
    names = []
    ok = ds["status"].values == "ok"
    for name in ds.data_vars:
        if name in ("status", "error", "steps", "wall_s"):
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
    fig = Figure(figsize=(4.2 * cols, 3.3 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _numeric(values) -> bool:
    return np.asarray(values).dtype.kind in "iuf"


def _vs_parameter(ds, key: str, names, nominal: dict, n_failed: int):
    ok = ds["status"].values == "ok"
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
            ax.set_xticks(range(len(cats)), [str(c) for c in cats])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{ds.attrs.get('sweep_title') or 'sweep'}: results against {key}"
                 + (f" ({n_failed} failed, crosses on the axis)" if n_failed else ""), fontsize=10)
    fig.tight_layout()
    return fig


def _heatmap(grid, keys, pair, names, nominal: dict):
    import matplotlib

    k1, k2 = pair
    sel = {k: grid[k].values[len(grid[k]) // 2] for k in keys if k not in pair}
    sub = grid.sel(sel) if sel else grid
    fig, axes = _panels(len(names))
    x, y = np.asarray(sub[k2].values), np.asarray(sub[k1].values)
    for ax, name in zip(axes, names):
        z = np.asarray(sub[name].transpose(k1, k2).values, float) * _scale(name, grid)
        failed = np.asarray(sub["status"].transpose(k1, k2).values) != "ok"
        z = np.where(failed, np.nan, z)
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.8")
        im = ax.imshow(z, origin="lower", aspect="auto", cmap=cmap)
        fig.colorbar(im, ax=ax, label=label(name, grid))
        for i, j in zip(*np.nonzero(failed)):
            ax.plot(j, i, "x", color="red", ms=8)
        ax.set_xticks(range(len(x)), [f"{v:.4g}" if _numeric(x) else str(v) for v in x], rotation=45, fontsize=7)
        ax.set_yticks(range(len(y)), [f"{v:.4g}" if _numeric(y) else str(v) for v in y], fontsize=7)
        ax.set_xlabel(k2)
        ax.set_ylabel(k1)
        xn, yn = nominal["parameters"].get(k2), nominal["parameters"].get(k1)
        if xn is not None and yn is not None and _numeric(x) and _numeric(y) and len(x) > 1 and len(y) > 1:
            ax.plot(np.interp(xn, x, np.arange(len(x)), left=np.nan, right=np.nan),
                    np.interp(yn, y, np.arange(len(y)), left=np.nan, right=np.nan),
                    "*", ms=13, color="C3", mec="k", mew=0.6)
    others = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in sel.items())
    fig.suptitle(f"{k1} x {k2}" + (f" ({others})" if others else "")
                 + "; nominal: star, failed: grey with a cross", fontsize=10)
    fig.tight_layout()
    return fig


def _distributions(ds, names, nominal: dict, n_failed: int):
    ok = ds["status"].values == "ok"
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
        p5, p50, p95 = np.percentile(v, [5, 50, 95])
        ax.set_title(f"median {p50:.4g}, 5-95 % {p5:.4g} to {p95:.4g}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    n_ok = int(ok.sum())
    fig.suptitle(f"{ds.attrs.get('sweep_title') or 'sweep'}: {n_ok} cases"
                 + (f"; {n_failed} failed, not in the histograms" if n_failed else ""), fontsize=10)
    fig.tight_layout()
    return fig


def sweep_figures(directory: str | Path) -> dict[str, object]:
    """The figures of a sweep directory, by file stem (see the module docstring)."""
    from .sweep_run import load_sweep

    ds = load_sweep(directory)
    keys = json.loads(ds.attrs["sweep_parameters_json"])
    nominal = json.loads(ds.attrs.get("sweep_nominal_json", "{}")) or {"parameters": {}}
    names = _results(ds)
    if not names:
        raise ConfigError("SWEEP_DIR", str(directory), "has no result that varies over its ok cases (nothing to plot)")
    n_failed = int((ds["status"].values != "ok").sum())
    figs: dict[str, object] = {}
    for key in keys:
        figs[f"vs_{_safe(key)}"] = _vs_parameter(ds, key, names, nominal, n_failed)
    mode = ds.attrs.get("sweep_mode")
    if mode == "grid" and len(keys) >= 2:
        grid = load_sweep(directory, grid=True)
        for a in range(len(keys)):
            for b in range(a + 1, len(keys)):
                figs[f"heatmap_{_safe(keys[a])}__{_safe(keys[b])}"] = _heatmap(grid, keys, (keys[a], keys[b]),
                                                                                names, nominal)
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
