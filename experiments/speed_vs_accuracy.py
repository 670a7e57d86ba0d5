"""Speed against accuracy: the reference study's Case 1 over resolution and solver settings.

    python experiments/speed_vs_accuracy.py [--end-time 1.0] [--only NAME ...] [--force]
        [--out experiments/results/speed_vs_accuracy.csv]

Case 1 (configs/study_case1.toml: no baffle, 8 deg roll at 4 rad/s, 2-D) after a 0.2 s relaxed
start, for ``--end-time`` simulated seconds, one run per setting:

- resolution l0 in {0.02, 0.014, 0.01, 0.007, 0.005} m (float32, CG tolerance 1e-5, dt 5e-4 s);
- at l0 = 0.01: CG tolerance 1e-3, 1e-4, 1e-6; dt 2.5e-4 and 1e-3 s; float64 (tolerance 1e-8);
  a neighbour-list skin of 0.5 l0; 2 solid wall layers instead of the 4 that re_lap = 4 l0 reaches;
- today's fast settings at l0 = 0.02, 0.014, 0.01, 0.007: float32, multigrid, steps of 1.25e-3
  with ``solver.dt_control = "cfl"`` (split where the flow asks for it).

Per run: cost = wall seconds per simulated second, from an interleaved timing pass after the runs
(:func:`cost_pass`: every setting warmed 0.1 s from an impulsive start, then ``--cost-repeats`` rounds
of one 20-step chunk per setting in turn; median and quartiles), beside the run's own median over its
100-step chunks (``run_cost_s_per_sim_s``, which a busy machine skews run by run), compile time, XLA's memory of the compiled
chunk (arguments + outputs + temporaries), CG iterations per step (mean), worst CFL; accuracy =
the P1 and P2 series (5 ms means) over run.peak_after (0.1 s) <= t <= end against (a) the finest run (l0 = 0.005)
and (b) linear potential-flow theory for the same roll (:func:`mpsjax.theory.linear_response`,
impulsive start, no damping): rms difference over rho g h (h = 0.31 m, 3041 Pa), and the peak's
relative difference.  Writes the CSV, a Markdown table beside it, and a chart (``.png``): cost
(log) against error, one point per setting, the Pareto front marked; a peer's cost
(experiments/results/peers/jaxsph.csv, if present) is drawn for comparison.

Runs are kept under experiments/results/raw/speed_vs_accuracy/NAME and reused unless --force.
The machine is shared: a run's cost is its own median, so compare costs measured in one go.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import bench, config, problem, simulate, theory  # noqa: E402
from mpsjax.io import read_series  # noqa: E402
from mpsjax.schedule import Schedule  # noqa: E402

BASE = {"solver.precision": "float32", "solver.cg_tol": 1e-5, "solver.dt": 5e-4, "run.settle_time": 0.2,
        "run.progress": False, "run.checkpoint_keep": 0,
        # the package's default numerics, which this chart measures (the study configs now carry the
        # (P_j + P_i) gradient that holds the 8-degree roll for longer runs; see experiments/README.md)
        **config.DEFAULT_GRADIENT_FORM, "solver.speed_max": 0.0}
SETTINGS = {
    "l0=0.02": {"l0": 0.02},
    "l0=0.014": {"l0": 0.014},
    "l0=0.01": {"l0": 0.01},
    "l0=0.007": {"l0": 0.007},
    "l0=0.005": {"l0": 0.005},
    "l0=0.01 tol=1e-3": {"l0": 0.01, "solver.cg_tol": 1e-3},
    "l0=0.01 tol=1e-4": {"l0": 0.01, "solver.cg_tol": 1e-4},
    "l0=0.01 tol=1e-6": {"l0": 0.01, "solver.cg_tol": 1e-6},
    "l0=0.01 dt=2.5e-4": {"l0": 0.01, "solver.dt": 2.5e-4},
    "l0=0.01 dt=1e-3": {"l0": 0.01, "solver.dt": 1e-3},
    "l0=0.01 float64": {"l0": 0.01, "solver.precision": "float64", "solver.cg_tol": 1e-8},
    "l0=0.01 skin=0.5": {"l0": 0.01, "solver.neighbor_skin": 0.5},
    "l0=0.01 wall_layers=2": {"l0": 0.01, "solver.wall_layers": 2},
    "l0=0.007 multigrid": {"l0": 0.007, "solver.cg_preconditioner": "multigrid"},
    "l0=0.005 multigrid": {"l0": 0.005, "solver.cg_preconditioner": "multigrid"},
    # the setting of the 10x ratio against jax-sph (experiments/peers/ratio_still_tank.py)
    "l0=0.007 dt=7.5e-4 multigrid": {"l0": 0.007, "solver.dt": 7.5e-4, "solver.cg_preconditioner": "multigrid"},
    # today's fast settings (issue 25; the design search's finer levels): float32, multigrid, steps
    # of 1.25e-3 split by the cfl control where the flow asks for it (cfl_target 0.2)
    **{f"l0={l0:g} multigrid dt=1.25e-3 cfl": {"l0": l0, "solver.dt": 1.25e-3, "solver.dt_control": "cfl",
                                               "solver.cg_preconditioner": "multigrid"}
       for l0 in (0.02, 0.014, 0.01, 0.007)},
}
REFERENCE = "l0=0.005"
PROBES = ("P1", "P2")
FIELDS = ["setting", "l0", "precision", "dt", "cg_tol", "status", "simulated_s", "particles", "fluid",
          "compile_s", "memory_mb", "cost_s_per_sim_s", "cost_q25", "cost_q75", "run_cost_s_per_sim_s", "cg_mean", "worst_cfl",
          "P1_err_ref_pct", "P2_err_ref_pct", "P1_peak_err_ref_pct", "P2_peak_err_ref_pct",
          "P1_err_lin_pct", "P2_err_lin_pct", "P1_peak_err_lin_pct", "P2_peak_err_lin_pct"]


CASE1 = str(_common.CONFIGS / "study_case1.toml")


def setting_config(name: str, end_time: float, path: str = CASE1) -> config.Config:
    """The scene (default configs/study_case1.toml) with BASE, the setting's overrides and the end time."""
    return config.load(path, {**BASE, **SETTINGS[name], "run.end_time": end_time})


