"""Signal tools for recorded drives: sampling, zero-phase filters, jerk, crossings, spectra.

Filtering (all zero-phase, ``scipy.signal.sosfiltfilt``, so no time shift enters the delays):

* ``ACCEL_LOWPASS_HZ`` = 10 Hz, 4th-order Butterworth (8th order effective, run forward and
  backward): acceleration used for delays, rise time, peaks, jerk and shuffle. 10 Hz keeps the
  driveline shuffle band (about 2-8 Hz in passenger cars) essentially unattenuated (gain > 0.999 up
  to 4 Hz, 0.98 at 6 Hz) and removes solver and tyre-slip noise above it.
* ``TREND_LOWPASS_HZ`` = 2 Hz: the shuffle-free acceleration *level* that rise and shuffle are
  referred to (never used for timing).
* ``BAND_HZ`` = 0.5-10 Hz band-pass: acceleration fluctuation at constant speed (shrugging).
* ``PITCH_BAND_HZ`` = 0.3-5 Hz band-pass: pitch oscillation for its dominant frequency.
* ``PEDAL_LOWPASS_HZ`` = 5 Hz: pedal signal before differentiation (human pedal work is below
  ~2 Hz; keyboard steps become finite rates).

If the sampling rate is too low for a cutoff, the cutoff is lowered to 0.45 x the sampling rate.
"""

from __future__ import annotations

import functools
from typing import Literal

import numpy as np
from scipy import signal

# --- filter settings (documented in docs/metrics.md) -------------------------------------------
FILTER_ORDER = 4
ACCEL_LOWPASS_HZ = 10.0
TREND_LOWPASS_HZ = 2.0
BAND_HZ = (0.5, 10.0)
PITCH_BAND_HZ = (0.3, 5.0)
PEDAL_LOWPASS_HZ = 5.0


def sample_period_s(time_s: np.ndarray) -> float:
    """The uniform sample period of ``time_s`` in s (median step).

    Raises ValueError if ``time_s`` has fewer than 8 samples, is not strictly increasing, or its
    steps deviate from the median by more than 1 % (the filters need uniform sampling).
    """
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size < 8:
        raise ValueError("trace['time_s'] must be a 1-D array of at least 8 samples")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not np.all(np.isfinite(steps)) or dt <= 0.0 or np.any(steps <= 0.0):
        raise ValueError("trace['time_s'] must be finite and strictly increasing")
    if np.max(np.abs(steps - dt)) > 0.01 * dt:
        raise ValueError(
            f"trace['time_s'] must be uniformly sampled (median step {dt:g} s, "
            f"steps from {steps.min():g} to {steps.max():g} s)"
        )
    return dt


def _cutoff(cutoff_hz: float, dt_s: float) -> float:
    return min(cutoff_hz, 0.45 / dt_s)


