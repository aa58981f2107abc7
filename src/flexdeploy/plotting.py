"""Publication-quality figures of one or several results (matplotlib, Agg, imported lazily).

Kinds (:data:`KINDS`):

* ``angles`` - joint angles ``theta_i`` [deg], one panel per joint;
* ``rates`` - joint rates ``omega_i`` [deg/s], one panel per joint;
* ``tips`` - tip deflection ``w_i(l_i)`` [mm] in link ``i``'s own (floating) frame, one
  panel per link;
* ``energy`` - kinetic, strain, spring (and gravity, damped, when present) energy, the work
  of the joint torques and the energy lost at locks [J]; below it the energy-balance residual;
* ``events`` - per latch event (a plastic lock or a compliant latch's engagement): its time
  [s], the kinetic energy the impact dissipates [J], the angular impulse carried by a plastic
  latch [N m s] and the peak torque of a compliant one [N m].

Every time plot shades the phases (phase ``k`` lies between lock ``k - 1`` and lock ``k``)
of the first result and marks each result's lock instants with a dashed line in that
result's colour; the lock and phase labels above the top panel are stacked in rows where
they would overlap (:func:`_stack_labels`). Several results are overlaid (one colour each)
with a legend below the panels, never on the data. Energies and impulses are given in the
SI prefix that suits their values and every axis has plain tick labels (no offset, no
common factor).

The figures are :class:`matplotlib.figure.Figure` objects on an Agg canvas, made without
``pyplot``: nothing global is touched, and in a notebook a returned figure displays itself.

    >>> from flexdeploy.plotting import figure, save_figures
    >>> fig = figure([result], "angles")                       # doctest: +SKIP
    >>> save_figures([r1, r2], "all", "figs/", labels=["a", "b"])  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

KINDS = ("angles", "rates", "tips", "energy", "events")
FORMATS = ("png", "svg")

_STYLE = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.3,
    "savefig.bbox": "tight",
    "svg.fonttype": "none",
}
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
_LINESTYLES = ("-", "--", ":", "-.")
_PHASE_FILL = ("#ffffff", "#eef3fa")
_WIDTH_IN = 6.5


def _new_figure(n_panels: int, height_per_panel: float = 1.9, sharex: bool = True):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(_WIDTH_IN, 0.7 + height_per_panel * n_panels), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_panels, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def _labels(results: Sequence[Any], labels: Sequence[str] | None) -> list[str]:
    if labels is not None:
        if len(labels) != len(results):
            raise ValueError(f"{len(labels)} labels for {len(results)} results")
        return list(labels)
    out = []
    for k, r in enumerate(results):
        out.append(r.title if (r.title and len(results) == 1) else f"run {k + 1}" if not r.title else r.title)
    if len(set(out)) < len(out):
        out = [f"{lab} ({k + 1})" for k, lab in enumerate(out)]
    return out


def _phase_spans(result) -> list[tuple[int, float, float]]:
    t = np.asarray(result.t, float)
    ph = np.asarray(result["phase"], float).astype(int)
    spans = []
    start = 0
    for k in range(1, t.size + 1):
        if k == t.size or ph[k] != ph[start]:
            t_end = t[k] if k < t.size else t[-1]
            spans.append((int(ph[start]), float(t[start]), float(t_end)))
            start = k
    return spans


def _decorate_time_axes(axes, results, labels) -> list[list]:
    """Shade the first result's phases, mark every result's locks, label the x axis; returns the
    label bands above the top panel (lock labels, phase labels) for :func:`_stack_labels`."""
    spans = _phase_spans(results[0])
    for ax in axes:
        for phase, a, b in spans:
            ax.axvspan(a, b, color=_PHASE_FILL[(phase - 1) % 2], zorder=0, lw=0)
        for k, r in enumerate(results):
            for e in r.lock_events:
                ax.axvline(float(e["t_s"]), color=_COLORS[k % len(_COLORS)], ls=(0, (4, 2)), lw=0.9, zorder=1)
    top = axes[0]
    trans = top.get_xaxis_transform()
    above = {"xycoords": trans, "xytext": (0, 0), "textcoords": "offset points", "ha": "center", "va": "bottom"}
    lock_labels = [top.annotate(f"J{int(e['joint'])} {e['kind']}", (float(e["t_s"]), 1.0), fontsize=7,
                                color=_COLORS[k % len(_COLORS)], **above)
                   for k, r in enumerate(results) for e in r.lock_events]
    phase_labels = []
    if len(spans) > 1:
        phase_labels = [top.annotate(f"phase {phase}", (0.5 * (a + b), 1.0), fontsize=7.5, color="0.35", **above)
                        for phase, a, b in spans]
    t0 = min(float(r.t[0]) for r in results)
    t1 = max(float(r.t[-1]) for r in results)
    axes[-1].set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
    axes[-1].set_xlabel("time $t$ [s]")
    return [lock_labels, phase_labels]


_LABEL_GAP_PT = 3.0  # least horizontal gap between two labels in one row [pt]


def _stack_labels(fig, bands: list[list], base_pt: float = 2.0) -> None:
    """Lift the labels above the top panel into rows so that no two overlap: each band (a list
    of annotations at ``y = 1`` of the axes, offset in points) gets as many rows as it needs,
    the first band lowest; a label goes into the lowest row of its band where it clears the
    labels already there by :data:`_LABEL_GAP_PT`."""
    if not any(bands):
        return
    fig.canvas.draw()  # the layout: where the labels fall and how wide they are
    renderer = fig.canvas.get_renderer()
    px_per_pt = fig.dpi / 72.0
    level = base_pt
    for band in bands:
        if not band:
            continue
        boxes = [(lab.get_window_extent(renderer), lab) for lab in band]
        row_ends: list[float] = []  # right edge [px] of the last label in each row
        height = max(bb.height for bb, _ in boxes) / px_per_pt
        for bb, lab in sorted(boxes, key=lambda item: item[0].x0):
            row = next((i for i, end in enumerate(row_ends) if bb.x0 >= end + _LABEL_GAP_PT * px_per_pt),
                       len(row_ends))
            if row == len(row_ends):
                row_ends.append(bb.x1)
            row_ends[row] = bb.x1
            lab.xyann = (0.0, level + row * (height + 1.0))
        level += len(row_ends) * (height + 1.0) + 2.0


def _results_legend(fig, handles) -> None:
    """The legend of several results, below the panels (never on the data)."""
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), frameon=False)


# (least |value|, scale, prefix): the first row the largest |value| reaches is used
_PREFIXES = ((1e4, 1e-3, "k"), (1.0, 1.0, ""), (1e-3, 1e3, "m"), (1e-6, 1e6, "\u00b5"), (1e-9, 1e9, "n"),
             (1e-12, 1e12, "p"), (0.0, 1e15, "f"))


def _prefixed(values, unit: str) -> tuple[float, str]:
    """``(scale, prefix + unit)`` that brings the largest ``|value|`` to between 1 and 10 000
    (``unit`` itself when every value is zero), so that no axis needs a common factor."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    big = float(np.max(np.abs(v))) if v.size else 0.0
    if big == 0.0:
        return 1.0, unit
    scale, prefix = next((sc, pre) for least, sc, pre in _PREFIXES if big >= least)
    return scale, prefix + unit