def run_setting(name: str, cfg: config.Config, raw: str, force: bool) -> tuple[dict, dict]:
    """(summary, series) of one setting's run, reusing a finished run of the same config."""
    out = os.path.join(raw, name.replace(" ", "_").replace("=", ""))
    summ = os.path.join(out, "summary.json")
    if not force and os.path.exists(summ) and os.path.exists(os.path.join(out, "config.toml")) \
            and config.load(os.path.join(out, "config.toml")) == cfg:
        s = json.load(open(summ))
    else:
        print(f"running {name}", file=sys.stderr, flush=True)
        s = simulate.run(cfg, out, progress=False, overwrite=True)
    return s, read_series(os.path.join(out, "series.csv"))


def memory_mb(cfg: config.Config) -> float:
    """XLA's memory of the compiled chunk (arguments + outputs + temporaries), MB."""
    prep = problem.prepare(cfg)
    fn, _ = problem.compiled_chunk(prep.static, Schedule.of(cfg).chunk, prep.state, prep.params, prep.consts)
    m = fn.memory_analysis()
    if m is None:
        return float("nan")
    return (m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes) / 1e6


def cost_pass(cfgs: dict, repeats: int, steps: int = 20, warm: float = 0.1) -> dict:
    """Interleaved timing of every setting: each is brought to the state a real run reaches after
    its relaxed start and ``warm`` s of the roll (mpsjax.bench.warmed) and compiled, then
    ``repeats`` rounds time one ``steps``-step chunk of every setting in turn (from that state), so
    a busy machine slows all settings alike; a chunk that fails is refused (bench.timed_chunk).
    Returns name -> (median, q25, q75) wall seconds per simulated second."""
    live = {n: bench.warmed(cfg, warm, steps) for n, cfg in cfgs.items()}
    times = {n: [] for n in live}
    for _ in range(repeats):
        for n, w in live.items():
            times[n].append(bench.timed_chunk(w)[0] / cfgs[n].solver.dt)
    return {n: (float(np.median(v)), float(np.percentile(v, 25)), float(np.percentile(v, 75))) for n, v in times.items()}


