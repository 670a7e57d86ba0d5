"""Objectives (mpsjax.objectives). Reference: the definitions themselves — the log-mean-exp bounds
max(x) - tau log R <= smax <= max(x), its limit as tau -> 0, and its derivative (softmax weights)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import config, objectives
from mpsjax.config import ConfigError

from scenes import SMALL_TANK


def test_smooth_max_bounds_limit_and_derivative():
    rng = np.random.default_rng(0)
    x = rng.normal(1000.0, 300.0, 200)
    for tau in (300.0, 30.0, 3.0, 0.3):
        s = float(objectives.smooth_max(x, tau))
        assert x.max() - tau * np.log(len(x)) - 1e-9 <= s <= x.max() + 1e-9
    assert abs(float(objectives.smooth_max(x, 0.01)) - x.max()) < 0.1
    g = np.asarray(jax.grad(lambda v: objectives.smooth_max(v, 30.0))(jnp.asarray(x)))
    w = np.exp((x - x.max()) / 30.0)
    np.testing.assert_allclose(g, w / w.sum(), rtol=1e-10)
    mask = np.arange(200) < 50
    assert float(objectives.smooth_max(x, 0.01, mask)) == pytest.approx(x[:50].max(), abs=0.1)


def test_interval_means_match_series_rows():
    """The box filter is the one series.csv uses (a last partial interval included)."""
    v = np.random.default_rng(1).normal(size=(53, 2))
    rows = np.array([v[a: a + 10].mean(axis=0) for a in range(0, 53, 10)])
    np.testing.assert_allclose(np.asarray(objectives.interval_means(v, 10)), rows, rtol=1e-14)


def test_parse_and_window_errors():
    cfg = config.loads(SMALL_TANK + '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n')
    assert objectives.parse(cfg, "peak:P1").index == 0
    assert objectives.parse(cfg, "force:right").index == 1
    for bad in ("peak:P9", "force:top", "max:P1"):
        with pytest.raises(ConfigError, match="--objective"):
            objectives.parse(cfg, bad)
    with pytest.raises(ConfigError, match="--window"):
        objectives.window_of(cfg, (0.5, 0.1))


def test_parse_checks_window_and_temperature_once():
    """The Objective carries its window and temperature, checked when it is parsed (the edge), so
    that evaluate and evaluate_rows take none: a window outside the run and a temperature that is
    not a finite number > 0 are ConfigErrors naming --window / --temperature."""
    cfg = config.loads(SMALL_TANK + '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n')
    end = cfg.run.end_time
    obj = objectives.parse(cfg, "peak:P1", window=(0, end / 2), temperature=np.float32(20.0))
    assert obj.window == (0.0, end / 2) and obj.temperature == 20.0 and isinstance(obj.temperature, float)
    assert objectives.parse(cfg, "peak:P1").window is None
    for w in ((0.0, 2 * end), (end / 2, end / 4), (-1.0, end / 2)):
        with pytest.raises(ConfigError, match="--window"):
            objectives.parse(cfg, "peak:P1", window=w)
    for t in (0.0, -5.0, float("nan"), float("inf"), True, "50"):
        with pytest.raises(ConfigError, match="--temperature"):
            objectives.parse(cfg, "peak:P1", temperature=t)


def test_cyclepeak_and_combined_are_means_of_cycle_maxima():
    """Reference: the definitions. A synthetic P1 row series with one known maximum per forcing cycle
    (T = 2 pi / omega): cyclepeak -> the mean of the maxima of the whole cycles after SKIP_CYCLES
    as tau -> 0; combined = the weighted sum of the probes' cyclepeaks; a window with no whole cycle
    is refused; evaluate (per step) equals evaluate_rows on the box-filtered rows."""
    cfg = config.loads(SMALL_TANK + '[motion]\nkind = "roll"\nroll_amplitude = 1.0\nfrequency = 4.0\n'
                       '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n[[probes]]\nname = "P2"\nposition = [0.0, 0.1]\n'
                       ).with_overrides({"run.end_time": 10.0})
    T = objectives.period(cfg)
    t = (np.arange(2000) + 0.5) * 0.005
    k = np.floor(t / T).astype(int)
    peaks = 1000.0 + 100.0 * np.arange(k.max() + 1)  # cycle k peaks at 1000 + 100 k
    phase = (t / T) % 1.0
    p1 = peaks[k] * np.exp(-((phase - 0.5) / 0.02) ** 2)
    rows = np.stack([p1, 0.5 * p1], axis=1)
    cyc = objectives.cycles(cfg, objectives.window_of(cfg, None, objectives.parse(cfg, "cyclepeak:P1")))
    assert [round(a / T) for a, _ in cyc] == [2, 3, 4, 5]  # 6.37 cycles in 10 s; the first 2 left out
    want = np.mean([r[(t >= a) & (t < b)].max() for a, b in cyc for r in [p1]])
    got = float(objectives.evaluate_rows(objectives.parse(cfg, "cyclepeak:P1", temperature=0.01), cfg, rows, t))
    assert got == pytest.approx(want, abs=0.5) and want == pytest.approx(np.mean(peaks[2:6]), rel=5e-3)
    comb = float(objectives.evaluate_rows(objectives.parse(cfg, "combined:2*P1+P2", temperature=0.01), cfg, rows, t))
    assert comb == pytest.approx(2.5 * want, abs=1.5)
    with pytest.raises(ConfigError, match="--window.*whole forcing cycle"):
        objectives.window_of(cfg, (0.1, 1.0), objectives.parse(cfg, "cyclepeak:P1"))
    with pytest.raises(ConfigError, match="run.end_time"):
        objectives.window_of(cfg.with_overrides({"run.end_time": 3.0}), None, objectives.parse(cfg, "cyclepeak:P1"))
    for bad in ("combined:P1+-1*P2", "combined:P1+Q", "combined:", "cyclepeak:P7"):
        with pytest.raises(ConfigError, match="--objective"):
            objectives.parse(cfg, bad)
    with pytest.raises(ConfigError, match="periodic motion"):
        objectives.parse(config.loads(SMALL_TANK + '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n'), "cyclepeak:P1")
    # per step: 5 steps per row at dt = 1e-3 and output_interval 5 ms
    steps = np.repeat(rows, 5, axis=0)
    c2 = cfg.with_overrides({"solver.dt": 1e-3})
    a = float(objectives.evaluate(objectives.parse(c2, "cyclepeak:P1"), c2, steps, np.zeros((len(steps), 2))))
    b = float(objectives.evaluate_rows(objectives.parse(c2, "cyclepeak:P1"), c2, rows, t))
    assert a == pytest.approx(b, rel=1e-12)
