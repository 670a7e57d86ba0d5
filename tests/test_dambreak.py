"""Dam breaks against published experiments: the surge-front position of Koshizuka & Oka (1996)
(tests/data/koshizuka_oka_1996_front_pysph.csv), and the impact time and pressure plateau on the
far wall of Lobovsky et al. (2014), J. Fluids Struct. 48 (tests/data/lobovsky2014_H300_pressure_*.csv;
the metrics are mpsjax.analysis.impact_metrics).  The finer Lobovsky run is slow."""
import os
from types import SimpleNamespace

import numpy as np
import pytest

from mpsjax import analysis, config, simulate
from mpsjax.io import read_series
from runs import CONFIGS


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_dambreak_front_koshizuka_oka(tmp_path, shared_data):
    """Surge front against Koshizuka & Oka (1996) (L = 0.146 m, Z = x/L, T = t sqrt(2 g / L)) at
    l0 = L/20, on the distance travelled Z - 1 (the error on Z itself is diluted by the column's
    own width: at T = 0.77 a front 40 % too far along is 8 % on Z).

    Distance travelled: at T = 0.38 (reference Z - 1 = 0.111 = 2.2 l0/L) within 1 l0/L (measured
    -0.35 l0/L, -16 %; a column that never moves is off by 2.2 l0/L); for 0.5 < T <= 2.5 within 45 %
    of the reference's (measured +40 %, +40 %, +26 %, +31 %, +35 % at T = 0.77, 1.15, 1.54, 1.94,
    2.32: mpsjax runs ahead of the experiment, every stabilisation variant and the bare formulation
    alike; see experiments/README.md).  A 45 % tolerance fails a front that runs a further 10 %
    ahead, not one 10 % behind: the solver's own lead uses most of it.
    On Z (kept): within 10 % while T <= 0.8 (measured -1.6 %, +8.0 %), within 25 % for all measured
    T <= 2.5 (+12 to +22 % for 1 < T <= 2.5).  A solver without pressure (Z stays 1) fails."""
    cfg = config.load(os.path.join(CONFIGS, "dambreak.toml"), {"run.end_time": 0.22})
    s = simulate.run(cfg, str(tmp_path), progress=False)
    assert s["status"] == "ok", s["message"]
    assert s["escaped_particles"] == 0
    d = read_series(str(tmp_path / "series.csv"))
    L = 0.146
    T = np.array(d["time"]) * np.sqrt(2 * 9.81 / L)
    Z = (np.array(d["front_x"]) + cfg.l0 / 2) / L  # front of the particle's cell, not its centre
    ref = np.loadtxt(shared_data / "koshizuka_oka_1996_front_pysph.csv", delimiter=",", comments="#", skiprows=3)
    sel = (ref[:, 0] > 0) & (ref[:, 0] <= 2.5)
    Tr, Zr = ref[sel, 0], ref[sel, 1]
    Zs = np.interp(Tr, T, Z)
    table = list(zip(Tr, Zr, Zs))
    err = np.abs(Zs / Zr - 1)
    early = Tr <= 0.8
    assert err[early].max() < 0.10, table
    assert err.max() < 0.25, table
    # the distance travelled: absolute (in l0/L) where it is a couple of spacings, relative beyond
    first = Tr <= 0.5
    assert first.any() and (~first).sum() >= 4
    assert np.all(np.abs(Zs - Zr)[first] < cfg.l0 / L), table
    assert np.all(np.abs((Zs - 1) / (Zr - 1) - 1)[~first] < 0.45), table
    assert Zs[-1] > 2.0  # the front has moved


LOBOVSKY_H = 0.3


def _lobovsky(out, shared_data, l0):
    """The Lobovsky et al. (2014) dam break (configs/dambreak_lobovsky.toml) at l0, dt scaled from
    the config's 5e-4 s at 0.01 m, to t = 1.0 s: metrics {sensor: (simulated, measured)}
    (mpsjax.analysis.impact_metrics; tests/data/lobovsky2014_H300_pressure_*.csv), the run's
    summary and series."""
    cfg = config.load(os.path.join(CONFIGS, "dambreak_lobovsky.toml"), {"l0": l0, "solver.dt": 5e-4 * l0 / 0.01})
    s = simulate.run(cfg, str(out), progress=False)
    assert s["status"] == "ok", s["message"]
    d = read_series(str(out / "series.csv"))
    ts = np.array(d["time"]) * np.sqrt(cfg.fluid.gravity / LOBOVSKY_H)
    res = {}
    for p, f in (("P1", "P1_y3mm"), ("P3", "P3_y30mm")):
        ref = np.loadtxt(shared_data / f"lobovsky2014_H300_pressure_{f}.csv", delimiter=",", comments="#", skiprows=4)
        sim = analysis.impact_metrics(ts, np.array(d[p]) / (cfg.fluid.density * cfg.fluid.gravity * LOBOVSKY_H))
        res[p] = (sim, analysis.impact_metrics(ref[:, 0], ref[:, 1]))
    return SimpleNamespace(metrics=res, summary=s, series=d)


