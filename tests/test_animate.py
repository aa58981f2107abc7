"""Animation: frames bounded by the fps, exaggeration of the elastic coordinates only, GIF written atomically."""

from __future__ import annotations

import numpy as np
import pytest

from flexdeploy import Chain, load, load_model, simulate
from flexdeploy.animate import auto_exaggeration, exaggerated, ffmpeg_available, frame_rows, frame_times
from flexdeploy.cli import main

# a coarse model that is still resolved (1-element linear Timoshenko links blow up after the latch)
QUICK = ["model.beam_theory=euler-bernoulli", "mesh.elements_per_link=1", "solver.dt_s=0.02", "solver.t_end_s=3.2"]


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
