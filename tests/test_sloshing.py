"""Moving-tank runs against linear potential theory (mpsjax.theory; Faltinsen & Timokha 2009,
"Sloshing", ch. 4-5: omega_n^2 = g k_n tanh(k_n h), k_n = n pi / L, and the steady wall pressure
under small roll), in the reference tank of docs/scenes.md at a coarse resolution.

One run serves two checks (to keep CI short): a 1-degree roll at omega = 4 rad/s about the tank
centre (ramped in over 0.5 s) for 3 s, ramped out, then free oscillation for 2.5 periods.
l0 = 0.023 (40 particles along the tank, 13 rows: 0.299 m of water), dt = 1e-3.

* the free oscillation's frequency is the first natural frequency of the scene's water depth
  (a whole number of rows: 0.299 m at l0 = 0.023), within 3 %;
* the amplitude of the P1 and P2 pressure at the forcing frequency during the forced part matches
  the steady linear solution within 10 % (the fit also has a component at the simulated natural
  frequency: the ramp starts a free first mode that does not decay in an inviscid run).

A second, shorter run at omega = 2 rad/s checks the forced amplitude there (mostly the
quasi-static tilt rho g theta0 L / 2 = 79 Pa at the wall).

The amplitude checks cannot tell a free surface that never moves: at omega = 2 the quasi-static tilt
alone is within 4 % of the linear solution.  The complex-harmonic checks (``*_dynamic_part_*``)
compare amplitude and phase, and the part that the tilt does not explain, with theory at the point
the probe really samples (about 1.13 l0 from the wall: ``mpsjax.theory.sampled_point``), on half
the difference of a probe and its mirror on the far wall (``theory.ROLL_CHECK_MIRRORS``): linear
roll and sway theory is odd in x - L/2, so that difference keeps all of it and drops the common
slow drift of the mean pressure while the relaxed start settles (+20 Pa over the first second at
P1, which biases a fit over one forcing period).  Two short runs, a 5 mm sway and a roll plus
sway, check sway against theory.  The scene and the fit are mpsjax.theory's
(``roll_check_config``, ``forced_phasors``); experiments/roll_regularisers.py runs them under
other solver settings.
"""
import math

import numpy as np
import pytest

from mpsjax import analysis, scene, simulate, theory
from mpsjax.io import read_series

# Every test here rolls the tank for 3-8 s (the roll4/roll2 fixtures alone took 290 and 150 s of a
# worker on a clean clone): the whole module is in the slow suite, beside the 3-D validation,
# to keep the default suite inside its 10-minute budget on 2 cores (docs/measurements.md).
pytestmark = pytest.mark.slow

PROBES = theory.ROLL_CHECK_PROBES


def _run(tmp_path, omega, forced, free, extra=None):
    cfg = theory.roll_check_config(omega, forced, free, extra)  # validated in float64 (the bundled scene is float32)
    s = simulate.run(cfg, str(tmp_path))
    assert s["status"] == "ok" and s["escaped_particles"] == 0, s["message"]
    d = read_series(str(tmp_path / "series.csv"))
    return cfg, {k: np.asarray(v) for k, v in d.items()}


def _theory_amp(cfg, omega, point):
    h = scene.still_water_depth(cfg)
    return theory.pressure_harmonic(point, length=cfg.tank.length, depth=h, omega=omega,
                                    roll_amplitude=math.radians(cfg.motion.roll_amplitude),
                                    center_z=cfg.tank.height / 2)[1]


@pytest.fixture(scope="module")
def roll4(tmp_path_factory):
    w1 = theory.natural_frequency(1, 0.92, 0.299)
    return _run(tmp_path_factory.mktemp("roll4"), 4.0, 3.0, 2.5 * 2 * math.pi / w1)


@pytest.fixture(scope="module")
def roll2(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("roll2"), 2.0, 3.2, 0.0)


