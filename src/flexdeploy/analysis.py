"""Post-processing of results: vibration amplitude and frequency of a signal in a phase."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Vibration:
    """A signal's oscillation over a window: ``mean``, ``amplitude`` (half the peak-to-peak
    range), ``max_abs`` and ``frequency_hz`` (dominant, from the spectrum of the
    mean-removed, Hann-windowed signal, with parabolic peak interpolation)."""

    mean: float
    amplitude: float
    max_abs: float
    frequency_hz: float


def dominant_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Dominant frequency [Hz] of samples ``x(t)``; resampled onto a uniform grid first."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    keep = np.concatenate([[True], np.diff(t) > 0])  # drop duplicate instants (locks)
    t, x = t[keep], x[keep]
    if t.size < 8:
        return float("nan")
    n = t.size
    tu = np.linspace(t[0], t[-1], n)
    xu = np.interp(tu, t, x)
    xu = (xu - xu.mean()) * np.hanning(n)
    spec = np.abs(np.fft.rfft(xu, 8 * n))
    freqs = np.fft.rfftfreq(8 * n, tu[1] - tu[0])
    k = int(np.argmax(spec[1:]) + 1)
    if 1 <= k < spec.size - 1:
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c != 0 else 0.0
        return float(freqs[k] + shift * (freqs[1] - freqs[0]))
    return float(freqs[k])


def vibration(t: np.ndarray, x: np.ndarray) -> Vibration:
    x = np.asarray(x, float)
    return Vibration(float(x.mean()), 0.5 * float(np.ptp(x)), float(np.abs(x).max()),
                     dominant_frequency(t, x))


def after_lock(result, duration_s: float = 2.0, event: int = 0) -> np.ndarray:
    """Boolean mask of the output rows in the ``duration_s`` after lock event ``event``."""
    t0 = result.events[event]["t_s"]
    return (result.t > t0) & (result.t <= t0 + duration_s)