def linear_theory(cfg: config.Config, t: np.ndarray) -> dict:
    """Linear potential-flow pressure at the probes for the config's roll (impulsive start), Pa."""
    m = cfg.motion
    th0, w = math.radians(m.roll_amplitude), m.frequency
    dt = 1e-3  # linear_response wants uniform times from the start of the motion: a fine grid
    grid = np.arange(0.0, t[-1] + dt, dt)
    out = {}
    for p in cfg.probes:
        if p.name in PROBES:
            pg = theory.linear_response(grid, tuple(p.position), th0 * np.sin(w * grid), th0 * w * np.cos(w * grid),
                                        -th0 * w * w * np.sin(w * grid), length=cfg.tank.length,
                                        depth=cfg.tank.fill_depth, center_z=cfg.tank.height / 2,
                                        center_x=cfg.tank.length / 2, rho=cfg.fluid.density, g=cfg.fluid.gravity)
            out[p.name] = np.interp(t, grid, pg)
    return out


def errors(t, series: dict, ref_t, ref: dict, scale: float, lo: float, hi: float) -> dict:
    """rms and peak differences (%, of scale and of the reference peak) over lo <= t <= hi."""
    sel = (t >= lo) & (t <= hi)
    res = {}
    for p in PROBES:
        a = np.asarray(series[p])[sel]
        b = np.interp(t[sel], ref_t, ref[p])
        res[f"{p}_err"] = 100 * float(np.sqrt(np.mean((a - b) ** 2))) / scale if len(a) else float("nan")
        res[f"{p}_peak_err"] = 100 * (float(a.max()) / float(b.max()) - 1) if len(a) else float("nan")
    return res


def peer_cost(path: str):
    """(label, wall s per simulated s) of the peer's still-tank rows (it cannot run the rolled tank:
    experiments/peers/README.md), or []."""
    if not os.path.exists(path):
        return []
    out = []
    for r in _common.read_rows(path):
        if r.get("case") != "still_tank":
            continue
        c = float(r["wall_s_per_sim_s"])
        if np.isfinite(c):
            out.append((f"jax-sph WCSPH, still tank, {r['particles_total']} particles (dt {float(r['dt']):.2g} s)", c))
    return out


def pareto(points):
    """Indices of the points (error, cost) not dominated by another (lower or equal in both)."""
    idx = []
    for i, (e, c) in enumerate(points):
        if not np.isfinite(e):
            continue
        if not any((e2 <= e and c2 <= c and (e2 < e or c2 < c)) for j, (e2, c2) in enumerate(points)
                   if j != i and np.isfinite(e2)):
            idx.append(i)
    return idx


