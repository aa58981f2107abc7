"""Figures: every kind renders for one and several results, from the CLI and from Result.plot."""

from __future__ import annotations

import numpy as np
import pytest

from flexdeploy import load, load_model, simulate
from flexdeploy.cli import main
from flexdeploy.plotting import KINDS, figure

# coarse but sound (tip deflection and energy residual as in the full benchmark)
QUICK = ["mesh.elements_per_link=4", "mesh.element_order=1", "solver.dt_s=0.002", "solver.t_end_s=3.2"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two result directories: the quick flexible run and a rigid one."""
    base = tmp_path_factory.mktemp("runs")
    dirs = []
    for name, extra in (("flex", []), ("rigid", ["model.beam_theory=rigid"])):
        model, title = load_model(overrides=QUICK + extra)
        r = simulate(model)
        r.title = title
        r.write(base / name)
        dirs.append(base / name)
    return dirs


def _png_size(path):
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def test_plot_all_kinds_one_result(runs, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(runs[0]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(f"{k}.png" for k in KINDS)
    assert len(printed) == len(KINDS)
    for k in KINDS:
        w, h = _png_size(out / f"{k}.png")
        assert w > 800 and h > 400  # 6.5 in at 200 dpi


def test_plot_default_out_is_inside_the_first_result(runs, capsys):
    assert main(["plot", str(runs[0]), "--what", "angles", "--quiet"]) == 0
    assert (runs[0] / "figures" / "angles.png").is_file()
    assert capsys.readouterr().out == ""


def test_plot_overlay_svg_has_legend_units_and_lock_marks(runs, tmp_path):
    out = tmp_path / "cmp"
    assert main(["plot", *map(str, runs), "--what", "rates", "--format", "svg", "--out", str(out),
                 "--label", "flexible", "--label", "rigid", "--quiet"]) == 0
    svg = (out / "rates.svg").read_text()
    for text in ("flexible", "rigid", "[deg/s]", "time", "[s]", "J2 lock", "phase 2"):
        assert text in svg, text
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_figure_api_and_result_plot(runs):
    a, b = load(runs[0]), load(runs[1])
    fig = a.plot("tips")
    ax = fig.axes[0]
    assert "[mm]" in ax.get_ylabel() and len(fig.axes) == 2
    # one curve per link, in mm
    y = ax.lines[0].get_ydata()
    assert np.allclose(y, 1e3 * a["tip_w_1_m"])
    # phases shaded: one span per phase; the lock line at the event time
    lock_x = [ln.get_xdata()[0] for ln in ax.lines[1:]]
    assert a.events[0]["t_s"] in lock_x
    both = a.plot("energy", others=[b], labels=["flex", "rigid"])
    assert both.axes[0].get_ylabel() == "energy [J]"
    figs = a.plot("all")
    assert set(figs) == set(KINDS)
    ev = figure([a, b], "events", ["flex", "rigid"])
    assert ev.axes[0].get_ylabel() == "lock time [s]"


def test_events_figure_without_events(tmp_path):
    model, _ = load_model(overrides=QUICK + ["solver.t_end_s=0.2"])
    r = simulate(model)
    fig = r.plot("events")
    assert "no lock events" in [t.get_text() for t in fig.axes[0].texts]
    r.plot("angles")  # no lock lines, one phase


def test_plot_rejects_bad_what():
    with pytest.raises(ValueError, match="no results"):
        figure([], "angles")
    with pytest.raises(ValueError, match="must be one of"):
        from flexdeploy.plotting import kinds

        kinds("bogus")


# --- readability: labels, legends, tick labels ------------------------------------------------

FOUR_QUICK = ["mesh.elements_per_link=2", "mesh.element_order=1", "solver.dt_s=0.002", "solver.t_end_s=2.0"]


@pytest.fixture(scope="module")
def four_link():
    """The four-panel example, coarse: hinges 3 and 2 latch 0.04 s apart (a short phase 3)."""
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "four_link_zfold.toml"
    model, title = load_model(example, overrides=FOUR_QUICK)
    r = simulate(model)
    r.title = title
    times = [float(e["t_s"]) for e in r.lock_events]
    assert len(times) == 3 and times[2] - times[1] < 0.06  # what the overlap tests rely on
    return r


@pytest.fixture(scope="module")
def benchmark():
    """The default benchmark at its own settings (its one lock loses about 3e-11 J)."""
    model, title = load_model()
    r = simulate(model)
    r.title = title
    return r


def _overlap(a, b) -> bool:
    """Whether two display boxes share an area (touching edges do not count)."""
    return min(a.x1, b.x1) > max(a.x0, b.x0) and min(a.y1, b.y1) > max(a.y0, b.y0)


def _top_labels(fig):
    texts = [t for t in fig.axes[0].texts if t.get_text().startswith(("J", "phase "))]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    return [(t.get_text(), t.get_window_extent(renderer)) for t in texts]


@pytest.mark.parametrize("what", ["angles", "tips", "energy"])
def test_lock_and_phase_labels_do_not_overlap(four_link, what):
    for fig in (figure([four_link], what), figure([four_link, four_link], what, ["a", "b"])):
        labels = _top_labels(fig)
        names = [name for name, _ in labels]
        assert "J3 lock" in names and "J2 lock" in names and "phase 3" in names
        for i, (na, a) in enumerate(labels):
            for nb, b in labels[i + 1:]:
                assert not _overlap(a, b), f"{na!r} overlaps {nb!r}"
        # the labels sit above the top panel, not on its curves
        top = fig.axes[0].get_window_extent()
        assert all(bb.y0 >= top.y1 - 1 for _, bb in labels)


@pytest.mark.parametrize("what", KINDS)
def test_legends_are_off_the_panels(runs, four_link, what):
    a, b = load(runs[0]), load(runs[1])
    for results in ([a, b], [four_link, a], [four_link]):
        fig = figure(results, what, [f"r{k}" for k in range(len(results))])
        fig.canvas.draw()
        legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        if len(results) > 1 or what == "energy":
            assert legends, "a legend is expected"
        for leg in legends:
            box = leg.get_window_extent()
            for ax in fig.axes:
                assert not _overlap(box, ax.get_window_extent()), f"{what}: the legend is on a panel"


@pytest.mark.parametrize("what", KINDS)
def test_no_offset_or_factor_on_any_axis(runs, four_link, benchmark, what):
    for results in ([benchmark], [load(runs[1])], [four_link, load(runs[0])]):
        fig = figure(results, what, [f"r{k}" for k in range(len(results))])
        fig.canvas.draw()
        for ax in fig.axes:
            for axis in (ax.xaxis, ax.yaxis):
                assert axis.get_offset_text().get_text() == "", (what, ax.get_ylabel())


def test_event_units_are_prefixed_to_the_values(four_link):
    from flexdeploy.plotting import _prefixed

    assert _prefixed([2.623e-11], "J") == (1e12, "pJ")
    assert _prefixed([1.75, -0.2], "J") == (1.0, "J")
    assert _prefixed([0.0, 0.0], "J") == (1.0, "J")
    assert _prefixed([-5.82e-10], "N m s") == (1e12, "pN m s")
    assert _prefixed([2.5e5], "J") == (1e-3, "kJ")
    fig = figure([four_link], "events")
    lost = max(abs(float(e["energy_lost_j"])) for e in four_link.lock_events)
    scale, unit = _prefixed([lost], "J")
    assert fig.axes[1].get_ylabel() == f"energy lost [{unit}]"
    bars = [p.get_height() for p in fig.axes[1].patches]
    assert np.allclose(sorted(bars), sorted(scale * float(e["energy_lost_j"]) for e in four_link.lock_events))
    assert 1.0 <= max(abs(h) for h in bars) < 1e4


def test_events_overlay_names_the_joint_of_each_lock(four_link, benchmark):
    fig = figure([four_link, benchmark], "events", ["four", "two"])
    ticks = [t.get_text() for t in fig.axes[-1].get_xticklabels()]
    assert ticks == ["lock 1", "lock 2", "lock 3"]  # lock 1 is joint 4 in one run, joint 2 in the other
    marks = [t.get_text() for t in fig.axes[0].texts]
    assert marks[0].startswith("J4:") and marks[3].startswith("J2:")
    same = figure([four_link, four_link], "events", ["a", "b"])
    assert [t.get_text() for t in same.axes[-1].get_xticklabels()][0] == "lock 1: joint 4"
