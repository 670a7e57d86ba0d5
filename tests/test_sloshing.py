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
"""
import math
import os

import numpy as np
import pytest

from mpsjax import analysis, config, scene, simulate, theory
from mpsjax.io import read_series

L0, DT = 0.023, 1e-3
# the bundled still-water scene (reference tank, P1 and P2, 0.2 s relaxed start, 5 ms rows) rolled
BASE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "hydrostatic.toml")
ROLL = {"motion.kind": "roll", "motion.roll_amplitude": 1.0, "motion.ramp_time": 0.5, "run.progress": False,
        "solver.precision": "float64", "solver.cg_tol": 1e-8}  # validated in float64 (the bundled scene is float32)
PROBES = {"P1": (0.0, 0.06), "P2": (0.0, 0.25)}


def _run(tmp_path, omega, forced, free):
    over = {**ROLL, "l0": L0, "solver.dt": DT, "motion.frequency": omega,
            "run.end_time": round((forced + free) / 0.005) * 0.005}
    if free > 0:
        over["motion.duration"] = forced
    cfg = config.load(BASE, over)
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
    forcing: +0.6 % at P1, +0.4 % at P2)."""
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


def test_forced_roll_amplitude_at_omega_2(tmp_path):
    """1-degree roll at omega = 2 rad/s: amplitude at omega of P1 and P2 within 10 % of the steady
    linear solution (quasi-static tilt plus the dynamic part, about 80 Pa; measured at l0 = 0.02,
    4 s: -0.3 % at P1, -7.9 % at P2)."""
    cfg, d = _run(tmp_path, 2.0, 3.2, 0.0)
    h = scene.still_water_depth(cfg)
    w1 = theory.natural_frequency(1, cfg.tank.length, h, cfg.fluid.gravity)
    t = d["time"]
    win = t > 1.0
    for p, q in PROBES.items():
        fit = analysis.fit_harmonics(t[win], d[p][win], [2.0, w1])
        amp = _theory_amp(cfg, 2.0, q)
        assert abs(fit["amplitude"][0] / amp - 1) < 0.10, (p, fit["amplitude"][0], amp)
