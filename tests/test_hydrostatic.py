"""Still water against hydrostatics (docs/scenes.md, the reference tank): pressure rho g d at
depth d, end-wall force rho g h^2 / 2, particles at rest; in 2-D at the bundled resolution (and,
slow, coarser) and in 3-D (slow).  The 2-D run is configs/hydrostatic.toml through the CLI, made
once per session (tests/runs.py; tests/test_outputs.py reads its files too)."""
import json
import os

import numpy as np
import pytest

from mpsjax import config, scene, simulate
from mpsjax.io import read_series
from runs import CONFIGS, hydrostatic_2d as _hydrostatic_2d

# the bundled still-water config runs in float32; tests validated in float64 name it
F64 = {"solver.precision": "float64", "solver.cg_tol": 1e-8}
RHO_G = 1000.0 * 9.81


@pytest.fixture(scope="module")
def hydrostatic_2d(tmp_path_factory):
    """(exit code, folder) of configs/hydrostatic.toml as bundled, with a mid-tank water-level gauge."""
    return _hydrostatic_2d(tmp_path_factory)


def test_hydrostatic_2d_pressure_and_rest(hydrostatic_2d):
    """Still water for 1 s at l0 = 0.01: P1 within 3 % of rho g d (d = 0.25 m); P2 within 10 %
    (d = 0.06 m: the P = 0 surface row sits l0/2 below the true surface, 0.5 l0 rho g = 49 Pa);
    no particle beyond a wall, no NaN, and the largest fluid speed at the end below 1 cm/s (measured
    4.9 mm/s at the bundled dt = 1e-3; the bare formulation blows up within 0.7 s, with collision it keeps 0.17 m/s)."""
    code, out = hydrostatic_2d
    assert code == 0
    s = json.load(open(out / "summary.json"))
    d = read_series(str(out / "series.csv"))
    t = np.array(d["time"])
    assert s["status"] == "ok" and t[-1] > 0.99 and s["simulated_time"] >= 1.0 - 1e-9
    tail = t > 0.8
    p1, p2 = np.mean(np.array(d["P1"])[tail]), np.mean(np.array(d["P2"])[tail])
    assert abs(p1 / (RHO_G * 0.25) - 1) < 0.03, p1
    assert abs(p2 / (RHO_G * 0.06) - 1) < 0.10, p2
    assert s["final_max_speed"] < 0.01, s["final_max_speed"]
    assert s["escaped_particles"] == 0
    assert all(np.isfinite(v).all() for v in map(np.array, d.values()))
    # the water-level gauge reads the still-water depth (top of the highest particle) within l0/2
    assert np.abs(np.array(d["G_mid"]) - 0.31).max() < 0.005


def test_hydrostatic_2d_volume(hydrostatic_2d):
    """The fluid-volume observable (mpsjax.probes.fluid_volume) in still water, whose volume is the
    filled area, 0.92 m x 0.31 m = 0.2852 m^2 per m of width (mass conservation; nothing flows in
    or out): the first step after the relaxed start within 0.5 % of it (measured +0.19 %: the row
    under the surface, its support cut by the surface, counts a little more than one cell), and the
    drift over 1 s within 1 % (measured +0.38 %, under the default's compression-only source; issue
    24 asks for 0.5 % over 30 s).  An estimate without the surface rule (tests/test_probes.py) would
    count the top row's cut support as expansion and read high at the first step."""
    _, out = hydrostatic_2d
    v = json.load(open(out / "summary.json"))["volume"]
    d = read_series(str(out / "series.csv"))
    assert abs(v["first_step"] / (0.92 * 0.31) - 1) < 0.005, v
    assert abs(v["drift"]) < 0.01 and v["max_abs_drift"] < 0.01, v
    assert np.all(np.abs(np.array(d["volume"]) / (0.92 * 0.31) - 1) < 0.01)