@functools.lru_cache(maxsize=64)
def _butter_sos(
    order: int, band_hz: float | tuple[float, float], btype: Literal["low", "band"], fs_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """A Butterworth design in second-order sections and the sections' steady-state initial
    conditions for a unit step (``sosfilt_zi``), computed once per design (both read-only)."""
    sos = signal.butter(order, band_hz, btype=btype, fs=fs_hz, output="sos")
    zi = signal.sosfilt_zi(sos)
    sos.flags.writeable = zi.flags.writeable = False
    return sos, zi


def _filtfilt(design: tuple[np.ndarray, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Zero-phase filtering as ``scipy.signal.sosfiltfilt(sos, x)`` with its default odd
    extension, the padding 3 x (2 x sections + 1) samples (at most ``len(x) - 1``)."""
    sos, zi = np.array(design[0]), design[1]  # sosfilt wants a writable copy of the sections
    pad = min(3 * (2 * len(sos) + 1), x.size - 1)
    ext = x
    if pad > 0:  # odd extension: the signal mirrored about its end points
        ext = np.concatenate((2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2 : -(pad + 2) : -1]))
    y = signal.sosfilt(sos, ext, zi=zi * ext[0])[0]
    y = signal.sosfilt(sos, y[::-1], zi=zi * y[-1])[0][::-1]
    out: np.ndarray = y[pad : y.size - pad]
    return out


def lowpass(x: np.ndarray, dt_s: float, cutoff_hz: float, order: int = FILTER_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass (``sosfiltfilt``) of ``x`` sampled every ``dt_s`` seconds.

    ``cutoff_hz`` is the -3 dB frequency of one pass (the forward-backward result is -6 dB there
    and has twice the order); it is lowered to 0.45/``dt_s`` if above that.
    """
    x = np.asarray(x, dtype=float)
    return _filtfilt(_butter_sos(order, _cutoff(cutoff_hz, dt_s), "low", 1.0 / dt_s), x)


def bandpass(
    x: np.ndarray, dt_s: float, low_hz: float, high_hz: float, order: int = FILTER_ORDER
) -> np.ndarray:
    """Zero-phase Butterworth band-pass (``sosfiltfilt``) between ``low_hz`` and ``high_hz``."""
    x = np.asarray(x, dtype=float)
    band = (low_hz, _cutoff(high_hz, dt_s))
    return _filtfilt(_butter_sos(order, band, "band", 1.0 / dt_s), x)


def jerk_mps3(
    accel_mps2: np.ndarray, dt_s: float, cutoff_hz: float = ACCEL_LOWPASS_HZ
) -> np.ndarray:
    """Longitudinal jerk in m/s³: the central-difference derivative of the acceleration after a
    zero-phase 4th-order Butterworth low-pass at ``cutoff_hz`` (default 10 Hz).

    j[k] = (a_f[k+1] − a_f[k−1]) / (2 dt), a_f = sosfiltfilt(butter(4, 10 Hz), a).
    """
    jerk: np.ndarray = np.gradient(lowpass(accel_mps2, dt_s, cutoff_hz), dt_s)
    return jerk


def first_crossing_s(
    time_s: np.ndarray, x: np.ndarray, level: float, t_from_s: float, direction: int = 1
) -> float | None:
    """First time at or after ``t_from_s`` where ``x`` reaches ``level`` going up
    (``direction=+1``) or down (``-1``), linearly interpolated between samples; None if never.
    """
    t = np.asarray(time_s, dtype=float)
    y = direction * (np.asarray(x, dtype=float) - level)
    start = int(np.searchsorted(t, t_from_s, side="left"))
    if start >= t.size:
        return None
    if y[start] >= 0.0:
        return float(t[start])
    above = np.nonzero(y[start:] >= 0.0)[0]
    if above.size == 0:
        return None
    k = start + int(above[0])
    y0, y1 = y[k - 1], y[k]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (-y0) / (y1 - y0))


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x`` (same unit as ``x``)."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x)))


def dominant_frequency_hz(
    x: np.ndarray, dt_s: float, low_hz: float, high_hz: float
) -> float | None:
    """Frequency in Hz of the largest spectral peak of ``x`` between ``low_hz`` and ``high_hz``.

    Hann-windowed FFT, zero-padded to >= 8x the record length, the peak refined by a parabola
    through the three bins around the maximum. None for a record shorter than 8 samples, a band
    outside the resolvable range, or a flat signal.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 8:
        return None
    x = x - np.mean(x)
    if not np.any(x):
        return None
    nfft = 1 << int(np.ceil(np.log2(max(8 * x.size, 4096))))
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size), nfft))
    freq = np.fft.rfftfreq(nfft, dt_s)
    band = np.nonzero((freq >= low_hz) & (freq <= high_hz))[0]
    if band.size < 3:
        return None
    k = int(band[np.argmax(spec[band])])
    if 0 < k < spec.size - 1:
        a, b, c = spec[k - 1], spec[k], spec[k + 1]
        denom = a - 2.0 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0.0 else 0.0
        return float(freq[k] + np.clip(shift, -0.5, 0.5) * (freq[1] - freq[0]))
    return float(freq[k])


def count_reversals(x: np.ndarray, hysteresis: float) -> int:
    """Number of direction reversals of ``x``: a reversal counts when ``x`` has moved at least
    ``hysteresis`` back from its last extreme (the first movement only sets the direction).
    """
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return 0
    direction, count = 0, 0
    lo = hi = ext = float(x[0])
    for v in x.tolist():
        if direction == 0:
            lo, hi = min(lo, v), max(hi, v)
            if v - lo >= hysteresis:
                direction, ext = 1, v
            elif hi - v >= hysteresis:
                direction, ext = -1, v
        elif direction == 1:
            if v > ext:
                ext = v
            elif ext - v >= hysteresis:
                direction, ext, count = -1, v, count + 1
        else:
            if v < ext:
                ext = v
            elif v - ext >= hysteresis:
                direction, ext, count = 1, v, count + 1
    return count