def _plain_tick_labels(fig) -> None:
    """Plain numbers on every axis: no offset (``+2.9``) and no common factor (``1e-8``)."""
    from matplotlib.ticker import ScalarFormatter

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            fmt = axis.get_major_formatter()
            if isinstance(fmt, ScalarFormatter):
                fmt.set_useOffset(False)
                fmt.set_scientific(False)


def _series_figure(results, labels, pattern: str, ylabel: str, scale: float = 1.0, title: str = ""):
    n = max(r.model.n_links for r in results)
    fig, axes = _new_figure(n)
    for i in range(1, n + 1):
        ax = axes[i - 1]
        for k, r in enumerate(results):
            col = pattern.format(i=i)
            if col in r.columns:
                ax.plot(r.t, np.asarray(r[col]) * scale, color=_COLORS[k % len(_COLORS)], label=labels[k])
            else:  # keep the legend order when a result has fewer links
                ax.plot([], [], color=_COLORS[k % len(_COLORS)], label=labels[k])
        ax.set_ylabel(ylabel.format(i=i))
    bands = _decorate_time_axes(axes, results, labels)
    if len(results) > 1:
        _results_legend(fig, axes[0].lines[: len(results)])
    fig.suptitle(title if len(results) > 1 or not results[0].title else f"{title}\n{results[0].title}",
                 fontsize=9.5)
    _plain_tick_labels(fig)
    _stack_labels(fig, bands)
    return fig