@pytest.mark.slow
def test_hydrostatic_2d_at_rest_coarse(tmp_path):
    """(Slow: the default suite's 2-D hydrostatic test is the bundled config at l0 = 0.01, above.)
    Still water at l0 = 0.02 (15 rows, 0.30 m deep), 0.2 s relaxed start then 1 s: largest fluid
    speed below 1 cm/s at the end, P1 within 3 % of rho g (0.30 - l0/2 - 0.06), nothing beyond a
    wall.  (P = 0 sits on the top row's centres, l0/2 below the lattice surface: at this resolution
    that offset alone is 4 % of rho g d; measured -3.3 % of rho g d, +0.9 % of the offset value.)"""
    cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"), {"l0": 0.02, "tank.fill_depth": 0.30, **F64,
                                                                  "gauges.0.name": "G_mid", "gauges.0.x": 0.46})
    s = simulate.run(cfg, str(tmp_path), progress=False)
    assert s["status"] == "ok" and s["escaped_particles"] == 0
    assert s["final_max_speed"] < 0.01, s["final_max_speed"]
    d = read_series(str(tmp_path / "series.csv"))
    t = np.array(d["time"])
    p1 = np.mean(np.array(d["P1"])[t > 0.8])
    assert abs(p1 / (RHO_G * (0.24 - 0.01)) - 1) < 0.03, p1
    # the water-level gauge reads the still-water depth (top of the highest particle) within l0/2
    assert np.abs(np.array(d["G_mid"]) - 0.30).max() < 0.01


def test_hydrostatic_2d_wall_force(hydrostatic_2d):
    """Still water (the bundled config, l0 = 0.01, h = 0.31 m: 31 rows): the time-mean pressure
    force on each end wall (series.csv wall_force_left/right, N per m, outward positive) over
    0.5-1 s within 3 % of the hydrostatic rho g h^2 / 2 = 471.4 N/m (h = scene.still_water_depth);
    a 10 % pressure error is off by 8 % or more.

    The offset: the face's first wall layer, at z = (j + 1/2) l0, sums l0 p_j, the midpoint rule,
    exact for p = rho g (h_s - z) with h_s where the pressure extrapolates to 0, so F = rho g
    h_s^2 / 2.  The top fluid row (centres at h - l0/2) carries P = 0; were that the zero, F would
    be 3.2 % below rho g h^2/2.  Measured: -1.6 % on both faces (464.0 N/m), i.e. h_s =
    h - 0.24 l0; P1 (fluid particles, 0.06 m up, same window) puts its own zero at h - 0.29 l0, and
    the two agree within 0.2 l0 (measured 0.05 l0): a 10 % error of the wall particles' pressure
    alone moves h_s by 1.5 l0 (and F by 10 %)."""
    code, out = hydrostatic_2d
    assert code == 0
    cfg = config.load(str(out / "config.toml"))
    h = scene.still_water_depth(cfg)
    assert abs(h - 0.31) < 1e-9
    d = read_series(str(out / "series.csv"))
    t = np.array(d["time"])
    tail = t > 0.5
    ref = RHO_G * h ** 2 / 2
    for face in ("wall_force_left", "wall_force_right"):
        f = np.mean(np.array(d[face])[tail])
        assert abs(f / ref - 1) < 0.03, (face, f, ref)
        h_wall = np.sqrt(2 * f / RHO_G)
        h_p1 = 0.06 + np.mean(np.array(d["P1"])[tail]) / RHO_G
        assert abs(h_wall - h_p1) < 0.2 * cfg.l0, (face, h_wall, h_p1)