def test_natural_frequency_from_free_oscillation(roll4):
    """After the roll stops, the wall pressure oscillates at omega_1 = sqrt(g k tanh(k h)) of the
    scene's depth h (5.08 rad/s for h = 0.299; 5.128 for the study's 0.31) within 3 % (measured at
    l0 = 0.02: +1.8 % from P1, +2.1 % from P2)."""
    cfg, d = roll4
    h = scene.still_water_depth(cfg)
    w1 = theory.natural_frequency(1, cfg.tank.length, h, cfg.fluid.gravity)
    free = d["time"] > cfg.motion.duration + 0.3
    for p in PROBES:
        w = analysis.dominant_frequency(d["time"][free], d[p][free], lo=0.6 * w1, hi=1.4 * w1)
        assert abs(w / w1 - 1) < 0.03, (p, w, w1)


def test_forced_roll_amplitude_at_omega_4(roll4):
    """1-degree roll at omega = 4 rad/s (0.79 omega_1): amplitude at omega of P1 and P2 within
    10 % of the steady linear solution (about 100 Pa at both probes; measured at l0 = 0.02, 4 s of
    forcing: +0.6 % at P1, +0.4 % at P2; at this test's l0 = 0.023: +4.6 % and +2.5 %)."""
    cfg, d = roll4
    h = scene.still_water_depth(cfg)
    w1 = theory.natural_frequency(1, cfg.tank.length, h, cfg.fluid.gravity)
    t = d["time"]
    win = (t > 1.0) & (t < cfg.motion.duration - cfg.motion.ramp_time)
    for p, q in PROBES.items():
        free = d["time"] > cfg.motion.duration + 0.3
        w1_sim = analysis.dominant_frequency(t[free], d[p][free], lo=0.6 * w1, hi=1.4 * w1)
        fit = analysis.fit_harmonics(t[win], d[p][win], [4.0, w1_sim])
        amp = _theory_amp(cfg, 4.0, q)
        assert abs(fit["amplitude"][0] / amp - 1) < 0.10, (p, fit["amplitude"][0], amp)


def test_forced_roll_amplitude_at_omega_2(roll2):
    """1-degree roll at omega = 2 rad/s: amplitude at omega of the odd part of P1 and P2 (probe
    minus its mirror, which keeps all of linear theory's response and drops the one wall's mean
    drifting up after the relaxed start) within 10 % of the steady linear solution at the sampled
    point (quasi-static tilt plus the dynamic part, about 80 Pa; Faltinsen & Timokha 2009).
    Measured at l0 = 0.023, 3.2 s: +1.2 % at P1, +3.0 % at P2 (the single-wall signal read -9.8 %
    and -6.9 %, most of it that drift)."""
    cfg, d = roll2
    h = scene.still_water_depth(cfg)
    w1 = theory.natural_frequency(1, cfg.tank.length, h, cfg.fluid.gravity)
    for p, (sim, th, _) in theory.forced_phasors(cfg, d, w1).items():
        assert abs(abs(sim) / abs(th) - 1) < 0.10, (p, abs(sim), abs(th))