_ENERGY = (
    ("energy_kinetic_j", "kinetic $T$"),
    ("energy_strain_j", "strain $U$"),
    ("energy_spring_j", "springs $V_s$"),
    ("energy_latch_j", "latch springs $V_L$"),
    ("energy_gravity_j", "gravity $V_g$"),
    ("work_torque_j", "work of joint torques $W$"),
    ("energy_lost_j", "lost at locks"),
    ("energy_damped_j", "damped"),
    ("energy_hinge_damped_j", "hinge dampers"),
    ("energy_latch_dissipated_j", "latch dampers"),
)


def _energy_figure(results, labels):
    fig, (ax, axr) = _new_figure(2)
    shown = []
    for c, (col, name) in enumerate(_ENERGY):
        if not any(col in r.columns and np.any(np.asarray(r[col]) != 0) for r in results):
            continue
        shown.append((col, name, _COLORS[c % len(_COLORS)]))
    scale, unit = _prefixed(np.concatenate([np.asarray(r[col], float) for r in results for col, _n, _c in shown
                                            if col in r.columns] + [np.zeros(1)]), "J")
    rscale, runit = _prefixed(np.concatenate([np.asarray(r["energy_residual_j"], float) for r in results]), "J")
    for k, r in enumerate(results):
        ls = _LINESTYLES[k % len(_LINESTYLES)]
        for col, _name, color in shown:
            if col in r.columns:
                ax.plot(r.t, scale * np.asarray(r[col], float), color=color, ls=ls)
        axr.plot(r.t, rscale * np.asarray(r["energy_residual_j"], float), color="0.2", ls=ls)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=color, label=name) for _c, name, color in shown]
    if len(results) > 1:
        handles += [Line2D([], [], color="0.2", ls=_LINESTYLES[k % len(_LINESTYLES)], label=labels[k])
                    for k in range(len(results))]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), frameon=False)
    ax.set_ylabel(f"energy [{unit}]")
    axr.set_ylabel(f"balance residual [{runit}]")
    bands = _decorate_time_axes([ax, axr], results, labels)
    title = "Energies"
    fig.suptitle(title if len(results) > 1 or not results[0].title else f"{title}\n{results[0].title}",
                 fontsize=9.5)
    _plain_tick_labels(fig)
    _stack_labels(fig, bands)
    return fig


_EVENT_QUANTITIES = (("t_s", "lock time", "s"), ("energy_lost_j", "energy lost", "J"),
                     ("latch_angular_impulse_nms", "latch impulse", "N m s"),
                     ("peak_latch_torque_nm", "peak latch torque", "N m"))


