"""Signal helpers for comparing simulated time histories with theory (numpy only).

All functions take a time array ``t`` (s, shape (N,)) and a signal ``y`` (any unit, shape (N,));
frequencies are angular (rad/s).  ``dominant_frequency`` needs uniform sampling.
"""
from __future__ import annotations

import numpy as np


def _as_signal(t, y):
    """(t, y) as float arrays (N,), N >= 3, same shape; ValueError otherwise."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 3:
        raise ValueError(f"t and y must be 1-D arrays of the same length >= 3, got {t.shape}, {y.shape}")
    return t, y


def _design(t, omegas):
    """Least-squares matrix (N, 1 + 2K): columns 1, sin(w_k t), cos(w_k t) for each w_k."""
    wt = np.outer(t, omegas)
    return np.column_stack([np.ones_like(t), np.sin(wt), np.cos(wt)])


def fit_harmonics(t, y, omegas) -> dict:
    """Least-squares fit y ~ c + sum_k amplitude_k sin(omega_k t + phase_k).

    t: (N,) s; y: (N,); omegas: scalar or (K,) rad/s.  Returns {"mean": c (unit of y),
    "amplitude": (K,) >= 0 (unit of y), "phase": (K,) rad in (-pi, pi], "residual_rms": float
    (unit of y)}."""
    t, y = _as_signal(t, y)
    omegas = np.atleast_1d(np.asarray(omegas, float))
    M = _design(t, omegas)
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    K = len(omegas)
    a, b = coef[1:1 + K], coef[1 + K:]  # amp sin(wt + ph) = amp cos(ph) sin(wt) + amp sin(ph) cos(wt)
    return {"mean": float(coef[0]), "amplitude": np.hypot(a, b), "phase": np.arctan2(b, a),
            "residual_rms": float(np.sqrt(np.mean((y - M @ coef) ** 2)))}


def phasor(t, y, omega, other_omegas=()) -> complex:
    """Complex amplitude A e^{i phase} (unit of y) of y ~ c + A sin(omega t + phase) + (sinusoids
    at other_omegas, fitted alongside: a free oscillation, say), the convention of
    :func:`mpsjax.theory.pressure_harmonic`.  t: (N,) s; y: (N,); omega, other_omegas: rad/s."""
    f = fit_harmonics(t, y, [omega, *np.atleast_1d(other_omegas)])
    return complex(f["amplitude"][0] * np.exp(1j * f["phase"][0]))


def _sinusoid_residual(t, y, omega, decay=0.0):
    """Sum of squared residuals (unit of y squared) of the best least-squares fit
    c + exp(-decay (t - t_mid)) (a sin(omega t) + b cos(omega t)); omega rad/s, decay 1/s."""
    env = np.exp(-decay * (t - 0.5 * (t[0] + t[-1])))
    M = np.column_stack([np.ones_like(t), env * np.sin(omega * t), env * np.cos(omega * t)])
    coef = np.linalg.solve(M.T @ M, M.T @ y)
    return float(np.sum((y - M @ coef) ** 2))


def _damped_residual(t, y, omega):
    """Residual of the damped-sinusoid fit at omega, minimised over the decay rate (1/s)."""
    span = 10.0 / (t[-1] - t[0])
    f = lambda d: _sinusoid_residual(t, y, omega, d)
    return f(_golden_min(f, -span, span, 1e-4 * span))


def _fft_peak(t, y, lo, hi, pad=16):
    """Angular frequency (rad/s) of the largest Hann-windowed, zero-padded FFT peak in [lo, hi],
    refined by a parabola through the log-magnitudes of the peak bin and its neighbours."""
    dt = (t[-1] - t[0]) / (len(t) - 1)
    nfft = pad * (1 << int(np.ceil(np.log2(len(t)))))
    mag = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(len(y)), nfft))
    w = 2 * np.pi * np.fft.rfftfreq(nfft, dt)
    band = (w > 0) & (w >= (lo or 0.0)) & (w <= (hi if hi is not None else np.inf))
    if not band.any():
        raise ValueError(f"no FFT frequency in the band [{lo}, {hi}] rad/s")
    i = np.flatnonzero(band)[np.argmax(mag[band])]
    if 0 < i < len(mag) - 1:
        l0, l1, l2 = np.log(mag[i - 1:i + 2] + 1e-300)
        den = l0 - 2 * l1 + l2
        if den < 0:
            return w[i] + 0.5 * (l0 - l2) / den * (w[1] - w[0])
    return w[i]


def _golden_min(f, a, b, tol):
    """x in [a, b] minimising the unimodal f, to within tol (golden-section search)."""
    r = (np.sqrt(5) - 1) / 2
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - r * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + r * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def dominant_frequency(t, y, lo=None, hi=None) -> float:
    """Angular frequency (rad/s) of the strongest oscillation of a uniformly sampled signal.

    t: (N,) s, uniform; y: (N,); lo, hi: search band, rad/s (None: unbounded).  The mean is
    removed; the Hann-windowed, zero-padded FFT peak (parabolic interpolation of the log-magnitude)
    is refined by a least-squares sinusoid fit: a scan of omega within one FFT bin (2 pi / duration)
    of the peak brackets the best constant-amplitude fit, then a golden-section search minimises
    the residual of a damped sinusoid c + exp(-lambda t) (a sin omega t + b cos omega t), lambda
    fitted too, so that a decaying free oscillation is not biased (a constant-amplitude fit errs by
    ~0.3 % on 3 periods at damping ratio 0.05)."""
    t, y = _as_signal(t, y)
    dt = np.diff(t)
    if np.ptp(dt) > 1e-6 * dt.mean() or dt.min() <= 0:
        raise ValueError("dominant_frequency needs a uniformly sampled, increasing t")
    w0 = _fft_peak(t, y, lo, hi)
    bin_w = 2 * np.pi / (t[-1] - t[0])
    lo_w = max(w0 - bin_w, lo or 0.0, 0.1 * bin_w)
    hi_w = min(w0 + bin_w, hi if hi is not None else np.inf)
    grid = np.linspace(lo_w, hi_w, 41)
    j = int(np.argmin([_sinusoid_residual(t, y, w) for w in grid]))
    a, b = grid[max(j - 2, 0)], grid[min(j + 2, len(grid) - 1)]
    return float(_golden_min(lambda w: _damped_residual(t, y, w), a, b, 1e-7 * w0))


def zero_crossing_frequency(t, y) -> float:
    """Mean angular frequency (rad/s) from the upward zero crossings of the mean-removed signal.

    t: (N,) s (need not be uniform); y: (N,).  Crossing times are linearly interpolated; the result
    is 2 pi (number of crossings - 1) / (last - first crossing time).  Noise that makes spurious
    crossings biases it: smooth the signal first.  ValueError with fewer than 2 crossings."""
    t, y = _as_signal(t, y)
    y = y - y.mean()
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    if len(i) < 2:
        raise ValueError(f"need at least 2 upward zero crossings of the mean-removed signal, found {len(i)}")
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return float(2 * np.pi * (len(tc) - 1) / (tc[-1] - tc[0]))


# Impact metrics of a dam-break wall-pressure record in the units of Lobovsky et al. (2014):
# time t* = t sqrt(g / H), pressure p* = p / (rho g H).  The windows are the experiment's phases
# (H = 300 mm, tests/data/lobovsky2014_*): the front reaches the far wall near t* = 2.44, the first
# impact peak lies before t* = 3, the pressure plateau of the run-up's weight is t* 4-5.5, before the
# plunging wave returns (about t* = 5.7).
IMPACT_THRESHOLD = 0.1   # p* that marks the impact (the sensor at rest reads 0)
PEAK_WINDOW = (2.0, 3.0)
PLATEAU_WINDOW = (4.0, 5.5)


def impact_metrics(t_star, p_star, threshold: float = IMPACT_THRESHOLD, peak_window=PEAK_WINDOW,
                   plateau_window=PLATEAU_WINDOW) -> dict:
    """Impact time, first peak and plateau of a wall-pressure record.

    t_star: (N,) dimensionless time, increasing; p_star: (N,) dimensionless pressure.  Returns
    {"impact": the first t* with p* > threshold (nan if never), "peak": the largest p* in
    peak_window, "peak_time": its t*, "plateau": the mean p* over plateau_window}; ValueError when a
    window holds no sample (a record too short for the metric)."""
    t, p = _as_signal(t_star, p_star)
    out = {}
    above = np.nonzero(p > threshold)[0]
    out["impact"] = float(t[above[0]]) if above.size else float("nan")
    for name, (a, b) in (("peak", peak_window), ("plateau", plateau_window)):
        m = (t >= a) & (t < b)
        if not m.any():
            raise ValueError(f"the record (t* {t[0]:.3g}..{t[-1]:.3g}) has no sample in the {name} window [{a}, {b})")
        if name == "peak":
            k = np.argmax(np.where(m, p, -np.inf))
            out["peak"], out["peak_time"] = float(p[k]), float(t[k])
        else:
            out["plateau"] = float(np.mean(p[m]))
    return out