@pytest.mark.slow
def test_hydrostatic_3d(tmp_path):
    """Still water in 3-D, the same code at a coarse resolution (l0 = 0.03, a 0.3 x 0.12 x 0.3 tank,
    0.21 m deep, dt = 1e-3, 0.2 s relaxed start then 1 s), with the full number-density source
    (`solver.density_source = "full"`): P1 within 3 % of rho g (d - l0/2) (d = 0.15 m; at this
    coarse l0 the P = 0 surface row, l0/2 below the true surface, is worth 10 % of rho g d, as in the
    2-D l0 = 0.02 test), P1 steady (its mean over the last 0.2 s within 1 % of that over
    0.2-0.4 s), nothing beyond a wall, no NaN, largest speed below 1 cm/s.  Measured: -1.4 % and
    0.14 cm/s at 1 s.  With the default compression-only source the top three layers expand
    at about 1.2 cm/s, P1 and P2 climbing with them (+2.3 % and +7.5 % over 0.35 s): the reason this
    scene names the source.  (Run for 3 s it stays at 0.14-0.23 cm/s.  It is not the default: in
    2-D at l0 = 0.02 the full source grows away after 0.8-2.4 s; see experiments/README.md.)"""
    cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"),
                      {"dim": 3, "l0": 0.03, "tank.length": 0.3, "tank.width": 0.12, "tank.height": 0.3,
                       "tank.fill_depth": 0.21, "solver.dt": 1e-3, "solver.density_source": "full", **F64,
                       "run.end_time": 1.0, "run.settle_time": 0.2, "run.output_interval": 0.01,
                       "probes.0.position": [0.0, 0.06, 0.06], "probes.1.position": [0.0, 0.06, 0.15]})
    s = simulate.run(cfg, str(tmp_path), progress=False)
    assert s["status"] == "ok", s["message"]
    d = read_series(str(tmp_path / "series.csv"))
    t = np.array(d["time"])
    assert t[-1] > 0.99 and all(np.isfinite(v).all() for v in map(np.array, d.values()))
    P1 = np.array(d["P1"])
    p1 = np.mean(P1[t > 0.8])
    assert abs(p1 / (RHO_G * (0.15 - 0.015)) - 1) < 0.03, p1
    assert abs(p1 / np.mean(P1[(t > 0.2) & (t < 0.4)]) - 1) < 0.01, p1
    assert s["escaped_particles"] == 0 and s["final_max_speed"] < 0.01, s["final_max_speed"]


def test_hydrostatic_2d_higher_order_laplacian(tmp_path):
    """solver.laplacian = 'hl' (Khayyer & Gotoh 2010) solves the same still water: 0.5 s at
    l0 = 0.04 (float64), P1 (d = 0.25 m) within 5 % of rho g d (measured -3.2 %, as the standard
    Laplacian's run beside it, -3.3 %: six particles deep), and the two within 1 % of each other
    (measured 0.02 %); a broken weight or scale (a factor off in hl_coef) moves P1 by that factor."""
    out = {}
    for lap in ("standard", "hl"):
        cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"), {**F64, "l0": 0.04, "run.end_time": 0.5, "run.settle_time": 0.1,
                                                              "run.snapshot_times": [], "solver.laplacian": lap})
        s = simulate.run(cfg, str(tmp_path / lap), progress=False)
        assert s["status"] == "ok"
        d = read_series(str(tmp_path / lap / "series.csv"))
        t = np.array(d["time"])
        out[lap] = float(np.mean(np.array(d["P1"])[t > 0.3]))
    assert abs(out["hl"] / (RHO_G * 0.25) - 1) < 0.05, out
    assert abs(out["hl"] / out["standard"] - 1) < 0.01, out


def test_hydrostatic_2d_step_forms(tmp_path):
    """The step's forms of issue 24 hold the same still water: 0.5 s at l0 = 0.04 (float64),
    P1 (d = 0.25 m) within 5 % of rho g d and within 2 % of the standard step's run beside it:
    the hydrostatic split (solver.pressure_split, P - rho g (z_top - z) solved for), the density
    term moving positions only (solver.density_correction, two solves) and the exact projection
    with the split (solver.laplacian = 'projection', its wall pressure extrapolated from the
    fluid).  Measured -4.3 % (standard), -4.5 % (split), -4.3 % (position), -4.3 % (projection):
    six particles deep, the lattice's own offset.  A lost factor moves P1 by that factor (the
    projection's proj_coef is 0.75; the split's P_h is 100 % of P1)."""
    forms = {"standard": {}, "split": {"solver.pressure_split": "hydrostatic"},
             "position": {"solver.density_correction": "position"},
             "projection": {"solver.laplacian": "projection", "solver.pressure_split": "hydrostatic"}}
    out = {}
    for name, sets in forms.items():
        cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"), {**F64, "l0": 0.04, "run.end_time": 0.5, "run.settle_time": 0.1,
                                                              "run.snapshot_times": [], "solver.density_source": "full", **sets})
        s = simulate.run(cfg, str(tmp_path / name), progress=False)
        assert s["status"] == "ok" and s["escaped_particles"] == 0, (name, s["status"])
        d = read_series(str(tmp_path / name / "series.csv"))
        t = np.array(d["time"])
        out[name] = float(np.mean(np.array(d["P1"])[t > 0.3]))
    for name, p1 in out.items():
        assert abs(p1 / (RHO_G * 0.25) - 1) < 0.05, out
        assert abs(p1 / out["standard"] - 1) < 0.02, out