def test_forced_roll_dynamic_part_at_omega_4(roll4):
    """1-degree roll at omega = 4 rad/s, complex harmonic (amplitude and phase) of the odd part of
    P1 and P2 at omega against the steady linear solution (mpsjax.theory.pressure_harmonic;
    Faltinsen & Timokha 2009) at the sampled point, over the forced window 0.5-2.5 s (the free mode
    fitted at the simulated natural frequency).  Theory's amplitude there is 97.9 Pa (P1) and
    96.5 Pa (P2), of which the quasi-static tilt (theory's -rho g theta (x_p - L/2)) is 74.3 Pa and
    the dynamic part 23.6 and 22.2 Pa, all in phase with theta.

    Check: |p_hat - p_hat_theory| (the error of the dynamic part p_hat - tilt) within 25 % of
    theory's dynamic part, i.e. 5.9 and 5.5 Pa, 6 % of the amplitude, so that a 10 % error of the
    pressure amplitude or a phase error of 0.06 rad (3.5 degrees) fails; a free surface that never
    moves (the tilt alone) is off by 100 % of it (24 % of the amplitude).  Measured (l0 = 0.023)
    with the default DPC (reach 0.95 l0, lambda 0.1): |P1| 94.4 Pa (dynamic part off by 18 %),
    |P2| 95.0 Pa (14 %); with Lee's collision, the default until issue 18: P1 97.5 - 1.2i Pa (5 %,
    phase -0.012 rad), P2 95.9 - 2.1i Pa (10 %, -0.022 rad); DPC at lambda 0.2 fails (26 %:
    experiments/roll_regularisers.py)."""
    cfg, d = roll4
    for p, (sim, th, tilt) in theory.forced_phasors(cfg, d, theory.simulated_natural_frequency(*roll4)).items():
        tol = 0.25 * abs(th - tilt)
        assert tol < 0.10 * abs(th)  # a 10 % amplitude error fails
        assert abs(sim - th) < tol, (p, sim, th, tilt)


def test_forced_roll_dynamic_part_at_omega_2(roll2):
    """1-degree roll at omega = 2 rad/s (0.39 omega_1): complex harmonic of the odd part of P1
    and P2 at omega against the steady linear solution (mpsjax.theory.pressure_harmonic; Faltinsen
    & Timokha 2009) at the sampled point, over 0.5-3.2 s.  Theory: 77.9 Pa (P1), 76.8 Pa (P2), of
    which the quasi-static tilt is 74.3 Pa: the dynamic part is only 3.6 and 2.5 Pa.

    P1: the dynamic part (p_hat - tilt) within 50 % of theory's, 1.8 Pa or 2.3 % of the amplitude
    (a free surface that never moves is off by 100 %, a 10 % amplitude error by 7.8 Pa); measured
    4.5 + 0.3i Pa against 3.6 Pa (+26 %).  P2 (2 l0 below the surface): the complex amplitude within
    5 % of theory's, measured 79.1 + 0.7i Pa (3.2 % off); at P2 the simulated dynamic part is twice
    theory's (4.8 against 2.5 Pa), so this check cannot tell the tilt alone (off by 3.2 %) at P2: the
    free surface's motion is checked by P1 here and by both probes at omega = 4."""
    cfg, d = roll2
    w1 = theory.natural_frequency(1, cfg.tank.length, scene.still_water_depth(cfg), cfg.fluid.gravity)
    ph = theory.forced_phasors(cfg, d, w1)
    sim, th, tilt = ph["P1"]
    tol = 0.5 * abs(th - tilt)
    assert tol < 0.10 * abs(th)  # a 10 % amplitude error fails
    assert abs(sim - th) < tol, ("P1", sim, th, tilt)
    sim, th, tilt = ph["P2"]
    assert abs(sim - th) < 0.05 * abs(th), ("P2", sim, th, tilt)


SWAY = {"motion.kind": "sway", "motion.sway_amplitude": 0.005}


