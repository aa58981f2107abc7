"""Animation of a deployment: the deforming chain in the plane, frame by frame.

Each frame is drawn from the saved generalized coordinates ``q`` of the output row at or
just before the frame time (at a lock instant: the row after the lock) through
:meth:`flexdeploy.chain.Chain.shape`, with the elastic coordinates scaled by the
exaggeration factor ``K`` (the joint angles are not scaled), so link ``i`` is drawn with
``K w_i(x)`` in its floating frame. Frames are ``fps`` per second of simulated time
(times ``speed``), so their number is bounded by the duration, not by the output rows.

Shown: the links (deflection ``x K``, stated in the lower-right corner), free joints as
open circles and locked ones as filled squares, tip masses, the path of the last tip, the
time and phase in the upper-left corner, and a flash (a ring around the joint and a red
label) for a quarter of a second after each lock.

GIF needs only pillow (a matplotlib dependency); MP4 needs an ffmpeg executable (on the
``PATH``, or from the ``imageio-ffmpeg`` package).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from .model import ConfigError

FLASH_S = 0.25
MAX_FRAMES = 5000


def frame_times(t0: float, t1: float, fps: float, speed: float = 1.0) -> np.ndarray:
    """Frame instants from ``t0`` to ``t1`` (both included), ``fps / speed`` per second."""
    n = int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    times = t0 + np.arange(n) * speed / fps
    if times[-1] < t1 - 1e-12:
        times = np.append(times, t1)
    return times


def frame_rows(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the output row at or just before each frame time."""
    idx = np.searchsorted(t, times, side="right") - 1
    return np.clip(idx, 0, t.size - 1)


def exaggerated(q: np.ndarray, n_links: int, factor: float) -> np.ndarray:
    """``q`` with its elastic coordinates (after the ``n_links`` joint angles) times ``factor``."""
    out = np.array(q, dtype=float, copy=True)
    out[..., n_links:] *= factor
    return out


def auto_exaggeration(result, target: float = 0.1) -> float:
    """A round factor (1, 2, 5 x 10^k, at least 1) that draws the largest tip deflection
    of the run at about ``target`` of its link's length."""
    ratios = []
    for i, lk in enumerate(result.model.links, start=1):
        col = f"tip_w_{i}_m"
        if col in result.columns:
            w = np.asarray(result[col], float)
            w = w[np.isfinite(w)]
            if w.size and np.max(np.abs(w)) > 0:
                ratios.append(np.max(np.abs(w)) / lk.length_m)
    if not ratios:
        return 1.0
    k = target / max(ratios)
    if k <= 1.0:
        return 1.0
    e = 10.0 ** math.floor(math.log10(k))
    return float(max(m * e for m in (1, 2, 5) if m * e <= k))