def _events_figure(results, labels):
    n_ev = max((len(r.lock_events) for r in results), default=0)
    if n_ev == 0:
        fig, (ax,) = _new_figure(1, 1.6)
        ax.text(0.5, 0.5, "no lock events", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    fig, axes = _new_figure(len(_EVENT_QUANTITIES), 1.6)
    width = 0.8 / len(results)
    from matplotlib.patches import Patch

    def values(r, key):
        return np.array([float(e[key]) if e.get(key) is not None else np.nan for e in r.lock_events])

    # the m-th lock of every result at the same joint: the joint names the tick, else each marker
    joints_at = [{int(r.lock_events[m]["joint"]) for r in results if m < len(r.lock_events)} for m in range(n_ev)]
    same_joints = all(len(js) == 1 for js in joints_at)
    scales = {}
    for key, name, unit in _EVENT_QUANTITIES:
        scale, pre_unit = (1.0, unit) if key == "t_s" else _prefixed(
            np.concatenate([values(r, key) for r in results]), unit)
        scales[key] = (scale, f"{name} [{pre_unit}]")
    for k, r in enumerate(results):
        color = _COLORS[k % len(_COLORS)]
        x = np.arange(len(r.lock_events)) - 0.4 + width * (k + 0.5)
        for ax, (key, _name, _unit) in zip(axes, _EVENT_QUANTITIES):
            vals = scales[key][0] * values(r, key)
            if key == "t_s":  # a time is a position, not an amount: a marker, not a bar
                ax.plot(x, vals, "o", color=color, ms=5)
                for xi, v, e in zip(x, vals, r.lock_events):
                    text = f"{v:.4f} s" if same_joints else f"J{int(e['joint'])}: {v:.4f} s"
                    ax.annotate(text, (xi, v), xytext=(0, 5), textcoords="offset points", ha="center", fontsize=7)
            else:
                bars = ax.bar(x, np.nan_to_num(vals), width=0.92 * width, color=color)
                ax.bar_label(bars, labels=["-" if np.isnan(v) else f"{v:.3g}" for v in vals], fontsize=7, padding=1)
    ticks = [f"lock {m + 1}: joint {min(js)}" if same_joints else f"lock {m + 1}" for m, js in enumerate(joints_at)]
    for ax, (key, _name, _unit) in zip(axes, _EVENT_QUANTITIES):
        ax.set_ylabel(scales[key][1])
        if key != "t_s":
            ax.axhline(0.0, color="0.3", lw=0.6)
        ax.grid(axis="x", visible=False)
    for ax in axes:
        ax.margins(y=0.2)
    axes[-1].set_xticks(np.arange(n_ev), ticks)
    axes[-1].set_xlabel("lock event (in order of occurrence)")
    axes[-1].set_xlim(-0.5, n_ev - 0.5)
    if len(results) > 1:
        _results_legend(fig, [Patch(color=_COLORS[k % len(_COLORS)], label=labels[k]) for k in range(len(results))])
    fig.suptitle("Lock events" if len(results) > 1 or not results[0].title
                 else f"Lock events\n{results[0].title}", fontsize=9.5)
    _plain_tick_labels(fig)
    return fig


def figure(results, what: str = "angles", labels: Sequence[str] | None = None):
    """One figure of kind ``what`` (see :data:`KINDS`) for a result or a list of results."""
    import matplotlib

    if not isinstance(results, (list, tuple)):
        results = [results]
    if not results:
        raise ValueError("no results to plot")
    if what not in KINDS:
        raise ValueError(f"what = {what!r}: must be one of {', '.join(KINDS)}")
    labs = _labels(results, labels)
    with matplotlib.rc_context(_STYLE):
        if what == "angles":
            return _series_figure(results, labs, "theta_{i}_deg", r"$\theta_{i}$ [deg]", title="Joint angles")
        if what == "rates":
            return _series_figure(results, labs, "omega_{i}_deg_s", r"$\dot\theta_{i}$ [deg/s]", title="Joint rates")
        if what == "tips":
            return _series_figure(results, labs, "tip_w_{i}_m", r"$w_{i}(l_{i})$ [mm]", scale=1e3,
                                  title="Tip deflection of each link in its own frame")
        if what == "energy":
            return _energy_figure(results, labs)
        return _events_figure(results, labs)


def kinds(what: str) -> tuple[str, ...]:
    """``("angles",)`` for ``"angles"``, all of :data:`KINDS` for ``"all"``."""
    if what == "all":
        return KINDS
    if what not in KINDS:
        raise ValueError(f"what = {what!r}: must be one of {', '.join(KINDS + ('all',))}")
    return (what,)


def save_figures(results, what: str = "all", out: str | Path = "figures", fmt: str = "png",
                 labels: Sequence[str] | None = None, dpi: int = 200) -> list[Path]:
    """Render and write ``out/<kind>.<fmt>`` for each kind; each file is written under a
    temporary name first and renamed, and all figures are rendered before any is renamed."""
    import os
    import tempfile

    if fmt not in FORMATS:
        raise ValueError(f"fmt = {fmt!r}: must be one of {', '.join(FORMATS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".flexdeploy-plot-", dir=out))
    written = []
    try:
        staged = []
        for kind in kinds(what):
            fig = figure(results, kind, labels)
            with __import__("matplotlib").rc_context(_STYLE):
                fig.savefig(tmp / f"{kind}.{fmt}", dpi=dpi, format=fmt)
            staged.append(kind)
        for kind in staged:
            os.replace(tmp / f"{kind}.{fmt}", out / f"{kind}.{fmt}")
            written.append(out / f"{kind}.{fmt}")
    finally:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return written
