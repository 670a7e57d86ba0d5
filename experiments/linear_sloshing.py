"""Linear sloshing against potential theory (mpsjax.theory), in the reference tank:

1. natural frequency: a short, small sway at the first natural frequency, then free oscillation;
   the first-mode frequency of the wall pressure against omega_1 = sqrt(g k tanh(k h)) (5.128 rad/s
   for h = 0.31; the theory uses the scene's own water depth, a whole number of rows);
2. small forced roll (1 degree, omega = 2 and 4 rad/s, about the tank centre, 0.5 s ramp): the
   amplitude of the P1 and P2 pressure at the forcing frequency against the steady linear
   solution.  The simulated record still holds the free first mode started by the ramp, so the
   fit has components at omega and at the simulated omega_1 (from part 1).

    python experiments/linear_sloshing.py --l0 0.02 0.01 0.007
    python experiments/linear_sloshing.py --l0 0.007 --dt 1e-3 --free-only   # natural frequency only

Writes experiments/results/linear_sloshing.{csv,md}.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import tempfile

import numpy as np

import _common

_common.setup()
from mpsjax import analysis, config, io, scene, simulate, theory  # noqa: E402

# the bundled still-water scene: reference tank, P1 and P2, 0.2 s relaxed start, 5 ms rows
BASE = str(_common.CONFIGS / "hydrostatic.toml")
F64 = {"solver.precision": "float64", "solver.cg_tol": 1e-8}  # measured in float64 (the bundled scene is float32)


def free_oscillation(l0: float, dt: float, out: str, periods_free: float = 4.0) -> dict:
    """Sway at omega_1 for 1.5 periods (ramped over a quarter period each end), then free
    oscillation; returns the first-mode frequency of P1 and P2 after the motion stops."""
    cfg0 = config.load(BASE, {"l0": l0, "solver.dt": dt, "run.progress": False, **F64})
    h = scene.still_water_depth(cfg0)
    w1 = theory.natural_frequency(1, cfg0.tank.length, h, cfg0.fluid.gravity)
    T = 2 * math.pi / w1
    stop = 1.5 * T
    cfg = cfg0.with_overrides({"motion.kind": "sway", "motion.sway_amplitude": 0.002, "motion.frequency": w1,
                               "motion.ramp_time": 0.25 * T, "motion.duration": stop,
                               "run.end_time": round((stop + periods_free * T) / 0.005) * 0.005})
    s = simulate.run(cfg, out, overwrite=True)
    ser = io.read_series(f"{out}/series.csv")
    t = np.asarray(ser["time"])
    free = t > stop + 0.25 * T
    res = {"l0": l0, "dt": dt, "depth": h, "omega1_theory": w1, "status": s["status"], "wall_s": s["wall_time_s"]}
    for p in ("P1", "P2"):
        res[f"omega1_{p}"] = analysis.dominant_frequency(t[free], np.asarray(ser[p])[free], lo=0.6 * w1, hi=1.4 * w1)
    return res


def forced_roll(l0: float, dt: float, omega: float, omega1_sim: float, out: str, end_time: float = 6.0) -> dict:
    """1-degree roll at omega about the tank centre with a 0.5 s ramp; amplitude at omega of P1
    and P2 (least squares over t > 1 s with components at omega and omega1_sim) against theory."""
    cfg = config.load(BASE, {"l0": l0, "solver.dt": dt, "run.progress": False, **F64, "motion.kind": "roll", "motion.roll_amplitude": 1.0,
                              "motion.frequency": omega, "motion.ramp_time": 0.5, "run.end_time": end_time})
    s = simulate.run(cfg, out, overwrite=True)
    ser = io.read_series(f"{out}/series.csv")
    t = np.asarray(ser["time"])
    win = t > 1.0
    h = scene.still_water_depth(cfg)
    res = {"l0": l0, "dt": dt, "omega": omega, "depth": h, "status": s["status"], "wall_s": s["wall_time_s"]}
    for p, pos in zip(("P1", "P2"), ((0.0, 0.06), (0.0, 0.25))):
        fit = analysis.fit_harmonics(t[win], np.asarray(ser[p])[win], [omega, omega1_sim])
        _, amp, _ = theory.pressure_harmonic(pos, length=cfg.tank.length, depth=h, omega=omega,
                                             roll_amplitude=math.radians(1.0), center_z=cfg.tank.height / 2)
        res[f"amp_{p}"], res[f"amp_{p}_theory"] = float(fit["amplitude"][0]), float(amp)
        res[f"err_{p}_pct"] = 100 * (fit["amplitude"][0] / amp - 1)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common.add_common_args(ap, l0=[0.02, 0.01], out=_common.RESULTS)
    ap.add_argument("--dt", type=float, default=None, help="time step, s (default: 1e-3 for l0 >= 0.015, else 5e-4)")
    ap.add_argument("--free-only", action="store_true",
                    help="only the natural frequency (writes natural_frequency.{md,csv} instead)")
    args = ap.parse_args(argv)
    rows_f, rows_r = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for l0 in args.l0:
            dt = args.dt or (1e-3 if l0 >= 0.015 else 5e-4)
            f = free_oscillation(l0, dt, f"{tmp}/free_{l0}")
            rows_f.append(f)
            print(f, flush=True)
            w1s = 0.5 * (f["omega1_P1"] + f["omega1_P2"])
            for om in () if args.free_only else (2.0, 4.0):
                r = forced_roll(l0, dt, om, w1s, f"{tmp}/roll_{l0}_{om}")
                rows_r.append(r)
                print(r, flush=True)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    md = ["Natural frequency (free oscillation after a short sway at omega_1):", _common.markdown_table(rows_f, {
        "l0 (m)": "l0", "dt (s)": "dt", "depth (m)": ("depth", ".3f"), "ω1 theory": ("omega1_theory", ".3f"),
        "ω1 from P1": ("omega1_P1", ".3f"), "ω1 from P2": ("omega1_P2", ".3f"),
        "error vs theory at that depth": lambda f: f"{100 * (0.5 * (f['omega1_P1'] + f['omega1_P2']) / f['omega1_theory'] - 1):+.2f} %",
        "error vs 5.128": lambda f: f"{100 * (0.5 * (f['omega1_P1'] + f['omega1_P2']) / 5.128 - 1):+.2f} %",
        "wall (s)": ("wall_s", ".0f")})]
    if not args.free_only:
        md += ["Forced roll, 1 degree about the tank centre, amplitude at the forcing frequency:", _common.markdown_table(rows_r, [
            ("l0 (m)", "l0"), ("ω (rad/s)", "omega"),
            ("P1 sim / theory (Pa)", lambda r: f"{r['amp_P1']:.1f} / {r['amp_P1_theory']:.1f}"), ("error", ("err_P1_pct", "{:+.1f} %")),
            ("P2 sim / theory (Pa)", lambda r: f"{r['amp_P2']:.1f} / {r['amp_P2_theory']:.1f}"), ("error", ("err_P2_pct", "{:+.1f} %")),
            ("wall (s)", ("wall_s", ".0f"))])]
    stem = "natural_frequency" if args.free_only else "linear_sloshing"
    text = "\n\n".join(md)
    (out / f"{stem}.md").write_text(text + "\n")
    rows = [{"kind": kind, **r} for kind, rs in (("free", rows_f), ("roll", rows_r)) for r in rs]
    _common.write_csv(rows, out / f"{stem}.csv", ["kind"] + sorted({k for r in rows_f + rows_r for k in r}))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