def _make_readable(path: Path) -> None:
    """Give a file made by :func:`tempfile.mkstemp` (mode 0600) the usual mode (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def ffmpeg_available() -> bool:
    """Whether matplotlib can write MP4 (ffmpeg on the PATH, or imageio-ffmpeg installed)."""
    from matplotlib import animation, rcParams

    if animation.writers.is_available("ffmpeg"):
        return True
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return animation.writers.is_available("ffmpeg")


def _writer(path: Path, fps: float):
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if not ffmpeg_available():
            raise ConfigError("--out", str(path), "writing MP4 needs ffmpeg (install ffmpeg or the "
                              "imageio-ffmpeg package), or give a .gif name")
        return animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    raise ConfigError("--out", str(path), "must end in .gif or .mp4")


def check_arguments(out: Path, exaggerate: float | str, fps: float, speed: float) -> None:
    """Raise :class:`ConfigError` for bad animation arguments (before anything is rendered)."""
    if exaggerate == "auto":
        exaggerate = 1.0
    if isinstance(exaggerate, str) or not (math.isfinite(exaggerate) and exaggerate >= 0):
        raise ConfigError("--exaggerate", exaggerate, "must be a finite number >= 0 (1 = true scale)")
    if not (math.isfinite(fps) and 1 <= fps <= 120):
        raise ConfigError("--fps", fps, "must be a number from 1 to 120")
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError("--speed", speed, "must be a finite number > 0")
    _writer(out, fps)


def render(result, out: str | Path = "deploy.gif", exaggerate: float | str = "auto", fps: float = 25.0,
           speed: float = 1.0, dpi: int = 100, progress: bool = False) -> Path:
    """Write the animation of ``result`` (needs its ``q``) to ``out`` (``.gif`` or ``.mp4``),
    under a temporary name first; returns the path. ``exaggerate="auto"``: see
    :func:`auto_exaggeration`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon
    from tqdm import tqdm

    from .chain import Chain

    out = Path(out)
    check_arguments(out, exaggerate, fps, speed)
    if result.q.ndim != 2 or result.q.shape[0] != result.t.size or result.q.shape[1] == 0:
        raise ConfigError("RESULT_DIR", "q", "the result holds no generalized coordinates (results.nc missing)")
    model = result.model
    n = model.n_links
    auto = exaggerate == "auto"
    if auto:
        exaggerate = auto_exaggeration(result)
    chain = Chain(model)
    if result.q.shape[1] != chain.n_q:
        raise ConfigError("RESULT_DIR", f"{result.q.shape[1]} coordinates",
                          f"does not match its config.toml ({chain.n_q} coordinates)")
    t = np.asarray(result.t, float)
    times = frame_times(float(t[0]), float(t[-1]), fps, speed)
    if times.size > MAX_FRAMES:
        raise ConfigError("--fps", fps, f"gives {times.size} frames (at most {MAX_FRAMES}): lower --fps "
                          "or raise --speed")
    rows = frame_rows(t, times)
    shapes = [chain.shape(exaggerated(result.q[r], n, exaggerate)) for r in rows]
    locks = [(float(e["t_s"]), int(e["joint"])) for e in result.lock_events]
    phase = np.asarray(result["phase"], float).astype(int)

    total = sum(lk.length_m for lk in model.links)
    pts = np.concatenate([np.concatenate(s) for s in shapes])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pts = np.clip(pts, -1.3 * total, 1.3 * total)
    lo = np.minimum(pts.min(axis=0), 0.0)
    hi = np.maximum(pts.max(axis=0), 0.0)
    pad = 0.08 * max(hi - lo) + 0.02 * total
    lo, hi = lo - pad, hi + pad

    fig = Figure(figsize=(6.4, 6.4 * min(1.25, max(0.55, (hi[1] - lo[1]) / (hi[0] - lo[0])))), dpi=dpi,
                 layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3, lw=0.5)
    g = 0.03 * total
    ax.add_patch(Polygon([[0, 0], [-g, -1.6 * g], [g, -1.6 * g]], closed=True, fc="0.75", ec="0.3", zorder=2))
    colors = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
    link_lines = [ax.plot([], [], "-", lw=2.6, color=colors[i % len(colors)], solid_capstyle="round",
                          zorder=3, label=f"link {i + 1}")[0] for i in range(n)]
    free_marks = ax.plot([], [], "o", ms=6, mfc="white", mec="k", zorder=5)[0]
    locked_marks = ax.plot([], [], "s", ms=6, mfc="k", mec="k", zorder=5)[0]
    has_tip = [lk.tip_mass_kg > 0 for lk in model.links]
    tip_marks = ax.plot([], [], "s", ms=7, mfc="0.35", mec="k", zorder=4)[0]
    trail = ax.plot([], [], "-", lw=0.8, color="0.55", alpha=0.7, zorder=1, label=f"tip {n} path (true scale)")[0]
    ring = ax.plot([], [], "o", ms=10, mfc="none", mec="#d62728", mew=2.5, zorder=6)[0]
    info = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=10, family="monospace")
    flash = ax.text(0.02, 0.86, "", transform=ax.transAxes, ha="left", va="top", fontsize=11,
                    color="#d62728", weight="bold")
    label = f"deflection \u00d7 {exaggerate:g}" + (" (auto)" if auto else "")
    ax.text(0.98, 0.02, label, transform=ax.transAxes, ha="right", va="bottom",
            fontsize=9, bbox={"boxstyle": "round", "fc": "white", "ec": "0.6"})
    if result.title:
        ax.set_title(result.title, fontsize=8.5)
    ax.legend(loc="upper right", fontsize=8, frameon=False)
    # path of the last tip, true scale, from every output row (smooth whatever the fps)
    tx, ty = np.asarray(result[f"tip_x_{n}_m"], float), np.asarray(result[f"tip_y_{n}_m"], float)

    def draw(k: int) -> None:
        shp = shapes[k]
        tf = times[k]
        for line, s in zip(link_lines, shp):
            line.set_data(s[:, 0], s[:, 1])
        locked = {j for (te, j) in locks if te <= tf}
        roots = np.array([s[0] for s in shp])
        free = [i for i in range(n) if i + 1 not in locked]
        lk = [i for i in range(n) if i + 1 in locked]
        free_marks.set_data(roots[free, 0], roots[free, 1])
        locked_marks.set_data(roots[lk, 0], roots[lk, 1])
        tips = np.array([s[-1] for s, h in zip(shp, has_tip) if h]).reshape(-1, 2)
        tip_marks.set_data(tips[:, 0], tips[:, 1])
        trail.set_data(tx[: rows[k] + 1], ty[: rows[k] + 1])
        ph = int(phase[rows[k]])
        state = ", ".join(f"J{j} locked" for j in sorted(locked)) or "all joints free"
        info.set_text(f"t = {tf:6.3f} s\nphase {ph}: {state}")
        recent = [(te, j) for (te, j) in locks if te <= tf < te + FLASH_S * speed]
        if recent:
            te, j = recent[-1]
            a = 1.0 - (tf - te) / (FLASH_S * speed)
            ring.set_data([roots[j - 1, 0]], [roots[j - 1, 1]])
            ring.set_markersize(10 + 26 * (1 - a))
            ring.set_alpha(max(a, 0.15))
            flash.set_text(f"joint {j} locks (t = {te:.4f} s)")
            ax.set_facecolor((1.0, 1.0 - 0.12 * a, 1.0 - 0.12 * a))
        else:
            ring.set_data([], [])
            flash.set_text("")
            ax.set_facecolor("white")

    writer = _writer(out, fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}-", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        with writer.saving(fig, str(tmp_path), dpi):
            for k in tqdm(range(times.size), desc="rendering", unit="frame", disable=not progress,
                          file=sys.stderr, leave=False):
                draw(k)
                writer.grab_frame()
        _make_readable(tmp_path)
        os.replace(tmp_path, out)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return out