@pytest.fixture(scope="module")
def lobovsky(tmp_path_factory, shared_data):
    """The Lobovsky dam break at l0 = 0.02 (dt 1e-3)."""
    return _lobovsky(tmp_path_factory.mktemp("lobovsky"), shared_data, 0.02)


@pytest.fixture(scope="module")
def lobovsky_fine(tmp_path_factory, shared_data):
    """The Lobovsky dam break at l0 = 0.01 (dt 5e-4), the config's resolution."""
    return _lobovsky(tmp_path_factory.mktemp("lobovsky_fine"), shared_data, 0.01)


def test_dambreak_impact_time_lobovsky(lobovsky):
    """Impact time on the far wall against Lobovsky et al. (2014), J. Fluids Struct. 48 (H = 300 mm;
    tests/data/lobovsky2014_H300_pressure_*.csv): the first p > 0.1 rho g H at sensor 1 (3 mm above
    the floor, measured t sqrt(g/H) = 2.444) and sensor 3 (30 mm, 2.509) within 5 %.  Measured at
    l0 = 0.02 with the default DPC: +4.1 % and +1.4 % (Lee's collision: the same;
    experiments/dambreak_lobovsky.py).  A front 10 % slow or fast fails; so does a wall that never
    feels the water (no impact: NaN)."""
    for p, (sim, ref) in lobovsky.metrics.items():
        assert abs(sim["impact"] / ref["impact"] - 1) < 0.05, (p, sim, ref)


def test_dambreak_volume_lobovsky(lobovsky):
    """The fluid-volume observable (mpsjax.probes.fluid_volume) in the Lobovsky dam break at
    l0 = 0.02, whose volume is the released column's, 0.6 m x 0.3 m = 0.18 m^2 per m of width: the
    first step within 0.5 % of it (measured +0.08 %), and to t = 1 s within 6 % (measured +3.7 %
    under the default, +2.4 % under the study form: experiments/results/volume_check.md; part of
    it is the estimator's, which grows with the surface's length, 44 to 140 particles here).  The
    6 % bound is a guard against a collapse that loses or gains much more, not issue 24's 1 %."""
    v = lobovsky.summary["volume"]
    assert abs(v["first_step"] / 0.18 - 1) < 0.005, v
    assert abs(v["drift"]) < 0.06 and v["max_abs_drift"] < 0.06, v


def test_dambreak_plateau_lobovsky(lobovsky):
    """The pressure plateau (mean p over t sqrt(g/H) in [4, 5.5)) against Lobovsky et al. (2014),
    J. Fluids Struct. 48 (tests/data/lobovsky2014_H300_pressure_*.csv: 0.646 and 0.589 rho g H at
    sensors 1 and 3), two-sided within 10 % at l0 = 0.02.  Measured under the default: +2.4 % and
    +2.2 % (experiments/dambreak_lobovsky.py).  This resolution only: at l0 = 0.01 the default
    reads 15-19 % high (the strict xfail below), so a pass here is not convergence (at this l0 the
    run-up jet is a few particles thick and climbs half as high: experiments/dambreak_plateau.py);
    it fails a solver whose run-up weight is 10 % off at the coarse level."""
    for p, (sim, ref) in lobovsky.metrics.items():
        assert abs(sim["plateau"] / ref["plateau"] - 1) < 0.10, (p, sim, ref)


@pytest.mark.slow
def test_dambreak_impact_time_lobovsky_fine(lobovsky_fine):
    """As test_dambreak_impact_time_lobovsky at l0 = 0.01: within 5 %; measured -1.0 % and -1.3 %."""
    for p, (sim, ref) in lobovsky_fine.metrics.items():
        assert abs(sim["impact"] / ref["impact"] - 1) < 0.05, (p, sim, ref)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the plateau reads 15-19 % high at l0 = 0.01 and converges there (+19.6 % at "
                                       "0.007): a known limitation (docs/limitations.md, docs/formulation.md)")
def test_dambreak_plateau_lobovsky_fine(lobovsky_fine):
    """The pressure plateau (mean p over t sqrt(g/H) in [4, 5.5), the run-up's weight, before the
    returning wave) against Lobovsky et al. (2014), J. Fluids Struct. 48: within 10 % at both
    sensors (measured 0.646 and 0.589 rho g H), at l0 = 0.01.  Known to fail (strict xfail, so that
    a fix shows): +19.2 % and +15.0 % (Lee's collision: +18.4 % and +17.2 %).  At l0 = 0.02 the
    default reads +2.4 % and +2.2 % (test_dambreak_plateau_lobovsky), which does not survive refinement:
    the coarse jet is under-resolved, and from l0 = 0.01 to 0.007 the plateau moves 1.5 %
    (experiments/dambreak_plateau.py), so it converges about 19 % above this measured realisation."""
    for p, (sim, ref) in lobovsky_fine.metrics.items():
        assert abs(sim["plateau"] / ref["plateau"] - 1) < 0.10, (p, sim, ref)
