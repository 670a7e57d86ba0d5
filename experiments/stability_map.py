"""Stability map: which solver settings fail, when and how, on the dam break and the baffled 8-degree roll.

    python experiments/stability_map.py [--l0 0.02] [--db-l0 0.0073] [--end-time 3.0] [--db-end-T 2.5]
                                        [--only case4 default dt4 ...] [--out experiments/results/stability_map.csv]

Scenes: configs/dambreak.toml (Koshizuka & Oka's column, to T = t sqrt(2g/L) = --db-end-T, dt scaled with
l0 as in dambreak_front.py), configs/study_case3.toml and configs/study_case4.toml (8 deg roll at 4 rad/s,
baffle at 0.20 m and at the still-water level 0.31 m; their 0.5 s relaxed start kept) at --l0 for
--end-time seconds.  Each row changes one setting from the defaults (ROWS below).

Per run:
- status: the solver's own ("ok", or "unstable" with its message: NaN, escaped, CG, CFL), and beside it
  the speed runaway this script detects itself from the series' max_speed column (the largest fluid
  speed over each output interval): a row passing SPEED_FACTOR * sqrt(g H) (H: the water depth, 0.31 m
  for the tanks, the 0.292 m column for the dam break) is a blow-up at that row's time;
- t_fail: the earlier of the two, or empty; t_onset: the first time the largest speed passes
  sqrt(g H) in the tanks (already implausible for an 8 deg roll whose walls move at 0.3 m/s, but not
  yet a blow-up), 2 sqrt(g H) in the dam break (the shallow-water front speed);
- escaped: the worst number of fluid particles beyond a wall face in one step (summary.json);
- P1 noise: the RMS of P1 minus its centred moving average over 0.05 s (a box filter over the 5 ms
  series rows, so the band is about 20 Hz to the series' 100 Hz Nyquist), over 0.1 s <= t < t_fail
  (the start spike left out), Pa; beside it the solver's step-to-step noise (per-step values about
  their 5 ms mean, over the whole run);
- density drift: median over fluid particles of n_i / n0 (re = 2.1 l0, counting fluid, wall and dummy
  particles) at the last particle snapshot before t_fail, minus the same at t = 0, in %; fluid volume
  changes by about minus this (a particle method's volume is N / n in 2-D); read from snapshots written
  every --end-time / 12 s;
- CFL: largest max_speed * dt / l0 before t_fail (series) and the solver's worst over the whole run;
- CG iterations per step (mean), wall time (compile included);
- dam break only: the front error against Koshizuka & Oka (1996) at their point nearest T = 2
  (Z = (x_front + l0/2) / L, as dambreak_front.py).

Writes the CSV, a Markdown table beside it (.md) and a chart (.png).  Each run's summary is cached under
--work, so a rerun with --only redoes just those rows (--fresh ignores the cache).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import re
import sys
import time

import numpy as np

import _common

_common.setup()
from mpsjax import config, simulate  # noqa: E402
from mpsjax.io import read_pvd, read_series, read_vtp  # noqa: E402
from mpsjax.kernels import reference, weight_np  # noqa: E402

L_DB = 0.146  # dam-break column width, m
SPEED_FACTOR = 3.0
NOISE_WINDOW = 0.05  # s, moving-average width of the high-pass

SCENES = {
    # depth H of the speed bounds; onset: the largest speed passes onset * sqrt(g H) (the dam-break
    # front runs at up to 2 sqrt(g H), so its onset mark sits there)
    "dambreak": {"path": "configs/dambreak.toml", "depth": 0.292, "onset": 2.0},
    "case3": {"path": "configs/study_case3.toml", "depth": 0.31, "onset": 1.0},
    "case4": {"path": "configs/study_case4.toml", "depth": 0.31, "onset": 1.0},
}

# (id, label, overrides); "dt_factor" scales the scene's dt
ORIG_GRAD = {"solver.gradient_correction": False, "solver.wall_pressure_in_gradient": "solved"}
ROWS = [
    ("default", "defaults (gamma 0.01, diff+corr, DPC reach 0.95 l0 lambda 0.1, beta 0.90)", {}),
    ("lee", "Lee's collision (0.8 l0, e = 0.2; the default until issue 18)", {"solver.collision_model": "lee"}),
    ("g0", "gamma = 0 (pure divergence source)", {"solver.gamma": 0.0}),
    ("g0.1", "gamma = 0.1", {"solver.gamma": 0.1}),
    ("g1", "gamma = 1 (compression-only n-source)", {"solver.gamma": 1.0}),
    ("orig", "gamma = 1 + full n-source (original MPS)", {"solver.gamma": 1.0, "solver.density_source": "full"}),
    ("dt0.5", "dt x 0.5", {"dt_factor": 0.5}),
    ("dt2", "dt x 2", {"dt_factor": 2.0}),
    ("dt4", "dt x 4", {"dt_factor": 4.0}),
    ("min", "gradient min (Pj - Pmin), uncorrected, wall P solved", {"solver.gradient": "min", **ORIG_GRAD}),
    ("sum", "gradient sum (Pj + Pi), uncorrected, wall P solved, Lee's collision: the study configs' form", {"solver.gradient": "sum", **ORIG_GRAD, "solver.collision_model": "lee"}),
    ("diffnc", "gradient diff, uncorrected (walls excluded)", {"solver.gradient_correction": False}),
    ("diffws", "gradient diff + correction, wall P solved", {"solver.wall_pressure_in_gradient": "solved"}),
    ("dt2f", "dt x 2, CFL flag off (cfl_max 10)", {"dt_factor": 2.0, "solver.cfl_max": 10.0}),
    ("dt4f", "dt x 4, CFL flag off (cfl_max 10)", {"dt_factor": 4.0, "solver.cfl_max": 10.0}),
    ("nocoll", "collision off", {"solver.collision": False}),
    ("b0.8", "beta = 0.80", {"solver.surface_nd_beta": 0.8}),
    ("b0.97", "beta = 0.97", {"solver.surface_nd_beta": 0.97}),
    ("dpc", "DPC (Jandaghian 2021, lambda 0.2), reach l0 (the paper's)", {"solver.dpc_distance": 1.0, "solver.dpc_lambda": 0.2}),
    ("dpc0.05", "DPC, lambda 0.05, reach l0", {"solver.dpc_lambda": 0.05, "solver.dpc_distance": 1.0}),
    ("dpc0.95", "DPC, reach 0.95 l0, lambda 0.2", {"solver.dpc_lambda": 0.2}),
    ("dpc0.9", "DPC, reach 0.9 l0, lambda 0.2", {"solver.dpc_distance": 0.9, "solver.dpc_lambda": 0.2}),
    ("cmps", "gradient cmps (Pi + Pj - Pmin_i - Pmin_j; Khayyer & Gotoh 2008), uncorrected, wall P solved", {"solver.gradient": "cmps", **ORIG_GRAD}),
    ("dpc0.95l0", "DPC, reach 0.95 l0, lambda 0 (its collision part only)", {"solver.dpc_distance": 0.95, "solver.dpc_lambda": 0.0}),
    ("dpc0.95l0.5", "DPC, reach 0.95 l0, lambda 0.5", {"solver.dpc_distance": 0.95, "solver.dpc_lambda": 0.5}),
    ("dpc0.95l1", "DPC, reach 0.95 l0, lambda 1", {"solver.dpc_distance": 0.95, "solver.dpc_lambda": 1.0}),
    ("surfhyd", "DPC reach 0.95 l0 lambda 0.2 + surface particles at rho g l0/2 n_z (surface_pressure hydrostatic)", {"solver.dpc_lambda": 0.2, "solver.surface_pressure": "hydrostatic"}),
    ("dpcws", "DPC + gradient diff + correction, wall P solved", {"solver.wall_pressure_in_gradient": "solved"}),
    ("sumdpc", "gradient sum, uncorrected, wall P solved + DPC reach 0.95 l0", {"solver.gradient": "sum", **ORIG_GRAD}),
    # issue 24's source-term candidates, one change from the default each (then the best combined)
    ("full", "two-sided density term: density_source full (the mixed source at gamma 0.01)", {"solver.density_source": "full"}),
    ("interior", "density_source interior (two-sided except within re_nd of the surface)", {"solver.density_source": "interior"}),
    ("full0.05", "density_source full, gamma 0.05", {"solver.density_source": "full", "solver.gamma": 0.05}),
    ("full0.2", "density_source full, gamma 0.2", {"solver.density_source": "full", "solver.gamma": 0.2}),
    ("hs", "HS source (Khayyer & Gotoh 2009)", {"solver.source": "hs"}),
    ("hsecs", "HS + ECS source (Khayyer & Gotoh 2011)", {"solver.source": "hs_ecs"}),
    ("ds", "DS (Tsuruta et al. 2013) reach 0.9 l0 in place of DPC", {"solver.collision_model": "ds"}),
    ("fulll0", "density_source full + DPC collision part only (lambda 0)", {"solver.density_source": "full", "solver.dpc_lambda": 0.0}),
    ("fullds", "density_source full + DS reach 0.9 l0 in place of DPC", {"solver.density_source": "full", "solver.collision_model": "ds"}),
    ("fullhyd", "density_source full + surface_pressure hydrostatic", {"solver.density_source": "full", "solver.surface_pressure": "hydrostatic"}),
    ("sumfull", "the study configs' form ((Pj + Pi), uncorrected, wall P solved, Lee's collision) + density_source full",
     {"solver.gradient": "sum", **ORIG_GRAD, "solver.collision_model": "lee", "solver.density_source": "full"}),
    ("hl", "the higher-order Laplacian (solver.laplacian hl; Khayyer & Gotoh 2010)", {"solver.laplacian": "hl"}),
    ("hsecshl", "HS + ECS source + the higher-order Laplacian", {"solver.source": "hs_ecs", "solver.laplacian": "hl"}),
    ("fullhl", "density_source full + the higher-order Laplacian", {"solver.density_source": "full", "solver.laplacian": "hl"}),
    ("hsecsds", "HS + ECS source + DS reach 0.9 l0 in place of DPC", {"solver.source": "hs_ecs", "solver.collision_model": "ds"}),
    # the density term on positions only (solver.density_correction position, a second solve)
    ("fulldcpos", "density_source full, the density term moving positions only", {"solver.density_source": "full", "solver.density_correction": "position"}),
    ("full0.05dcpos", "density_source full, gamma 0.05, the density term moving positions only",
     {"solver.density_source": "full", "solver.gamma": 0.05, "solver.density_correction": "position"}),
]


def load_ref():
    return np.loadtxt(_common.DATA / "koshizuka_oka_1996_front_pysph.csv", delimiter=",", comments="#", skiprows=3)


def scene_config(scene: str, row_ov: dict, a) -> config.Config:
    base = config.load(str(_common.ROOT / SCENES[scene]["path"]))
    # each row changes one setting from the package defaults: the study configs' own form
    # (P_j + P_i, uncorrected, Lee's collision) is pinned back to the default first
    ov = {**config.DEFAULT_GRADIENT_FORM, **row_ov}
    f = ov.pop("dt_factor", 1.0)
    if scene == "dambreak":
        l0 = a.db_l0
        dt0 = 5e-4 * l0 / 0.0073  # as dambreak_front.py: CFL near 0.17 at the 2.5 m/s front
        end = a.db_end_T / math.sqrt(2 * base.fluid.gravity / L_DB)
    else:
        l0, dt0, end = a.l0, base.solver.dt, a.end_time
    dt = dt0 * f
    m = max(1, round(0.005 / dt))  # series rows of about 5 ms, a whole number of steps
    n_snap = 12
    return base.with_overrides({"l0": l0, "solver.dt": dt, "run.end_time": end, "run.output_interval": m * dt,
                                "run.snapshot_interval": end / n_snap, "solver.precision": a.precision, **ov})


def median_nd(path: str, l0: float, dim: int, n0: float) -> float:
    """Median over fluid particles of n_i / n0 in a snapshot (re = 2.1 l0; fluid, wall, dummy count)."""
    from scipy.spatial import cKDTree

    pts, f = read_vtp(path)
    pts = pts[:, :dim] if dim == 3 else pts[:, [0, 1]]
    kind = np.asarray(f["kind"])
    fl = np.nonzero(kind == 0)[0]
    re = 2.1 * l0
    tree = cKDTree(pts)
    n = np.zeros(len(fl))
    for k, i in enumerate(fl):
        js = tree.query_ball_point(pts[i], re)
        r = np.linalg.norm(pts[js] - pts[i], axis=1)
        n[k] = weight_np(r[r > 0], re).sum()
    return float(np.median(n) / n0)


def escaped_count(s: dict) -> int:
    """Worst escaped count: summary.json's is over the good steps only, the failing step's is in the message."""
    m = re.search(r"(\d+) fluid particle\(s\) beyond a wall face", s.get("message", ""))
    return max(int(s["escaped_particles"]), int(m.group(1)) if m else 0)


def _pct(x) -> float:
    """100 x, or NaN for a missing value (summary.json writes None where no step was recorded)."""
    return float("nan") if x is None else 100.0 * float(x)


def analyse(scene: str, cfg: config.Config, s: dict, out: str, wall: float) -> dict:
    d = read_series(os.path.join(out, "series.csv"))
    t = np.asarray(d["time"], float)
    vmax = np.asarray(d["max_speed"], float)
    g, H = cfg.fluid.gravity, SCENES[scene]["depth"]
    bound = SPEED_FACTOR * math.sqrt(g * H)
    t_solver = s["simulated_time"] if s["status"] != "ok" else None
    fast = np.nonzero(~(vmax <= bound))[0]  # NaN counts as fast
    t_run = float(t[fast[0]]) if len(fast) else None
    onset = np.nonzero(~(vmax <= SCENES[scene]["onset"] * math.sqrt(g * H)))[0]
    t_onset = float(t[onset[0]]) if len(onset) else None
    fails = [x for x in (t_solver, t_run) if x is not None]
    t_fail = min(fails) if fails else None
    if t_fail is None:
        how = "ok"
    elif t_run is not None and (t_solver is None or t_run <= t_solver):
        how = f"speed > {SPEED_FACTOR:g} sqrt(gH)"
    else:
        msg = s["message"]
        how = ("NaN" if "NaN/Inf" in msg else "escaped" if "beyond a wall" in msg else
               "CG cap" if "CG did not" in msg else "CFL" if "CFL " in msg else msg[:40])
        if "relaxed start" in msg:
            how = "settle: " + how
    good = t < t_fail if t_fail is not None else np.ones_like(t, bool)
    dt, l0 = cfg.solver.dt, cfg.l0
    res = {"scene": scene, "row": None, "label": None, "l0": l0, "dt": dt, "end_time": cfg.run.end_time,
           "status_solver": s["status"], "failure": how, "t_fail_s": t_fail, "t_onset_s": t_onset,
           "simulated_s": s["simulated_time"], "solver_message": s["message"] if s["status"] != "ok" else "",
           "escaped": escaped_count(s),
           "max_speed_before_fail": float(np.nanmax(vmax[good])) if good.any() else float("nan"),
           "cfl_before_fail": float(np.nanmax(vmax[good])) * dt / l0 if good.any() else float("nan"),
           "cfl_worst_solver": s["worst_cfl"], "cg_mean": s["cg_iterations"]["mean"], "cg_max": s["cg_iterations"]["max"],
           "wall_s": wall, "fluid_particles": s["particles"]["fluid"],
           # the fluid's volume (mpsjax.probes.fluid_volume): last good step against the first, %
           "volume_drift_pct": _pct(s.get("volume", {}).get("drift")),
           "volume_max_abs_drift_pct": _pct(s.get("volume", {}).get("max_abs_drift"))}
    # pressure noise: P1 minus its centred 0.05 s moving average
    res["P1_noise_hp_Pa"] = float("nan")
    res["P1_noise_step_Pa"] = s["probe_noise_rms"].get("P1", float("nan"))
    if "P1" in d and len(t) > 2:
        dtr = float(np.median(np.diff(t)))
        w = max(3, int(round(NOISE_WINDOW / dtr)) | 1)
        p = np.asarray(d["P1"], float)
        keep = good & (t >= 0.1)
        if keep.sum() > w:
            idx = np.nonzero(keep)[0]
            seg = p[idx[0]: idx[-1] + 1]
            ma = np.convolve(seg, np.ones(w) / w, mode="valid")
            hp = seg[w // 2: w // 2 + len(ma)] - ma
            res["P1_noise_hp_Pa"] = float(np.sqrt(np.mean(hp ** 2)))
    # density drift from the snapshots
    res["nd_drift_pct"], res["nd_drift_at_s"] = float("nan"), float("nan")
    pvd = os.path.join(out, "snapshots.pvd")
    if os.path.exists(pvd):
        snaps = read_pvd(pvd)
        if snaps:
            n0 = reference(cfg.dim, l0, cfg.solver.re_nd, cfg.solver.re_lap).n0_nd
            before = [(ts, f) for ts, f in snaps if t_fail is None or ts < t_fail - 1e-9]
            if len(before) >= 2:
                first = median_nd(os.path.join(out, before[0][1]), l0, cfg.dim, n0)
                last = median_nd(os.path.join(out, before[-1][1]), l0, cfg.dim, n0)
                res["nd_drift_pct"] = 100 * (last - first)
                res["nd_drift_at_s"] = float(before[-1][0])
    # dam break front at T ~ 2
    res["front_T"], res["front_Z_ref"], res["front_Z_sim"], res["front_err_pct"] = (float("nan"),) * 4
    if scene == "dambreak" and len(t):
        ref = load_ref()
        k = int(np.argmin(np.abs(ref[:, 0] - 2.0)))
        T = t * math.sqrt(2 * g / L_DB)
        Z = (np.asarray(d["front_x"], float) + l0 / 2) / L_DB
        Tr, Zr = ref[k]
        res["front_T"], res["front_Z_ref"] = float(Tr), float(Zr)
        if T[-1] >= Tr and (t_fail is None or t_fail * math.sqrt(2 * g / L_DB) > Tr):
            zs = float(np.interp(Tr, T, Z))
            res["front_Z_sim"], res["front_err_pct"] = zs, 100 * (zs / Zr - 1)
    return res


fmt = _common.fmt  # one cell: "–" for None or NaN


COLUMNS = {"scene": "scene", "setting": "label", "dt, s": ("dt", ".3g"), "result": "failure",
           "t fail, s": ("t_fail_s", ".2f"), "speed > onset bound at, s": ("t_onset_s", ".2f"), "escaped": "escaped",
           "CFL before fail": ("cfl_before_fail", ".2f"), "P1 noise (0.05 s high-pass), Pa": ("P1_noise_hp_Pa", ".1f"),
           "n drift, % (at s)": lambda r: fmt(r["nd_drift_pct"], "+.2f") + (
               f" ({r['nd_drift_at_s']:.2f})" if math.isfinite(r["nd_drift_pct"]) else ""),
           "volume drift, % (largest)": lambda r: fmt(r.get("volume_drift_pct", float("nan")), "+.2f") + (
               f" ({r['volume_max_abs_drift_pct']:.2f})" if math.isfinite(r.get("volume_drift_pct", float("nan"))) else ""),
           "front err T=1.94": ("front_err_pct", "{:+.1f} %"), "CG it/step": ("cg_mean", ".1f"), "wall, s": ("wall_s", ".0f")}


def plot(rows, path, scenes):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = [sc for sc in scenes if any(r["scene"] == sc for r in rows)]
    order = [r[0] for r in ROWS]
    labels = {r[0]: r[1] for r in ROWS}
    fig, axes = plt.subplots(2, len(scenes), figsize=(4.2 * len(scenes) + 3.2, 10), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 2]}, sharey=True)
    for j, sc in enumerate(scenes):
        rs = {r["row"]: r for r in rows if r["scene"] == sc}
        y_of = {rid: len(order) - 1 - k for k, rid in enumerate(order)}
        end = next(iter(rs.values()))["end_time"]
        l0 = next(iter(rs.values()))["l0"]
        ax = axes[0, j]
        for rid, r in rs.items():
            y, tf = y_of[rid], r["t_fail_s"]
            if tf is None:
                ax.barh(y, r["simulated_s"], color="tab:green", height=0.6)
            else:
                ax.barh(y, tf, color="tab:red", height=0.6)
                ax.text(tf + 0.02 * end, y, f"{tf:.2f} s {r['failure']}", va="center", fontsize=7)
            if r["t_onset_s"] is not None and (tf is None or r["t_onset_s"] < tf):
                ax.plot(r["t_onset_s"], y, "v", color="tab:orange", ms=7)
        ax.set_xlim(0, end * 1.6)
        ax.axvline(end, color="k", lw=0.5)
        ax.set_xlabel("t, s", fontsize=8)
        ax.set_title(f"{sc}, l0 = {l0:g}\ngreen: ran to the end, red: failed (when, how)\n"
                     f"v: largest speed > {SCENES[sc]['onset']:g} sqrt(gH)", fontsize=8)
        ax = axes[1, j]
        if sc == "dambreak":
            for rid, r in rs.items():
                v = r["front_err_pct"]
                if math.isfinite(v):
                    ax.barh(y_of[rid], v, color="tab:blue", height=0.6)
            ax.set_xlabel(f"front error at T = {next(iter(rs.values()))['front_T']:.2f}\nagainst Koshizuka & Oka, %", fontsize=8)
        else:
            for rid, r in rs.items():
                v = r["P1_noise_hp_Pa"]
                if math.isfinite(v):
                    ax.barh(y_of[rid], v, color="tab:green" if r["t_fail_s"] is None else "tab:red", height=0.6)
            ax.set_xscale("log")
            ax.set_xlim(10, 1e5)
            ax.set_xlabel("P1 noise, Pa: rms of P1 minus its 0.05 s\nmoving average, t >= 0.1 s, before any failure", fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    for i in range(2):
        axes[i, 0].set_yticks(range(len(order)))
        axes[i, 0].set_yticklabels([labels[rid] for rid in order[::-1]], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    _common.add_common_args(ap, l0=0.02, precision="float64", out=_common.RESULTS / "stability_map.csv",
                            only=[*SCENES, *(r[0] for r in ROWS)], work="/tmp/mpsjax_stability_map", fresh=True)
    ap.add_argument("--db-l0", type=float, default=0.0073, help="dam-break resolution, m (L/20, the config's)")
    ap.add_argument("--end-time", type=float, default=3.0, help="tank runs, s")
    ap.add_argument("--db-end-T", type=float, default=2.5, help="dam break to T = t sqrt(2g/L)")
    ap.add_argument("--reverse", action="store_true", help="go through the rows last to first (to share a scene with a second process)")
    ap.add_argument("--skip-busy", action="store_true", help="skip a row whose run directory exists without a result (another process is on it)")
    ap.add_argument("--reanalyse", action="store_true", help="recompute cached results from their run directories (no rerun)")
    a = ap.parse_args(argv)
    only = set(a.only or [])  # scene names and/or row ids: a run must match both kinds given
    want_sc = only & set(SCENES) or set(SCENES)
    want_rows = only & {r[0] for r in ROWS} or {r[0] for r in ROWS}
    results = []
    for sc in SCENES:
        for rid, label, ov in (ROWS[::-1] if a.reverse else ROWS):
            cfg = scene_config(sc, ov, a)
            tag = f"{sc}_{rid}_l0{cfg.l0:g}_T{cfg.run.end_time:.4g}_{a.precision}"
            out = os.path.join(a.work, tag)
            cache = os.path.join(out, "stability_map.json")
            selected = sc in want_sc and rid in want_rows
            if os.path.exists(cache) and not (a.fresh and selected):
                res = json.loads(pathlib.Path(cache).read_text())
                if a.reanalyse:
                    s = json.loads(pathlib.Path(out, "summary.json").read_text())
                    res = {**analyse(sc, cfg, s, out, res["wall_s"]), "row": rid, "label": label}
                    pathlib.Path(cache).write_text(json.dumps(res))
            elif selected and a.skip_busy and os.path.isdir(out):
                print(f"{sc:8s} {rid:8s} skipped: {out} exists without a result (busy, or a run that died)", flush=True)
                continue
            elif selected:
                t0 = time.perf_counter()
                s = simulate.run(cfg, out, progress=False, overwrite=True)
                res = analyse(sc, cfg, s, out, time.perf_counter() - t0)
                res["row"], res["label"] = rid, label
                pathlib.Path(cache).write_text(json.dumps(res))
            else:
                continue
            results.append(res)
            print(f"{sc:8s} {rid:8s} {res['failure']:22s} t_fail={fmt(res['t_fail_s'], '.2f')} "
                  f"onset={fmt(res['t_onset_s'], '.2f')} esc={res['escaped']} cfl={fmt(res['cfl_before_fail'], '.2f')} "
                  f"noise={fmt(res['P1_noise_hp_Pa'], '.1f')} drift={fmt(res['nd_drift_pct'], '+.2f')} "
                  f"vol={fmt(res.get('volume_drift_pct', float('nan')), '+.2f')} "
                  f"front={fmt(res['front_err_pct'], '+.1f')} cg={res['cg_mean']:.1f} wall={res['wall_s']:.0f}s", flush=True)
    if not results:
        return 0
    _common.write_table(results, a.out, COLUMNS)
    plot(results, pathlib.Path(a.out).with_suffix(".png"), list(SCENES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
