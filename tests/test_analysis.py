"""Signal helpers (mpsjax.analysis) on synthetic signals with known answers."""
import numpy as np
import pytest

from mpsjax import analysis

W = 5.128  # rad/s, first sloshing mode of the reference tank


def _record(periods, fs=200.0, omega=W):
    return np.arange(0.0, periods * 2 * np.pi / omega, 1.0 / fs)


def test_fit_harmonics_noise_free():
    """Linear least squares is exact on a noise-free sum of a mean and two sinusoids."""
    t = _record(4)
    y = 0.7 + 1.3 * np.sin(W * t + 0.4) + 0.25 * np.sin(2.9 * W * t - 2.0)
    fit = analysis.fit_harmonics(t, y, [W, 2.9 * W])
    assert fit["mean"] == pytest.approx(0.7, abs=1e-6)
    np.testing.assert_allclose(fit["amplitude"], [1.3, 0.25], atol=1e-6)
    np.testing.assert_allclose(fit["phase"], [0.4, -2.0], atol=1e-6)
    assert fit["residual_rms"] < 1e-9


def test_fit_harmonics_noise_residual():
    """With white noise of std s, the residual rms is ~s and the amplitude error ~s sqrt(2/N)."""
    rng = np.random.default_rng(0)
    t = _record(20)
    y = 2.0 * np.sin(W * t) + 0.05 * rng.standard_normal(t.size)
    fit = analysis.fit_harmonics(t, y, W)
    assert fit["residual_rms"] == pytest.approx(0.05, rel=0.05)
    assert fit["amplitude"][0] == pytest.approx(2.0, abs=0.01)


def test_dominant_frequency_decaying_three_periods():
    """3 periods of a decaying sinusoid (damping ratio 0.05, offset) at 200 Hz: within 0.3 %."""
    for phase in (0.0, 1.0, 2.5):
        t = _record(3)
        y = 0.3 + np.exp(-0.05 * W * t) * np.sin(W * t + phase)
        assert analysis.dominant_frequency(t, y) == pytest.approx(W, rel=3e-3)


def test_dominant_frequency_two_sinusoids_noise_band():
    """Sum of two sinusoids + noise + decay (10 periods): the strongest one, or the weaker one
    when the band excludes the strongest, each within 0.3 %."""
    rng = np.random.default_rng(1)
    t = _record(10)
    y = (0.3 + np.exp(-0.02 * W * t) * np.sin(W * t + 1.0) + 0.2 * np.sin(2.7 * W * t + 0.3)
         + 0.02 * rng.standard_normal(t.size))
    assert analysis.dominant_frequency(t, y) == pytest.approx(W, rel=3e-3)
    assert analysis.dominant_frequency(t, y, lo=2 * W) == pytest.approx(2.7 * W, rel=3e-3)
    assert analysis.dominant_frequency(t, y, hi=2 * W) == pytest.approx(W, rel=3e-3)


def test_dominant_frequency_needs_uniform_sampling():
    t = np.sort(np.random.default_rng(2).uniform(0, 5, 500))
    with pytest.raises(ValueError, match="uniform"):
        analysis.dominant_frequency(t, np.sin(W * t))


def test_zero_crossing_frequency():
    """Upward crossings of a (decaying, offset) sinusoid are one period apart; < 2 crossings fails."""
    t = _record(6.3)
    y = 0.1 + np.exp(-0.01 * W * t) * np.sin(W * t + 1.0)
    assert analysis.zero_crossing_frequency(t, y) == pytest.approx(W, rel=1e-3)
    with pytest.raises(ValueError, match="zero crossings"):
        analysis.zero_crossing_frequency(t[:100], np.sin(W * t[:100]))
