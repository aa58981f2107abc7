"""Reproduction of Na & Kim (2006) §3: every case, Figs. 3-13, the reported numbers.

``run_paper(out, quick)`` simulates the cases below (each an override list on the
embedded benchmark, so ``flexdeploy run --set ...`` repeats any of them exactly), draws
the figures as the paper describes them (rigid dashed, flexible solid, the experiment's
lock point 3.07 s / 58.2 deg marked where the paper plots experimental data; phase-2
figures start at the lock), and writes ``summary.md`` and a self-contained ``report.html``.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import load_model
from .results import Result
from .simulate import simulate

T_END = 5.0  # s: the paper's phase-2 figures cover about 2 s after the lock at ~2.9 s
EXPERIMENT = {"t_lock_s": 3.07, "theta1_deg": 58.2}
PAPER = {"rigid_t": 2.895, "flex_t": 2.921, "rigid_th1": 62.69, "flex_th1": 62.71,
         "tip1_pct": 0.696, "tip2_pct": 0.737}
SR = (1, 2, 5, 10)


def slenderness(s: float, preset: str = "paper-natural") -> list[str]:
    """Overrides that scale t/l by ``s`` with l and A fixed (t x s, width / s, I x s^2)."""
    base, _ = load_model(preset=preset)
    out = []
    for i, lk in enumerate(base.links, start=1):
        out += [f"links.{i}.thickness_m={lk.thickness_m * s!r}", f"links.{i}.width_m={lk.width_m / s!r}"]
    return out


def case_overrides(name: str, quick: bool) -> tuple[str, list[str]]:
    """``(preset, overrides)`` of a named case; ``quick`` coarsens mesh and step."""
    # quick: coarse mesh; the step stays at 1e-3 s because at 2e-3 s the undamped Newmark
    # rule goes energy-unstable after the lock on the stiffer (S.R. x2) links
    num = (["mesh.elements_per_link=2", "mesh.element_order=2", "solver.dt_s=1e-3"] if quick else [])
    num += [f"solver.t_end_s={T_END}"]
    preset = "paper-fitted" if name.startswith("fitted") else "paper-natural"
    if name == "timoshenko-ga":  # the same model, integrated with numerical dissipation
        return preset, ['model.beam_theory="timoshenko"', *num, *GA]
    if name.endswith("rigid"):
        return preset, ['model.beam_theory="rigid"', *num]
    theory, _, sr = name.removeprefix("fitted-").partition("-sr")
    ov = [f'model.beam_theory="{theory}"', *num]
    s = float(sr or 1)
    if s != 1:
        ov += slenderness(s, preset)
    return preset, ov


CASES = ["rigid", "timoshenko", "timoshenko-sr2", "timoshenko-sr5", "timoshenko-sr10",
         "euler-bernoulli-sr2", "fitted-rigid", "fitted-timoshenko", "timoshenko-ga"]
GA = ['solver.scheme="generalized-alpha"', "solver.rho_inf=0.8"]


def run_case(name: str, quick: bool) -> Result:
    preset, ov = case_overrides(name, quick)
    model, title = load_model(preset=preset, overrides=ov)
    r = simulate(model)
    r.title = title
    return r


@dataclass
class Numbers:
    t_lock: float
    theta1: float
    tip1_pct: float
    tip2_pct: float


def numbers(r: Result) -> Numbers:
    ev = r.events[0]
    tips = r.summary["max_abs_tip_deflection_m"]["phase_1"]
    ls = [lk.length_m for lk in r.model.links]
    return Numbers(ev["t_s"], ev["theta_1_deg"], 100 * tips["link_1"] / ls[0], 100 * tips["link_2"] / ls[1])


# ------------------------------------------------------------------ figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _phase(r: Result, k: int) -> np.ndarray:
    return r["phase"] == k


def _fig3(res, plt):
    fig, ax = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for name, style in (("timoshenko", "-"), ("rigid", "--"), ("timoshenko-ga", "-")):
        r = res[name]
        m = _phase(r, 1)
        kw = {"lw": 0.8, "color": "k", "alpha": 0.7} if name == "timoshenko-ga" else {}
        for i in (1, 2):
            ax[0, i - 1].plot(r.t[m], r[f"theta_{i}_deg"][m], style, label=_label(name), **kw)
            ax[1, i - 1].plot(r.t[m], r[f"omega_{i}_deg_s"][m], style, label=_label(name), **kw)
    ax[0, 0].plot([EXPERIMENT["t_lock_s"]], [EXPERIMENT["theta1_deg"]], "k*", ms=10, label="experiment (lock)")
    ax[0, 1].plot([EXPERIMENT["t_lock_s"]], [0.0], "k*", ms=10, label="experiment (lock)")
    for i in (1, 2):
        ax[0, i - 1].set_ylabel(f"theta_{i} [deg]")
        ax[1, i - 1].set_ylabel(f"omega_{i} [deg/s]")
        ax[1, i - 1].set_xlabel("t [s]")
    ax[0, 0].legend()
    fig.suptitle("Fig. 3: joint angles and rates, phase 1")
    return fig


def _tip_fig(res, plt, names, phase, links, title, styles=None, from_lock=False):
    fig, ax = plt.subplots(2, len(links), figsize=(5 * len(links), 7), sharex=True, squeeze=False)
    for k, name in enumerate(names):
        r = res[name]
        m = _phase(r, phase)
        t = r.t[m] - (r.events[0]["t_s"] if from_lock else 0.0)
        for c, i in enumerate(links):
            st = styles[k] if styles else "-"
            kw = {"lw": 0.8, "alpha": 0.8} if name == "timoshenko-ga" else {}
            ax[0, c].plot(t, 1e3 * r[f"tip_w_{i}_m"][m], st, label=_label(name), **kw)
            ax[1, c].plot(t, 1e3 * r[f"tip_wdot_{i}_m_s"][m], st, label=_label(name), **kw)
            ax[0, c].set_ylabel(f"tip deflection w_{i}(l_{i}) [mm]")
            ax[1, c].set_ylabel("tip velocity [mm/s]")
            ax[1, c].set_xlabel("t - t_lock [s]" if from_lock else "t [s]")
    ax[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def _label(name: str) -> str:
    if name == "rigid":
        return "rigid"
    if name == "timoshenko":
        return "flexible (Newmark)"
    if name == "timoshenko-ga":
        return "flexible (generalized-alpha, rho_inf 0.8)"
    th, _, sr = name.partition("-sr")
    return f"{th}, S.R. x{sr or 1}"


def _angles_fig(res, plt, names, phase, joints, title, with_rates=False, experiment=False):
    rows = 2 if with_rates else 1
    fig, ax = plt.subplots(rows, len(joints), figsize=(5 * len(joints), 3.5 * rows + 0.5), squeeze=False)
    for name in names:
        r = res[name]
        m = _phase(r, phase)
        t = r.t[m] - (r.events[0]["t_s"] if phase == 2 else 0.0)
        st = "--" if name == "rigid" else "-"
        for c, i in enumerate(joints):
            ax[0, c].plot(t, r[f"theta_{i}_deg"][m], st, label=_label(name))
            ax[0, c].set_ylabel(f"theta_{i} [deg]")
            if with_rates:
                ax[1, c].plot(t, r[f"omega_{i}_deg_s"][m], st, label=_label(name))
                ax[1, c].set_ylabel(f"omega_{i} [deg/s]")
    for a in ax[-1]:
        a.set_xlabel("t - t_lock [s]" if phase == 2 else "t [s]")
    if experiment:
        ax[0, 0].plot([0.0], [EXPERIMENT["theta1_deg"]], "k*", ms=10, label="experiment (at its lock)")
    ax[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def figures(res: dict[str, Result]) -> dict[str, object]:
    plt = _plt()
    srs = [f"timoshenko-sr{s}" if s != 1 else "timoshenko" for s in SR]
    figs = {
        "fig03_phase1_joints": _fig3(res, plt),
        "fig04_phase1_tips": _tip_fig(res, plt, ["timoshenko", "timoshenko-ga"], 1, (1, 2),
                                      "Fig. 4: tip deflection and velocity, phase 1", styles=["-", "k-"]),
        "fig05_phase2_joint1": _angles_fig(res, plt, ["timoshenko", "rigid"], 2, (1,),
                                           "Fig. 5: joint 1, phase 2", with_rates=True, experiment=True),
        "fig06_phase2_tip1": _tip_fig(res, plt, ["timoshenko", "timoshenko-ga"], 2, (1,),
                                      "Fig. 6: link 1 tip, phase 2", styles=["-", "k-"], from_lock=True),
        "fig07_phase2_tip2": _tip_fig(res, plt, ["timoshenko", "timoshenko-ga"], 2, (2,),
                                      "Fig. 7: link 2 tip, phase 2", styles=["-", "k-"], from_lock=True),
        "fig08_sr_phase1_angles": _angles_fig(res, plt, ["rigid", *srs], 1, (1, 2),
                                              "Fig. 8: joint angles vs slenderness ratio, phase 1"),
        "fig09_sr_phase1_tips": _tip_fig(res, plt, srs, 1, (1, 2), "Fig. 9: tip deflection vs slenderness, phase 1"),
        "fig10_sr_phase2_angle": _angles_fig(res, plt, ["rigid", *srs], 2, (1,),
                                             "Fig. 10: joint 1 vs slenderness ratio, phase 2"),
        "fig11_sr_phase2_tips": _tip_fig(res, plt, srs, 2, (1, 2), "Fig. 11: tip deflection vs slenderness, phase 2",
                                         from_lock=True),
        "fig12_shear_phase1": _tip_fig(res, plt, ["timoshenko-sr2", "euler-bernoulli-sr2"], 1, (1, 2),
                                       "Fig. 12: Timoshenko vs Euler-Bernoulli at S.R. x2, phase 1",
                                       styles=["-", "--"]),
        "fig13_shear_phase2": _tip_fig(res, plt, ["timoshenko-sr2", "euler-bernoulli-sr2"], 2, (1, 2),
                                       "Fig. 13: Timoshenko vs Euler-Bernoulli at S.R. x2, phase 2",
                                       styles=["-", "--"], from_lock=True),
    }
    for f in figs.values():
        for a in f.axes:
            a.grid(alpha=0.3)
        f.tight_layout()
    return figs


# ----------------------------------------------------------------- summary
def summary_rows(res: dict[str, Result]) -> list[tuple[str, str, str, str, str]]:
    """(quantity, paper, ours, difference, reason) rows."""
    rows = []
    for tag in ("", "fitted-"):
        start = "fitted start" if tag else "natural start"
        rig, flex = numbers(res[f"{tag}rigid"]), numbers(res[f"{tag}timoshenko"])
        why_t = ("fitted to it" if tag else
                 "initial angles not given by the paper (docs/theory.md §The paper's benchmark)")
        rows += [
            (f"rigid lock time [s] ({start})", f"{PAPER['rigid_t']}", f"{rig.t_lock:.4f}",
             f"{rig.t_lock - PAPER['rigid_t']:+.4f}", why_t),
            (f"rigid theta_1 at lock [deg] ({start})", f"{PAPER['rigid_th1']}", f"{rig.theta1:.2f}",
             f"{rig.theta1 - PAPER['rigid_th1']:+.2f}", why_t),
            (f"flexible lock time [s] ({start})", f"{PAPER['flex_t']}", f"{flex.t_lock:.4f}",
             f"{flex.t_lock - PAPER['flex_t']:+.4f}",
             "prediction; the flexible delay over rigid is "
             f"{1e3 * (flex.t_lock - rig.t_lock):.1f} ms here, {1e3 * (PAPER['flex_t'] - PAPER['rigid_t']):.0f} "
             "ms in the paper"),
            (f"flexible theta_1 at lock [deg] ({start})", f"{PAPER['flex_th1']}", f"{flex.theta1:.2f}",
             f"{flex.theta1 - PAPER['flex_th1']:+.2f}", "prediction"),
            (f"max tip deflection link 1, phase 1 [% l1] ({start})", f"{PAPER['tip1_pct']}", f"{flex.tip1_pct:.3f}",
             f"{flex.tip1_pct - PAPER['tip1_pct']:+.3f}", "prediction"),
            (f"max tip deflection link 2, phase 1 [% l2] ({start})", f"{PAPER['tip2_pct']}", f"{flex.tip2_pct:.3f}",
             f"{flex.tip2_pct - PAPER['tip2_pct']:+.3f}", "prediction"),
        ]
    rows.append(("experiment: lock time [s] / theta_1 [deg]", "3.07 / 58.2",
                 f"{numbers(res['timoshenko']).t_lock:.3f} / {numbers(res['timoshenko']).theta1:.1f}", "",
                 "the paper attributes the gap to unmodelled friction, backlash, damping"))
    return rows


def summary_markdown(res: dict[str, Result], quick: bool) -> str:
    mode = "quick (2 quadratic elements/link, dt 1e-3 s)" if quick else "full (8 cubic elements/link, dt 1e-3 s)"
    lines = ["# Na & Kim (2006): reported numbers against flexdeploy", "",
             f"Mode: {mode}."
             " Every case is `flexdeploy run` of the embedded preset with the overrides listed at the end.", "",
             "| quantity | paper | flexdeploy | difference | note |", "|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in summary_rows(res)]
    lines += ["", "Cases:", ""]
    for name in res:
        preset, ov = case_overrides(name, quick)
        lines.append(f"- `{name}`: `flexdeploy run --preset {preset} " + " ".join(f"--set '{o}'" for o in ov) + "`")
    return "\n".join(lines) + "\n"


def _md_table_to_html(md: str) -> str:
    out, in_table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                out.append("<table>")
                in_table = True
            out.append("<tr>" + "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in cells) + "</tr>")
        else:
            if in_table:
                out.append("</table>")
                in_table = False
            if line.startswith("# "):
                out.append(f"<h1>{html.escape(line[2:])}</h1>")
            elif line:
                out.append(f"<p>{html.escape(line)}</p>")
    if in_table:
        out.append("</table>")
    return "\n".join(out)


def run_paper(out: str | Path, quick: bool = False, progress=print) -> dict[str, Result]:
    """Run every case, write the figures, ``summary.md`` and ``report.html`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for name in CASES:
        progress(f"  case {name} ...")
        res[name] = run_case(name, quick)
    figs = figures(res)
    imgs = {}
    for name, fig in figs.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        (out / f"{name}.png").write_bytes(buf.getvalue())
        imgs[name] = base64.b64encode(buf.getvalue()).decode()
        _plt().close(fig)
    md = summary_markdown(res, quick)
    (out / "summary.md").write_text(md)
    body = _md_table_to_html(md) + "".join(
        f'<h2>{html.escape(n)}</h2><img src="data:image/png;base64,{b}" style="max-width:100%">'
        for n, b in imgs.items())
    (out / "report.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>flexdeploy: Na & Kim (2006)</title>"
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #999;padding:3px 8px}</style></head><body>" + body + "</body></html>\n")
    return res


# ------------------------------------------------------- convergence study
@dataclass
class StudyRow:
    label: str
    t_lock: float
    theta1: float
    tip1_pct: float
    tip2_pct: float
    amp1_mm: float
    amp2_mm: float
    freq1_hz: float
    freq2_hz: float
    steps: int
    wall_s: float


def study_row(label: str, r: Result) -> StudyRow:
    from .analysis import after_lock, vibration

    n = numbers(r)
    win = after_lock(r)
    v = [vibration(r.t[win], r[f"tip_w_{i}_m"][win]) for i in (1, 2)]
    return StudyRow(label, n.t_lock, n.theta1, n.tip1_pct, n.tip2_pct, 1e3 * v[0].amplitude, 1e3 * v[1].amplitude,
                    v[0].frequency_hz, v[1].frequency_hz, r.summary["steps"], r.summary["wall_s"])


_FIELDS = ("t_lock", "theta1", "tip1_pct", "tip2_pct", "amp1_mm", "amp2_mm", "freq1_hz", "freq2_hz")
_HEAD = ("lock t [s]", "theta_1 at lock [deg]", "max tip 1 ph.1 [% l]", "max tip 2 ph.1 [% l]",
         "tip 1 ampl. ph.2 [mm]", "tip 2 ampl. ph.2 [mm]", "tip 1 freq. ph.2 [Hz]", "tip 2 freq. ph.2 [Hz]")


def _study_run(label: str, model) -> StudyRow:
    """A study row; a run that fails or whose energy balance drifts is reported, not hidden."""
    from .simulate import SimulationError

    try:
        r = simulate(model)
    except SimulationError as exc:
        nan = float("nan")
        return StudyRow(f"{label} (FAILED: {str(exc)[:80]}...)", nan, nan, nan, nan, nan, nan, nan, nan, 0, nan)
    row = study_row(label, r)
    if any(w.startswith("energy") for w in r.summary.get("warnings", [])):
        row.label += " (energy drift: " + f"{r.summary['energy_residual_max_j']:.2g} J)"
    return row


def _study_table(rows: list[StudyRow], with_orders: bool) -> str:
    lines = ["| case | " + " | ".join(_HEAD) + " | steps | wall [s] |", "|---" * (len(_HEAD) + 3) + "|"]
    for r in rows:
        vals = [getattr(r, f) for f in _FIELDS]
        lines.append(f"| {r.label} | " + " | ".join(f"{v:.6g}" for v in vals) + f" | {r.steps} | {r.wall_s:.1f} |")
    if with_orders and len(rows) >= 3:
        orders = []
        for f in _FIELDS:
            v = np.array([getattr(r, f) for r in rows])
            d = np.abs(np.diff(v))
            with np.errstate(divide="ignore", invalid="ignore"):
                p = np.log2(d[:-1] / d[1:])
            orders.append(", ".join(f"{x:.2f}" if np.isfinite(x) else "-" for x in p))
        lines.append("| observed order (successive) | " + " | ".join(orders) + " | | |")
        last = [abs(getattr(rows[-1], f) - getattr(rows[-2], f)) for f in _FIELDS]
        lines.append("| last change | " + " | ".join(f"{x:.2g}" for x in last) + " | | |")
    return "\n".join(lines)


def convergence_study(quick: bool = False, progress=print) -> str:
    """Mesh (2-16 cubic elements per link, dt 1e-3) and step (2e-3 to 1.25e-4 s, 8 elements)
    refinement of the paper case (Timoshenko, natural start)."""
    meshes = (1, 2, 4) if quick else (2, 4, 8, 16)
    dts = (2e-3, 1e-3, 5e-4) if quick else (2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)
    ne_step = 2 if quick else 8
    mesh_rows, step_rows = [], []
    for ne in meshes:
        progress(f"  convergence: {ne} elements per link, dt 1e-3 s ...")
        m, _ = load_model(overrides=[f"mesh.elements_per_link={ne}", "solver.dt_s=1e-3", f"solver.t_end_s={T_END}"])
        mesh_rows.append(_study_run(f"{ne} el/link", m))
    for dt in dts:
        progress(f"  convergence: dt {dt:g} s, {ne_step} elements per link ...")
        m, _ = load_model(overrides=[f"mesh.elements_per_link={ne_step}", f"solver.dt_s={dt}",
                                     f"solver.t_end_s={T_END}"])
        step_rows.append(_study_run(f"dt {dt:g} s", m))
    CONV_ROWS["mesh"], CONV_ROWS["step"] = mesh_rows, step_rows
    return ("## Convergence of the paper case (Timoshenko, cubic Lagrange elements, Newmark, natural start)\n\n"
            "### Mesh (dt = 1e-3 s)\n\n" + _study_table(mesh_rows, True) +
            f"\n\n### Time step ({ne_step} elements per link)\n\n" + _study_table(step_rows, True) + "\n")


def shear_study(quick: bool = False, progress=print) -> str:
    """Timoshenko (locking-free) vs Euler-Bernoulli at slenderness x1, x2, x10, both phases;
    then linear Timoshenko elements with full integration (locking-prone)."""
    srs = (1, 2) if quick else (1, 2, 10)
    num = ["mesh.elements_per_link=2", "solver.dt_s=1e-3"] if quick else ["solver.dt_s=1e-3"]
    variants = [("Timoshenko, cubic, reduced rule", ['model.beam_theory="timoshenko"']),
                ("Euler-Bernoulli, Hermite", ['model.beam_theory="euler-bernoulli"']),
                ("Timoshenko, linear, full rule (locks)",
                 ['model.beam_theory="timoshenko"', "mesh.element_order=1", 'mesh.shear_integration="full"']),
                ("Timoshenko, linear, reduced rule",
                 ['model.beam_theory="timoshenko"', "mesh.element_order=1"])]
    out = ["## The shear question: Timoshenko vs Euler-Bernoulli, and a locking element\n"]
    SHEAR_ROWS.clear()
    for s in srs:
        rows = []
        for label, ov in variants:
            progress(f"  shear: S.R. x{s}, {label} ...")
            m, _ = load_model(overrides=[*num, *ov, *(slenderness(s) if s != 1 else []), f"solver.t_end_s={T_END}"])
            rows.append(_study_run(label, m))
        SHEAR_ROWS[s] = rows
        out.append(f"### Slenderness x{s} (t/l = {0.0044 * s:.4f})\n\n" + _study_table(rows, False) + "\n")
    return "\n".join(out)


SHEAR_ROWS: dict[float, list[StudyRow]] = {}  # filled by shear_study, read by the findings
CONV_ROWS: dict[str, list[StudyRow]] = {}  # filled by convergence_study


def convergence_findings() -> str:
    """The default mesh and step, justified by the convergence tables."""
    if not CONV_ROWS:
        return ""
    mesh, step = CONV_ROWS["mesh"], CONV_ROWS["step"]
    ref_m, ref_s = mesh[-1], step[-1]
    m8 = next((r for r in mesh if r.label.startswith("8 ")), mesh[-2])
    s1 = next((r for r in step if r.label == "dt 0.001 s"), step[1])

    def rel(a, b, f):
        return 100 * abs(getattr(a, f) - getattr(b, f)) / abs(getattr(b, f))

    spread_t = max(r.t_lock for r in step) - min(r.t_lock for r in step)
    spread_a = max(r.amp1_mm for r in step) - min(r.amp1_mm for r in step)
    spread_f = (max(r.freq1_hz for r in step) - min(r.freq1_hz for r in step)) / ref_s.freq1_hz
    return (
        "**Convergence finding.** Mesh: 8 cubic elements per link are converged against 16 to "
        f"{abs(m8.t_lock - ref_m.t_lock) * 1e6:.1f} us in the lock time, {rel(m8, ref_m, 'tip1_pct'):.2f} % "
        f"and {rel(m8, ref_m, 'tip2_pct'):.2f} % in the phase-1 peaks and {rel(m8, ref_m, 'amp1_mm'):.2f} % "
        "in the phase-2 amplitude of link 1, which justifies the default mesh. Time step: the results do "
        "*not* converge monotonically - over dt from 2e-3 to 1.25e-4 s the lock time moves within "
        f"{spread_t * 1e3:.2f} ms and the link-1 phase-2 amplitude within {spread_a:.1f} mm "
        f"({100 * spread_a / ref_s.amp1_mm:.1f} %) without a consistent order, because theta_2 (measured "
        "from the deformed tip of link 1) and the tip peaks carry bending and shear modes far above what "
        f"any of these steps resolves; the phase-2 frequency ({ref_s.freq1_hz:.3f} Hz) agrees to "
        f"{spread_f:.0e} relative. At dt = 1e-3 s "
        f"(the default) the lock time is {abs(s1.t_lock - ref_s.t_lock) * 1e3:.2f} ms and the link-1 "
        f"amplitude {rel(s1, ref_s, 'amp1_mm'):.1f} % from the dt = 1.25e-4 s values: the lock instant is "
        "determined to about half a millisecond, peak deflections to a few per cent. (On a model whose "
        "modes the steps resolve, the tests show the lock time converging at second order.)\n")


def latch_study(quick: bool = False, progress=print) -> str:
    """Energy the latch dissipates vs mesh: the plastic momentum balance (docs/theory.md §Locking) acts on
    the coordinates the latch touches; in a beam model their inertia vanishes with h."""
    meshes = (1, 2, 4) if quick else (1, 2, 4, 8, 16)
    lines = ["## Energy dissipated by the latch, against the mesh\n",
             "| model | elements/link | lock t [s] | kinetic energy before [J] | lost at the latch [J] | lost [%] |",
             "|---|---|---|---|---|---|"]
    m, _ = load_model(overrides=['model.beam_theory="rigid"', "solver.t_end_s=2.95"])
    ev = simulate(m).events[0]
    lines.append(f"| rigid | - | {ev['t_s']:.5f} | {ev['kinetic_before_j']:.5f} | {ev['energy_lost_j']:.3e} | "
                 f"{100 * ev['energy_lost_j'] / ev['kinetic_before_j']:.3g} |")
    for theory in ("timoshenko", "euler-bernoulli"):
        for ne in meshes:
            progress(f"  latch: {theory}, {ne} elements per link ...")
            m, _ = load_model(overrides=[f'model.beam_theory="{theory}"', f"mesh.elements_per_link={ne}",
                                         "solver.t_end_s=2.95"])
            ev = simulate(m).events[0]
            lines.append(f"| {theory} | {ne} | {ev['t_s']:.5f} | {ev['kinetic_before_j']:.5f} | "
                         f"{ev['energy_lost_j']:.3e} | {100 * ev['energy_lost_j'] / ev['kinetic_before_j']:.3g} |")
    return "\n".join(lines) + "\n"


def shear_findings() -> str:
    """Two sentences on the shear question, with the numbers of the last shear study."""
    if not SHEAR_ROWS:
        return ""
    s2 = SHEAR_ROWS.get(2) or next(iter(SHEAR_ROWS.values()))
    timo, eb, locked = s2[0], s2[1], s2[2]
    d = 100 * (eb.amp1_mm - timo.amp1_mm) / timo.amp1_mm
    r = 100 * locked.amp1_mm / timo.amp1_mm
    return ("**Shear finding.** With locking-free elements, Euler-Bernoulli and Timoshenko links give "
            f"phase-2 tip amplitudes within {abs(d):.1f} % of each other at S.R. x2 (link 1: "
            f"{eb.amp1_mm:.1f} vs {timo.amp1_mm:.1f} mm, frequencies {eb.freq1_hz:.2f} vs {timo.freq1_hz:.2f} Hz): "
            "shear flexibility is negligible at these slendernesses and makes the beam more flexible, not "
            "stiffer. A deliberately locking element (linear, full shear integration) gives tip amplitudes of "
            f"{r:.1f} % of the converged value at {locked.freq1_hz:.0f} Hz - a Timoshenko model 'much stiffer "
            "than Euler-Bernoulli after the lock', as the paper reports, is what shear locking produces.\n")


# ------------------------------------------------------------------- docs
LATCH_NOTE = """\
**Latch finding.** In the rigid model the plastic latch dissipates most of the kinetic energy; in
the flexible models it dissipates almost none, and less the finer the mesh: the latch impulse acts
on theta_2, which is measured from the *tip section* of link 1, and the inertia that section carries
in a beam discretization vanishes with the element size. The relative motion of link 2 is then
stopped elastically, and its kinetic energy goes into post-lock vibration (the large phase-2 tip
amplitudes above) instead of being lost. This is the known mesh dependence of impulse-momentum
balance in flexible multibody systems (Escalona et al. 1998, the paper's ref. [10]).
"""

ASSUMPTIONS = """\
## Assumptions, and where the paper is silent

- **Initial angles** are not given. Natural start: folded flat, theta(0) = (0, -180) deg; fitted
  start: the two angles fitted to the paper's rigid lock (`flexdeploy calibrate`).
- **Fold sense** is not given (the paper writes s_i = +1). Its numbers are only reached with
  joint 2 unfolding opposite to joint 1 (a Z-fold): with the same sense theta_1 reaches only ~13 deg
  at the lock (table above).
- **Sign of tau.** Eq. (10) makes tau a constant generalized force; the text calls it friction. The
  presets use constant torques *opposing* the motion (negative in Eq. 10). Every rigid-model rate is
  positive in phase 1, so this equals Coulomb friction there; it does not switch sign on the
  high-frequency noise of the flexible joint rates (`torque_model = "friction"` does, and is better
  used with `scheme = "generalized-alpha"`).
- **G and k**: nu = 0.33 (G = E / 2.66) and k = 5/6. Width 0.04 m for both links (A = b t, I = b t^3/12
  reproduce Table 1).
- **Kinematics** as Eqs. (1)-(2): theta_2 is measured from the *deformed* tip of link 1, linear
  section kinematics (u = -y psi), no axial stretch, linear strain energy (no centrifugal stiffening),
  section rotary inertia included (volume integral of Eq. 3), joint inertia J_i rotating with link i.
- **Locking**: plastic latch by momentum balance, M dqd = e_j lambda with qd_j+ = 0 (theory.md §Locking).
- **Integration**: Newmark average acceleration (as the paper) unless a case says generalized-alpha.
"""


def _png_small(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    return buf.getvalue()


def write_docs(docs_dir: str | Path, quick: bool = False, progress=print) -> Path:
    """Regenerate ``docs/paper.md`` and its figures (``docs/paper/*.png``): every case,
    the calibration table, the convergence and shear studies. ``flexdeploy paper --docs docs``."""
    from .calibrate import candidates, table

    docs = Path(docs_dir)
    figdir = docs / "paper"
    figdir.mkdir(parents=True, exist_ok=True)
    res = {}
    for name in CASES:
        progress(f"  case {name} ...")
        res[name] = run_case(name, quick)
    plt = _plt()
    figs = figures(res)
    for name, fig in figs.items():
        (figdir / f"{name}.png").write_bytes(_png_small(fig))
        plt.close(fig)
    progress("  calibration ...")
    cal = table(candidates(2e-3 if quick else 1e-3, (-1,) if quick else (-1, 1),
                           ("opposing",) if quick else ("opposing", "driving", "none")))
    conv = convergence_study(quick, progress)
    shear = shear_study(quick, progress)
    latch = latch_study(quick, progress)
    parts = [
        "# Reproducing Na & Kim (2006) with flexdeploy",
        "",
        "Regenerate this page and its figures with `flexdeploy paper --docs docs` "
        "(a few minutes on the 2-core development machine once the kernels are compiled). "
        f"Mode: {'quick' if quick else 'full: 8 cubic Timoshenko elements per link, dt = 1e-3 s, Newmark'}.",
        "",
        summary_markdown(res, quick).split("\n", 2)[2],
        "## Calibration of the unknown initial angles (`flexdeploy calibrate`)",
        "",
        "Rigid model, fitted to the paper's rigid lock (2.895 s, theta_1 = 62.69 deg); 'reproduced' means "
        "within 1 ms and 0.01 deg.",
        "",
        cal,
        "",
        conv,
        convergence_findings(),
        shear,
        shear_findings(),
        latch,
        LATCH_NOTE,
        ASSUMPTIONS,
        "## Figures",
        "",
    ]
    parts += [f"![{n}](paper/{n}.png)" for n in figs]
    path = docs / "paper.md"
    path.write_text("\n".join(parts) + "\n")
    return path
