"""Still water under the formulation candidates of issue 18: does it stay at rest, and how close
are the probes and the end-wall force to hydrostatics?

    python experiments/still_water.py [--l0 0.01] [--end-time 2.0] [--precision float32]
                                      [--only default dpc0.95 ...] [--out experiments/results/still_water.csv]

Runs configs/hydrostatic.toml (the reference tank, 0.31 m of water, 0.2 s relaxed start; float32
with cg_tol 1e-6 as bundled, or float64 with cg_tol 1e-8) under each variant (VARIANTS below: one
change from the package defaults each; the "why still water moves" variants one change from
`full` each, docs/formulation.md).  Per run: status; the largest fluid speed at the end and
over the last 0.2 s; the mean of P1 (0.06 m) and P2 (0.25 m) over the last 0.2 s against
rho g (0.31 - z) and the mean left-wall force over the last 0.2 s against rho g h^2 / 2
(h = 0.31 m), g the run's gravity;
the fluid volume's drift over the run (summary.json's volume.drift, %); the largest speed over the
second before each of SPEED_MARKS (when still water starts to move).  --reanalyse recomputes
the cached rows from their run folders.
Each run's row is cached beside its run directory under --work; --fresh reruns.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import config, simulate  # noqa: E402
from mpsjax.io import read_series  # noqa: E402

VARIANTS = {
    "default": ("package defaults (diff + correction, walls excluded, DPC reach 0.95 l0, lambda 0.1)", {}),
    "lee": ("Lee's collision (the default until issue 18)", {"solver.collision_model": "lee"}),
    "study": ("the study configs' form: (P_j + P_i), uncorrected, wall P solved, Lee's collision", _common.STUDY_FORM),
    "cmps": ("gradient cmps (Khayyer & Gotoh 2008), uncorrected, wall P solved, Lee's collision",
             {**_common.STUDY_FORM, "solver.gradient": "cmps"}),
    "dpc1": ("DPC (Jandaghian et al. 2021), lambda 0.2, reach l0 (the paper's)", {"solver.dpc_distance": 1.0, "solver.dpc_lambda": 0.2}),
    "dpc1_l0": ("DPC, lambda 0 (its collision part only), reach l0", {"solver.dpc_distance": 1.0, "solver.dpc_lambda": 0.0}),
    "dpc0.95": ("DPC, lambda 0.2, reach 0.95 l0", {"solver.dpc_lambda": 0.2}),
    "dpc0.9": ("DPC, lambda 0.2, reach 0.9 l0", {"solver.dpc_distance": 0.9, "solver.dpc_lambda": 0.2}),
    "dpc0.95_noshift": ("DPC reach 0.95 l0, lambda 0.2, particle shifting off", {"solver.dpc_lambda": 0.2, "solver.shifting": 0.0}),
    "dpc0.95_F_and_nd": ("DPC reach 0.95 l0, lambda 0.2, fluid surface needs both tests (surface_fluid = F_and_nd)",
                         {"solver.dpc_lambda": 0.2, "solver.surface_fluid": "F_and_nd"}),
    "lee_surfhyd": ("Lee's collision + surface_pressure hydrostatic",
                    {"solver.collision_model": "lee", "solver.surface_pressure": "hydrostatic"}),
    "dpc0.95_surfhyd": ("DPC reach 0.95 l0, lambda 0.2 + surface_pressure hydrostatic",
                        {"solver.dpc_lambda": 0.2, "solver.surface_pressure": "hydrostatic"}),
    "dpc0.9_surfhyd": ("DPC reach 0.9 l0, lambda 0.2 + surface_pressure hydrostatic",
                       {"solver.dpc_distance": 0.9, "solver.dpc_lambda": 0.2, "solver.surface_pressure": "hydrostatic"}),
    "surfhyd": ("package defaults + surface_pressure hydrostatic", {"solver.surface_pressure": "hydrostatic"}),
    # issue 24's source-term candidates, one change from the default each
    "full": ("two-sided density term: density_source full (the mixed source at gamma 0.01)", {"solver.density_source": "full"}),
    "interior": ("density_source interior (two-sided except within re_nd of the surface)", {"solver.density_source": "interior"}),
    "full0.05": ("density_source full, gamma 0.05", {"solver.density_source": "full", "solver.gamma": 0.05}),
    "full0.2": ("density_source full, gamma 0.2", {"solver.density_source": "full", "solver.gamma": 0.2}),
    "hs": ("HS source (Khayyer & Gotoh 2009)", {"solver.source": "hs"}),
    "hsecs": ("HS + ECS source (Khayyer & Gotoh 2011)", {"solver.source": "hs_ecs"}),
    "ds": ("DS (Tsuruta et al. 2013) reach 0.9 l0 in place of DPC", {"solver.collision_model": "ds"}),
    "study_full": ("the study configs' form + density_source full", {**_common.STUDY_FORM, "solver.density_source": "full"}),
    "full_l0": ("density_source full + DPC collision part only (lambda 0)", {"solver.density_source": "full", "solver.dpc_lambda": 0.0}),
    "full_surfhyd": ("density_source full + surface_pressure hydrostatic",
                     {"solver.density_source": "full", "solver.surface_pressure": "hydrostatic"}),
    # why still water starts to move after 2-3 s (docs/formulation.md, "Why still water moves"):
    # one change from `full` each
    "full_noshift": ("density_source full, particle shifting off", {"solver.density_source": "full", "solver.shifting": 0.0}),
    "full_shift0.01": ("density_source full, shifting 0.01", {"solver.density_source": "full", "solver.shifting": 0.01}),
    "full_nocorr": ("density_source full, no corrective matrix", {"solver.density_source": "full", "solver.gradient_correction": False}),
    "full_lee": ("density_source full, Lee's collision in place of DPC", {"solver.density_source": "full", "solver.collision_model": "lee"}),
    "full_nocollision": ("density_source full, no collision model", {"solver.density_source": "full", "solver.collision": False}),
    "full_dt5e-4": ("density_source full, dt 5e-4", {"solver.density_source": "full", "solver.dt": 5e-4}),
    "full_relap3": ("density_source full, re_lap 3", {"solver.density_source": "full", "solver.re_lap": 3.0}),
    "full0": ("density_source full, gamma 0 (divergence source only)", {"solver.density_source": "full", "solver.gamma": 0.0}),
    "full0.003": ("density_source full, gamma 0.003", {"solver.density_source": "full", "solver.gamma": 0.003}),
    "full0.005": ("density_source full, gamma 0.005", {"solver.density_source": "full", "solver.gamma": 0.005}),
    "full_relap2.1": ("density_source full, re_lap 2.1 (the Laplacian's reach that of the gradient)",
                      {"solver.density_source": "full", "solver.re_lap": 2.1}),
    "full_rend3": ("density_source full, re_nd 3 (gradient, divergence and number density reach 3 l0)",
                   {"solver.density_source": "full", "solver.re_nd": 3.0}),
    "full_wallsolved": ("density_source full, wall pressure solved in the gradient",
                        {"solver.density_source": "full", "solver.wall_pressure_in_gradient": "solved"}),
    "full_wallrep": ("density_source full, wall pressure in the gradient repulsive (solved, pair term max(P_j - P_i, 0))",
                     {"solver.density_source": "full", "solver.wall_pressure_in_gradient": "repulsive"}),
    "full_wallzero": ("density_source full, wall pressure in the gradient as zero",
                      {"solver.density_source": "full", "solver.wall_pressure_in_gradient": "zero"}),
    "full_lapignore": ("density_source full, laplacian_empty ignore", {"solver.density_source": "full", "solver.laplacian_empty": "ignore"}),
    "full_hl": ("density_source full, the higher-order Laplacian (solver.laplacian hl)",
                {"solver.density_source": "full", "solver.laplacian": "hl"}),
    "default_hl": ("the default with the higher-order Laplacian (solver.laplacian hl)", {"solver.laplacian": "hl"}),
    "full0.02": ("density_source full, gamma 0.02", {"solver.density_source": "full", "solver.gamma": 0.02}),
    "full_g0.25": ("density_source full, gravity a quarter (2.45 m/s^2; probes against its rho g d)",
                   {"solver.density_source": "full", "fluid.gravity": 9.81 / 4}),
    "full0.003_shift0.001": ("density_source full, gamma 0.003, shifting 0.001",
                             {"solver.density_source": "full", "solver.gamma": 0.003, "solver.shifting": 0.001}),
    "full0.003_shift0.001_settle1": ("density_source full, gamma 0.003, shifting 0.001, a 1 s relaxed start",
                                     {"solver.density_source": "full", "solver.gamma": 0.003, "solver.shifting": 0.001,
                                      "run.settle_time": 1.0}),
    "full0.003_dt5e-4": ("density_source full, gamma 0.003, dt 5e-4", {"solver.density_source": "full", "solver.gamma": 0.003, "solver.dt": 5e-4}),
    "full_dcpos": ("density_source full, the density term's pressure moves positions only (solver.density_correction position)",
                   {"solver.density_source": "full", "solver.density_correction": "position"}),
    "default_dcpos": ("the default, its density term's pressure moving positions only", {"solver.density_correction": "position"}),
    "full0.05_dcpos": ("density_source full, gamma 0.05, the density term moving positions only",
                       {"solver.density_source": "full", "solver.gamma": 0.05, "solver.density_correction": "position"}),
    "full_split": ("density_source full, the solve for P - P_h (solver.pressure_split hydrostatic)",
                   {"solver.density_source": "full", "solver.pressure_split": "hydrostatic"}),
    "full_projection": ("density_source full, the exact projection J J^T (solver.laplacian projection)",
                        {"solver.density_source": "full", "solver.laplacian": "projection"}),
    "full_projection_split": ("density_source full, the exact projection with the hydrostatic split",
                              {"solver.density_source": "full", "solver.laplacian": "projection", "solver.pressure_split": "hydrostatic"}),
    "full_shiftdiff": ("density_source full, the density term moving positions only, shifting's gradient of n (solver.shifting_form diff)",
                       {"solver.density_source": "full", "solver.density_correction": "position", "solver.shifting_form": "diff"}),
    "default0.003": ("the default (compression-only source) at gamma 0.003", {"solver.gamma": 0.003}),
    "full0.003_surfhyd": ("density_source full, gamma 0.003 + surface_pressure hydrostatic",
                          {"solver.density_source": "full", "solver.gamma": 0.003, "solver.surface_pressure": "hydrostatic"}),
}
RHO, DEPTH, LATE = 1000.0, 0.31, 0.2
SPEED_MARKS = (1, 2, 4, 6, 8, 12, 16, 20, 25, 30)  # s


def measure(out: str, s: dict, g: float = 9.81) -> dict:
    """The row of one finished (or stopped) run in out; g, m/s^2, the run's gravity (the probes and
    the wall force are read against rho g d and rho g h^2 / 2)."""
    rho_g = RHO * g
    d = {k: np.asarray(v) for k, v in read_series(out + "/series.csv").items()}
    t = d["time"]
    row = {"status": s["status"], "t_end": round(float(t[-1]), 3) if t.size else 0.0}
    if not t.size:
        return row
    late = t > t[-1] - LATE
    row["final_max_speed_cm_s"] = round(100 * float(d["max_speed"][-1]), 2)
    row["late_max_speed_cm_s"] = round(100 * float(d["max_speed"][late].max()), 2)
    for p, z in (("P1", 0.06), ("P2", 0.25)):
        row[f"{p}_err_%"] = round(100 * (float(d[p][late].mean()) / (rho_g * (DEPTH - z)) - 1), 2)
    row["wall_force_ratio"] = round(float(d["wall_force_left"][late].mean()) / (rho_g * DEPTH**2 / 2), 4)
    # the largest speed over the second before each mark (how and when still water starts to move)
    half_row = 0.5 * float(t[1] - t[0]) if t.size > 1 else 0.0  # the last row's time is its interval's middle
    marks = [m for m in SPEED_MARKS if m <= t[-1] + half_row + 1e-9]
    row["max_speed_by_time_cm_s"] = " ".join(
        f"{m:g}s:{100 * float(d['max_speed'][(t > m - 1.0) & (t <= m + half_row + 1e-9)].max()):.2f}" for m in marks)
    vol = s.get("volume") or {}
    row["volume_drift_%"] = None if vol.get("drift") is None else round(100 * vol["drift"], 3)
    row["wall_s"] = round(s["wall_time_s"], 1)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=0.01, end_time=2.0, precision="float32", only=VARIANTS, work="/tmp/mpsjax_still_water",
                            fresh=True, out=_common.RESULTS / "still_water.csv")
    ap.add_argument("--reanalyse", action="store_true", help="recompute cached rows from their run folders (no rerun)")
    a = ap.parse_args(argv)
    rows = []
    for name, (label, ov) in VARIANTS.items():
        if a.only and name not in a.only:
            continue
        tol = 1e-6 if a.precision == "float32" else 1e-8
        over = {"l0": a.l0, "run.end_time": a.end_time, "run.progress": False, "run.snapshot_times": [],
                "solver.precision": a.precision, "solver.cg_tol": tol, **ov}
        out = os.path.join(a.work, f"{name}_l0{a.l0:g}_T{a.end_time:g}_{a.precision}")
        cfg = config.load(str(_common.CONFIGS / "hydrostatic.toml"), over)

        head = {"variant": name, "label": label, "l0": a.l0, "end_time": a.end_time, "precision": a.precision}
        row = _common.run_row(pathlib.Path(out, "still_water.json"), head,
                              lambda: simulate.run(cfg, out, progress=False, overwrite=True),
                              lambda s: measure(out, s, cfg.fluid.gravity), fresh=a.fresh, reanalyse=a.reanalyse)
        rows.append(row)
        print(row, flush=True)
    return _common.write_rows(rows, a.out)


if __name__ == "__main__":
    sys.exit(main())