@pytest.mark.parametrize("kind, extra", [
    ("sway", SWAY),
    ("roll_sway", {**SWAY, "motion.kind": "roll_sway", "motion.sway_phase": 90.0}),
])
def test_forced_sway_against_theory(kind, extra, roll4, tmp_path):
    """A 5 mm sway at omega = 4 rad/s (ramped in over 0.5 s, 3 s), alone and with the 1-degree
    roll a quarter period ahead of it (sway_phase = 90 degrees): amplitude at omega of the odd part
    of P1 and P2 within 8 % of the steady linear solution (mpsjax.theory.pressure_harmonic with
    sway_amplitude, and roll_amplitude; Faltinsen & Timokha 2009) at the sampled point, and its
    phase within 0.25 rad (sway) and 0.15 rad (roll_sway).  The free mode is fitted at the
    simulated natural frequency (roll4's free oscillation): it is larger than the forced response
    here (about 70 and 90 Pa), and a 1 % error in its frequency moves the fitted phase by about
    0.05 rad and the amplitude by 2 % (the forced window, 2.5 s, is half a beat period).

    Theory (sampled point): sway 66.4 Pa (P1), 78.1 Pa (P2), phase pi (the inertial pressure
    -rho X'' (x - L/2) and the first mode, in phase); roll_sway 118.3 Pa, phase -0.60 rad (P1),
    124.2 Pa, -0.68 rad (P2).  A sway of the wrong sign is off by pi (sway) and 1.2 rad (roll_sway).
    Measured (l0 = 0.023, with Lee's collision, the default until issue 18; the default DPC passes
    too): sway +0.7 % and +0.7 %, phase -0.090 and -0.145 rad (lagging);
    roll_sway -4.4 % and -5.6 %, phase -0.023 and -0.066 rad (so a 10 % amplitude error fails
    sway either way, roll_sway when it is low; 10 % high lands roll_sway at +5 %)."""
    cfg, d = _run(tmp_path, 4.0, 3.0, 0.0, extra)
    phase_tol = {"sway": 0.25, "roll_sway": 0.15}[kind]
    for p, (sim, th, _) in theory.forced_phasors(cfg, d, theory.simulated_natural_frequency(*roll4)).items():
        assert abs(abs(sim) / abs(th) - 1) < 0.08, (p, abs(sim), abs(th))
        assert abs(np.angle(sim / th)) < phase_tol, (p, np.angle(sim), np.angle(th))


def _violent_roll_volume(tmp_path, extra):
    """The study's unbaffled 8-degree roll at 4 rad/s (configs/study_case1.toml, impulsive start)
    under the package's form with ``extra``, coarse (l0 = 0.03, dt = 1e-3) for 2 s: summary.json's
    volume (mpsjax.probes.fluid_volume)."""
    from mpsjax import config

    cfg = config.load(config.resolve_path("study_case1"), {**config.DEFAULT_GRADIENT_FORM, "l0": 0.03, "solver.dt": 1e-3, "run.end_time": 2.0,
                             "solver.precision": "float64", "solver.cg_tol": 1e-8,  # as measured (the config ships float32)
                             "run.output_interval": 0.01, "run.settle_time": 0.2, "run.snapshot_times": [],
                             "run.progress": False, **extra})
    s = simulate.run(cfg, str(tmp_path))
    assert s["status"] == "ok" and s["escaped_particles"] == 0, s["message"]
    return s["volume"]


@pytest.mark.slow  # 30-40 s of a worker: the default suite is at its 10-minute budget on 2 cores
def test_violent_roll_holds_volume_with_two_sided_source(tmp_path):
    """Conservation of mass in the 8-degree roll: with the two-sided density term
    (solver.density_source = "full", the mixed source of Tanaka & Masunaga 2010 / Lee et al. 2011
    as the study writes it) the fluid's volume stays within 1 % over 2 s, at every step.
    Measured: +0.30 % at the end, 0.36 % at most (float64; the compression-only default grows
    it by 2.9 %, test_violent_roll_volume_grows_with_compression_only_source).  A source that
    lets expanded fluid stay expanded fails."""
    vol = _violent_roll_volume(tmp_path, {"solver.density_source": "full"})
    assert abs(vol["drift"]) < 0.01 and vol["max_abs_drift"] < 0.01, vol


@pytest.mark.slow
def test_violent_roll_volume_grows_with_compression_only_source(tmp_path):
    """The diagnosis of docs/formulation.md, held: under the compression-only default the same
    roll's volume grows by more than 2 % in 2 s (measured +2.94 % at the end, 3.37 % at most,
    float64; the two-sided source of the test above holds it to 0.30 %, so 2 % separates the two
    by a factor of seven).  When a change to the default stops the growth this test is to be
    replaced by the one above for the new default."""
    vol = _violent_roll_volume(tmp_path, {})
    assert vol["drift"] > 0.02, vol
