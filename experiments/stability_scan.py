"""Still-water scan of the docs/method.md choices: which variants stay at rest, and how accurate.

    python experiments/stability_scan.py --l0 0.02 --end-time 1.0 [--out experiments/results/stability_scan.csv]
    python experiments/stability_scan.py --l0 0.02 --end-time 8.0 --only 8 9 10 E F --out experiments/results/stability_long.csv

For each variant: status, time of failure, final largest fluid speed, mean probe pressure over
the last 20 % of the run against rho g d (d = effective water depth above the probe), CG iterations.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import config, simulate  # noqa: E402
from mpsjax.io import read_series  # noqa: E402

BARE = {"solver.gradient": "sum", "solver.gradient_correction": False, "solver.wall_pressure_in_gradient": "solved",
        "solver.surface_fluid": "F", "solver.surface_wall": "F_or_nd", "solver.surface_nd_beta": 0.97,
        "solver.density_source": "full", "solver.collision": False, "run.settle_time": 0.0}
# the defaults of session 1 (rows 1-8): no shifting, the Laplacian sums over the particles present
OLD = {"solver.laplacian_empty": "ignore", "solver.shifting": 0.0}
BARE = {**BARE, **OLD}
# a ladder from docs/method.md's bare formulation to the default, one change per row, then ablations
VARIANTS = {
    "1 bare METHOD.md: (Pj+Pi), walls solved, full n-source": BARE,
    "2 + collision (prototype)": {**BARE, "solver.collision": True},
    "3 + corrected (Pj-Pi) gradient": {**BARE, "solver.collision": True, "solver.gradient": "diff", "solver.gradient_correction": True},
    "4 + wall pressure excluded from gradient": {**BARE, "solver.collision": True, "solver.gradient": "diff", "solver.gradient_correction": True, "solver.wall_pressure_in_gradient": "excluded"},
    "5 + fluid surface |F| or n* test": {**BARE, "solver.collision": True, "solver.gradient": "diff", "solver.gradient_correction": True, "solver.wall_pressure_in_gradient": "excluded", "solver.surface_fluid": "F_or_nd"},
    "6 + compression-only n-source": {**BARE, "solver.collision": True, "solver.gradient": "diff", "solver.gradient_correction": True, "solver.wall_pressure_in_gradient": "excluded", "solver.surface_fluid": "F_or_nd", "solver.density_source": "compression"},
    "7 + beta = 0.90 (no relaxed start)": {**OLD, "run.settle_time": 0.0},
    "8 + 0.2 s relaxed start (bundled config)": OLD,
    "9 + empty support counts as P = 0 in the Laplacian": {"solver.shifting": 0.0},
    "10 + shifting A = 0.002 (solver defaults)": {},
    "A default without collision": {"solver.collision": False},
    "B default without clamping": {"solver.clamp_negative": False},
    "C default with gamma = 1 (original source)": {"solver.gamma": 1.0},
    "D default with Koshizuka (Pj-Pmin) gradient": {"solver.gradient": "min", "solver.gradient_correction": False, "solver.wall_pressure_in_gradient": "solved"},
    "E default without shifting": {"solver.shifting": 0.0},
    "F default with the Laplacian ignoring empty support": {"solver.laplacian_empty": "ignore"},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # --only: the row labels, the text before the first space (1 .. 10, A .. F)
    _common.add_common_args(ap, l0=0.02, end_time=1.0, precision="float64", only=[n.split()[0] for n in VARIANTS],
                            work="/tmp/mpsjax_scan", out=_common.RESULTS / "stability_scan.csv")
    a = ap.parse_args(argv)
    base = config.load(str(_common.CONFIGS / "hydrostatic.toml"))
    rows = []
    for name, ov in VARIANTS.items():
        if a.only and not any(name.startswith(s + " ") for s in a.only):
            continue
        cfg = base.with_overrides({"l0": a.l0, "run.end_time": a.end_time, "solver.precision": a.precision,
                                   "solver.cg_tol": 1e-8 if a.precision == "float64" else 1e-5, **ov})
        out = os.path.join(a.work, name.split()[0])
        s = simulate.run(cfg, out, progress=False, overwrite=True)
        d = read_series(os.path.join(out, "series.csv"))
        n = len(d["time"])
        tail = slice(int(0.8 * n), n) if n else slice(0, 0)
        depth = (s["particles"]["fluid"] / round(cfg.tank.length / cfg.l0)) * cfg.l0  # lattice rows * l0
        res = {"variant": name, "status": s["status"], "end_or_failure_s": s["simulated_time"],
               "final_max_speed_m_s": s["final_max_speed"], "cg_mean": s["cg_iterations"]["mean"]}
        for p in cfg.probes:
            exp = cfg.fluid.density * cfg.fluid.gravity * (depth - p.position[-1])
            v = np.array(d[p.name])[tail]
            res[f"{p.name}_err_pct"] = 100 * (v.mean() / exp - 1) if len(v) else float("nan")
            res[f"{p.name}_std_Pa"] = v.std() if len(v) else float("nan")
        rows.append(res)
        print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in res.items()), flush=True)
    _common.write_table(rows, [a.out], echo=False)


if __name__ == "__main__":
    sys.exit(main())