def chart(rows: list[dict], path: str, peers) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    for ax, key, title in ((axes[0], "P1_err_ref_pct", f"P1 against the finest run ({REFERENCE})"),
                           (axes[1], "P1_err_lin_pct", "P1 against linear theory")):
        pts = [(r[key], r["cost_s_per_sim_s"]) for r in rows]
        for r, (e, c) in zip(rows, pts):
            if not np.isfinite(e) or not np.isfinite(c):
                continue
            lo, hi = c - r["cost_q25"], r["cost_q75"] - c
            ax.errorbar([e], [c], yerr=[[max(lo, 0)], [max(hi, 0)]], fmt="o",
                        color="C0" if r["setting"].count(" ") == 0 else "C1", ms=5)
            ax.annotate(r["setting"], (e, c), fontsize=7, xytext=(4, 3), textcoords="offset points")
        front = sorted(pareto(pts), key=lambda i: pts[i][0])
        if front:
            ax.step([pts[i][0] for i in front], [pts[i][1] for i in front], where="post", color="C3", lw=1,
                    label="Pareto front")
        for k, (lab, c) in enumerate(peers):
            ax.axhline(c, color="C2", ls="--", lw=1)
            ax.annotate(lab, (0.02, c), xycoords=("axes fraction", "data"), fontsize=7, color="C2",
                        xytext=(0, 3), textcoords="offset points")
        ax.set_yscale("log")
        ax.set_xlabel("rms error of the P1 series, % of rho g h")
        ax.set_title(title, fontsize=10)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("wall seconds per simulated second (median, quartiles)")
    fig.suptitle("Case 1 (8 deg roll, 4 rad/s), 2-D: blue = resolution ladder, orange = other settings (each named)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


COLUMNS = {"setting": "setting", "particles": "particles",
           "status": lambda r: f"{r['status']} ({r['simulated_s']:.2f} s)",
           "cost s/sim-s (q25-q75)": lambda r: f"{r['cost_s_per_sim_s']:.3g} ({r['cost_q25']:.3g}-{r['cost_q75']:.3g})",
           "compile s": ("compile_s", ".1f"), "memory MB": ("memory_mb", ".0f"), "CG it": ("cg_mean", ".1f"),
           "P1 err vs ref": ("P1_err_ref_pct", "{:.2f} %"), "P2 err vs ref": ("P2_err_ref_pct", "{:.2f} %"),
           "P1 peak vs ref": ("P1_peak_err_ref_pct", "{:+.1f} %"), "P1 err vs linear": ("P1_err_lin_pct", "{:.2f} %"),
           "P2 err vs linear": ("P2_err_lin_pct", "{:.2f} %")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=CASE1, help="scene (default configs/study_case1.toml)")
    _common.add_common_args(ap, end_time=1.0, only=SETTINGS, out=_common.RESULTS / "speed_vs_accuracy.csv")
    ap.add_argument("--force", action="store_true", help="rerun settings that have a finished run")
    ap.add_argument("--cost-repeats", type=int, default=7,
                    help="rounds of the interleaved timing pass (0: take the cost from each run's own chunks)")
    ap.add_argument("--raw", default=str(_common.RESULTS / "raw" / "speed_vs_accuracy"))
    a = ap.parse_args(argv)
    names = [n for n in SETTINGS if a.only is None or n in a.only or n == REFERENCE]
    names = [REFERENCE] + [n for n in names if n != REFERENCE]
    results = {}
    for n in names:
        cfg = setting_config(n, a.end_time, a.config)
        results[n] = (cfg, *run_setting(n, cfg, a.raw, a.force))
    costs = cost_pass({n: results[n][0] for n in names}, a.cost_repeats) if a.cost_repeats > 0 else {}
    rcfg, _, rser = results[REFERENCE]
    ref_t = np.asarray(rser["time"])
    ref = {p: np.asarray(rser[p]) for p in PROBES}
    lin = linear_theory(rcfg, ref_t)
    scale = rcfg.fluid.density * rcfg.fluid.gravity * rcfg.tank.fill_depth
    lo = rcfg.run.peak_after  # 0.1 s in Case 1: the impulsive start's spike is left out
    rows = []
    for n in names:
        cfg, s, ser = results[n]
        t = np.asarray(ser["time"])
        hi = min(float(t[-1]) if len(t) else 0.0, float(ref_t[-1]))
        e_ref = errors(t, ser, ref_t, ref, scale, lo, hi)
        e_lin = errors(t, ser, ref_t, lin, scale, lo, hi)
        st = s.get("step_time_s") or {}
        dt = cfg.solver.dt
        med = st.get("median")
        rows.append({
            "setting": n, "l0": cfg.l0, "precision": cfg.solver.precision, "dt": dt, "cg_tol": cfg.solver.cg_tol,
            "status": s["status"], "simulated_s": s["simulated_time"],
            "particles": s["particles"]["fluid"] + s["particles"]["wall"] + s["particles"]["dummy"],
            "fluid": s["particles"]["fluid"], "compile_s": s["compile_time_s"], "memory_mb": memory_mb(cfg),
            "cost_s_per_sim_s": costs[n][0] if n in costs else (med / dt if med else s["run_time_s"] / max(s["simulated_time"], 1e-12)),
            "cost_q25": costs[n][1] if n in costs else (st["q25"] / dt if med else float("nan")),
            "cost_q75": costs[n][2] if n in costs else (st["q75"] / dt if med else float("nan")),
            "run_cost_s_per_sim_s": med / dt if med else float("nan"),
            "cg_mean": s["cg_iterations"]["mean"], "worst_cfl": s["worst_cfl"],
            **{f"{k.replace('_err', '_err_ref')}_pct": v for k, v in e_ref.items()},
            **{f"{k.replace('_err', '_err_lin')}_pct": v for k, v in e_lin.items()},
        })
    base = os.path.splitext(a.out)[0]
    _common.write_table(rows, [a.out, base + ".md"], COLUMNS, csv_columns=FIELDS)
    chart(rows, base + ".png", peer_cost(str(_common.RESULTS / "peers" / "jaxsph.csv")))
    print(f"written {base}.png", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
