"""Figures: every kind renders for one and several results, from the CLI and from Result.plot."""

from __future__ import annotations

import numpy as np
import pytest

from flexdeploy import load, load_model, simulate
from flexdeploy.cli import main
from flexdeploy.plotting import KINDS, figure

# a coarse model that is still resolved (1-element linear Timoshenko links blow up after the latch)
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]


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
