"""Animation: frames bounded by the fps, exaggeration of the elastic coordinates only, GIF written atomically."""

from __future__ import annotations

import os

import numpy as np
import pytest

from flexdeploy import Chain, load, load_model, simulate
from flexdeploy.animate import auto_exaggeration, exaggerated, ffmpeg_available, frame_rows, frame_times
from flexdeploy.cli import main

# coarse but sound (tip deflection and energy residual as in the full benchmark)
QUICK = ["mesh.elements_per_link=4", "mesh.element_order=1", "solver.dt_s=0.002", "solver.t_end_s=3.2"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("anim") / "res"
    model, title = load_model(overrides=QUICK)
    r = simulate(model)
    r.title = title
    r.write(d)
    return d


def test_frame_times_and_rows():
    times = frame_times(0.0, 1.0, 10)
    assert times.size == 11 and times[-1] == pytest.approx(1.0)
    assert frame_times(0.0, 1.05, 10)[-1] == pytest.approx(1.05)  # the last instant is always shown
    assert frame_times(0.0, 4.0, 10, speed=2.0).size == 21
    t = np.array([0.0, 0.5, 0.7, 0.7, 1.0])  # a lock at 0.7: two rows
    assert list(frame_rows(t, np.array([0.0, 0.6, 0.7, 0.99, 1.0]))) == [0, 1, 3, 3, 4]


def test_exaggeration_scales_deflection_not_joint_angles():
    model = load_model(overrides=["mesh.elements_per_link=2", "mesh.element_order=2"])[0]
    ch = Chain(model)
    rng = np.random.default_rng(1)
    q = rng.normal(size=ch.n_q) * 1e-3
    q[:2] = [0.3, -1.0]
    qx = exaggerated(q, 2, 7.0)
    assert np.array_equal(qx[:2], q[:2]) and np.allclose(qx[2:], 7 * q[2:])
    w = ch.tip_deflection(q)
    assert np.allclose(ch.tip_deflection(qx), 7 * w)  # w_i(l_i) scales; frames rotate with the angles


def test_animate_gif(run_dir, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "movie" / "d.gif"
    assert main(["animate", str(run_dir), "--out", str(out), "--fps", "5", "--exaggerate", "20"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    res = load(run_dir)
    with Image.open(out) as im:
        assert im.n_frames == frame_times(res.t[0], res.t[-1], 5).size
        assert im.size[0] == 640
    assert [p.name for p in out.parent.iterdir()] == ["d.gif"]


def test_animate_default_out_and_auto_factor(run_dir):
    assert main(["animate", str(run_dir), "--fps", "2", "--quiet"]) == 0
    assert (run_dir / "deploy.gif").is_file()
    k = auto_exaggeration(load(run_dir))
    assert k >= 1.0 and k in (1.0, 2.0, 5.0) or str(int(k))[0] in "125"


@pytest.mark.skipif(ffmpeg_available(), reason="an ffmpeg writer is installed here")
def test_mp4_without_ffmpeg_is_a_clear_error(run_dir, tmp_path, capsys):
    out = tmp_path / "d.mp4"
    assert main(["animate", str(run_dir), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "ffmpeg" in err and len(err.strip().splitlines()) == 1 and not out.exists()


# --- what the frames show ---------------------------------------------------------------------


def _polyline_length(pts) -> float:
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))


def test_drawn_shapes_keep_length_and_scale_the_deflection():
    from flexdeploy.animate import drawn_shapes

    model = load_model(overrides=["mesh.elements_per_link=2", "mesh.element_order=2"])[0]
    ch = Chain(model)
    rng = np.random.default_rng(3)
    q = np.zeros(ch.n_q)
    q[:2] = [0.4, -0.9]
    q[2:] = rng.normal(size=ch.n_q - 2)
    true = ch.shape(q)
    # true scale: exactly what Chain.shape draws
    for a, b in zip(drawn_shapes(ch, q, 1.0), true):
        assert np.allclose(a, b, atol=1e-12)
    # a small deflection (tip w about 0.5 % of l): K = 4 draws K w, to 1 %
    small = q.copy()
    w_tip = ch.tip_deflection(q)
    small[2:] *= 0.005 * model.links[0].length_m / np.max(np.abs(w_tip))
    w_small = ch.tip_deflection(small)
    for i, pts in enumerate(drawn_shapes(ch, small, 4.0)):
        beta = ch.B[i] @ exaggerated(small, 2, 4.0)
        local = (pts - pts[0]) @ np.array([[np.cos(beta), -np.sin(beta)], [np.sin(beta), np.cos(beta)]])
        assert local[-1, 1] == pytest.approx(4.0 * w_small[i], rel=0.01)
    # a large factor: the links bend far but keep their length (to 1 %)
    big = small.copy()
    for k in (50.0, 1000.0):
        for lk, pts, pts_true in zip(model.links, drawn_shapes(ch, big, k), ch.shape(big)):
            assert _polyline_length(pts) == pytest.approx(_polyline_length(pts_true), rel=1e-9)
            assert _polyline_length(pts) == pytest.approx(lk.length_m, rel=0.01)
            assert np.max(np.abs(pts - pts[0])) > 0.0


def test_animation_links_keep_their_length_at_a_large_factor(run_dir):
    from flexdeploy.animate import scene

    res = load(run_dir)
    sc = scene(res, exaggerate=20.0, fps=4)
    lengths = [lk.length_m for lk in res.model.links]
    worst = 0.0
    for k in range(sc.times.size):
        sc.frame(k)
        for line, length in zip(sc.link_lines, lengths):
            drawn = _polyline_length(np.column_stack(line.get_data()))
            worst = max(worst, abs(drawn / length - 1.0))
    assert worst < 0.01


def _color_pixels(rgba, color, tol=40) -> int:
    from matplotlib.colors import to_rgb

    ref = np.array(to_rgb(color)) * 255
    return int(np.sum(np.linalg.norm(rgba[:, :, :3].astype(float) - ref, axis=2) < tol))


def test_every_link_shows_in_the_stowed_frame(run_dir):
    """The benchmark starts folded flat (link 2 exactly over link 1): each link must still show."""
    from flexdeploy.animate import LINK_COLORS, scene

    sc = scene(load(run_dir), fps=4)
    full = sc.frame(0).copy()  # a view of the canvas otherwise
    for i, line in enumerate(sc.link_lines):
        others = [ln for ln in sc.link_lines if ln is not line]
        for ln in others:
            ln.set_visible(False)
        alone = _color_pixels(sc.frame(0), LINK_COLORS[i])
        for ln in others:
            ln.set_visible(True)
        shown = _color_pixels(full, LINK_COLORS[i])
        assert alone > 100 and shown >= 0.3 * alone, f"link {i + 1}: {shown} of {alone} pixels visible"


def test_legend_and_texts_are_outside_the_plot(run_dir):
    from flexdeploy.animate import scene

    sc = scene(load(run_dir), fps=4)
    k_lock = int(np.searchsorted(sc.times, load(run_dir).events[0]["t_s"]))
    sc.frame(k_lock)  # the first frame after the lock: the flash shows
    renderer = sc.fig.canvas.get_renderer()
    plot = sc.ax.get_window_extent(renderer)
    boxes = [leg.get_window_extent(renderer) for leg in sc.fig.legends]
    assert len(boxes) == 1 and not sc.ax.get_legend()
    texts = [t.get_text() for t in sc.ax.texts if t.get_text().strip()]
    assert any("locks" in t for t in texts) and any("deflection" in t for t in texts)
    assert any(t.startswith("t =") for t in texts) and any(t.startswith("phase") for t in texts)
    boxes += [t.get_window_extent(renderer) for t in sc.ax.texts if t.get_text().strip()]
    for bb in boxes:
        assert not (min(bb.x1, plot.x1) > max(bb.x0, plot.x0) and min(bb.y1, plot.y1) > max(bb.y0, plot.y0))


def test_progress_bar_when_asked(run_dir, tmp_path, capsys, monkeypatch):
    from flexdeploy.animate import render

    render(load(run_dir), tmp_path / "a.gif", fps=4, progress=True)
    assert "frame" in capsys.readouterr().err
    render(load(run_dir), tmp_path / "b.gif", fps=4, progress=False)
    assert capsys.readouterr().err == ""
    # the command: a bar on a terminal, none with --quiet or off a terminal
    import sys

    assert main(["animate", str(run_dir), "--out", str(tmp_path / "c.gif"), "--fps", "4"]) == 0
    assert "frame" not in capsys.readouterr().err
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "d.gif"), "--fps", "4"]) == 0
    assert "frame" in capsys.readouterr().err
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "e.gif"), "--fps", "4", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    from flexdeploy.animate import _bar_size

    monkeypatch.setattr("shutil.get_terminal_size", lambda *a: os.terminal_size((0, 0)))
    assert _bar_size() == {"ncols": 80, "nrows": 24}  # a pseudo-terminal reporting 0 x 0 still gets a bar


@pytest.mark.skipif(not ffmpeg_available(), reason="needs ffmpeg (or the imageio-ffmpeg package)")
def test_animate_mp4(run_dir, tmp_path):
    out = tmp_path / "d.mp4"
    assert main(["animate", str(run_dir), "--out", str(out), "--fps", "5", "--quiet"]) == 0
    head = out.read_bytes()[:12]
    assert head[4:8] == b"ftyp" and out.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["d.mp4"]
