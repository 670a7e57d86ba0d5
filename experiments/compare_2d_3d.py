"""2-D against 3-D: Case 1 of the study (8-degree roll at omega = 4 rad/s, no baffle) run from the
same config in 2-D and with `dim = 3` (the full 0.46 m width) at the same l0, compared by the peak
P1 and P2 (t >= 0.1 s: the impulsive start left out) and by the rms difference of the two series.

    python experiments/compare_2d_3d.py --l0 0.03 --end-time 2.4 --settle-time 0.2 --precision float32

Writes experiments/results/compare_2d_3d.{md,png} and the runs under /tmp/mpsjax_2d3d/.
The roll axis is parallel to the width, so the 3-D flow is 2-D as long as nothing breaks the
symmetry across the width: agreement here is what justifies the 2-D default.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import config, io, plot, simulate  # noqa: E402


def _finished(out: str, cfg):
    """The summary of the run in `out` when it finished ("ok") with exactly the config `cfg`, else None."""
    summary, toml = pathlib.Path(out, "summary.json"), pathlib.Path(out, "config.toml")
    if not (summary.exists() and toml.exists()):
        return None
    s = json.loads(summary.read_text())
    return s if s.get("status") == "ok" and config.load(str(toml)) == cfg else None


def period_peaks(t, y, omega: float, start: float = 0.1):
    """Peak of y in each forcing period [start + k T, start + (k + 1) T), T = 2 pi / omega s.
    t, y: (M,) arrays (s, Pa). Returns a list of (t_from, t_to, peak, t_peak, whole), whole False
    for a last period the series ends inside."""
    T = 2 * np.pi / omega
    rows, t0 = [], start
    while t0 < t[-1]:
        sel = (t >= t0) & (t < t0 + T)
        if sel.any():
            i = np.argmax(np.where(sel, y, -np.inf))
            rows.append((t0, min(t0 + T, float(t[-1])), float(y[i]), float(t[i]), t0 + T <= t[-1] + 1e-9))
        t0 += T
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common.add_common_args(ap, l0=0.03, end_time=2.4, precision=None, work="/tmp/mpsjax_2d3d", out=_common.RESULTS)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--case", default="study_case1")
    ap.add_argument("--settle-time", type=float, default=None, help="relaxed start, s (default: the config's)")
    ap.add_argument("--preconditioner", default="multigrid", choices=["jacobi", "multigrid"],
                    help="CG preconditioner of both runs (default multigrid: the same answer to the CG tolerance, fewer iterations)")
    ap.add_argument("--reuse", action="store_true",
                    help="take a finished run from --work when its config.toml is this run's config (re-make the tables only)")
    a = ap.parse_args(argv)
    res, series = {}, {}
    for dim in (2, 3):
        over = {"dim": dim, "l0": a.l0, "run.end_time": a.end_time, "solver.dt": a.dt, "run.progress": False,
                "solver.cg_preconditioner": a.preconditioner}
        if a.settle_time is not None:
            over["run.settle_time"] = a.settle_time
        if a.precision:
            over["solver.precision"] = a.precision
        cfg = config.load(str(_common.CONFIGS / f"{a.case}.toml"), over)
        out = f"{a.work}/{dim}d"
        res[dim] = (a.reuse and _finished(out, cfg)) or simulate.run(cfg, out, overwrite=True)
        series[dim] = {k: np.asarray(v) for k, v in io.read_series(f"{out}/series.csv").items()}
        print(dim, res[dim]["status"], res[dim]["peaks"], f"{res[dim]['wall_time_s']:.0f} s", flush=True)
    n = min(len(series[2]["time"]), len(series[3]["time"]))
    peaks, periods = [], []
    t2, t3 = np.asarray(series[2]["time"])[:n], np.asarray(series[3]["time"])[:n]
    for p in ("P1", "P2"):
        a2, a3 = res[2]["peaks"][p], res[3]["peaks"][p]
        d = series[3][p][:n] - series[2][p][:n]
        peaks.append({"probe": p, "2d": a2, "3d": a3, "rel": 100 * (a3 / a2 - 1), "rms_diff": np.sqrt(np.mean(d ** 2)),
                      "rms_2d": np.std(series[2][p][:n])})
        for r2, r3 in zip(period_peaks(t2, series[2][p][:n], cfg.motion.frequency),
                          period_peaks(t3, series[3][p][:n], cfg.motion.frequency)):
            periods.append({"probe": p, "period": f"{r2[0]:.2f}-{r2[1]:.2f}" + ("" if r2[4] else " (cut by the end)"),
                            "2d": f"{r2[2]:.0f} at {r2[3]:.2f}", "3d": f"{r3[2]:.0f} at {r3[3]:.2f}",
                            "rel": 100 * (r3[2] / r2[2] - 1)})
    runs = [{"run": f"{dim}-D", "particles": sum(v for k, v in s["particles"].items() if k != "inactive"),
             "steps": s["steps"], "wall": s["wall_time_s"], "rate": s["particle_steps_per_s"],
             "cg": f"{s['cg_iterations']['mean']:.0f} / {s['cg_iterations']['max']}", "escaped": s["escaped_particles"]}
            for dim, s in res.items()]
    md = [f"Case `{a.case}`, l0 = {a.l0}, Δt = {a.dt}, {a.end_time} s after a {cfg.run.settle_time} s relaxed start, "
          f"{cfg.solver.precision}, CG {a.preconditioner}; peaks of the 5 ms box-filtered series for t ≥ 0.1 s.",
          _common.markdown_table(peaks, {
              "probe": "probe", "peak 2-D (Pa)": ("2d", ".0f"), "peak 3-D (Pa)": ("3d", ".0f"), "3-D vs 2-D": ("rel", "{:+.1f} %"),
              "rms difference of the series (Pa)": ("rms_diff", ".0f"),
              "rms of the 2-D series about its mean (Pa)": ("rms_2d", ".0f")}),
          f"Per forcing period (T = 2π/ω = {2 * np.pi / cfg.motion.frequency:.3f} s) from t = 0.1 s: "
          "the peak of each series in each period, so that a crest the window cuts is seen as such.",
          _common.markdown_table(periods, {"probe": "probe", "period (s)": "period", "peak 2-D (Pa) at t": "2d",
                                           "peak 3-D (Pa) at t": "3d", "3-D vs 2-D": ("rel", "{:+.1f} %")}),
          _common.markdown_table(runs, {"run": "run", "particles": "particles", "steps": "steps", "wall (s)": ("wall", ".0f"),
                                        "particle-steps/s": ("rate", ".3g"), "CG mean / max": "cg", "escaped": "escaped"})]
    text = "\n\n".join(md)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare_2d_3d.md").write_text(text + "\n")
    plot.time_histories([("2-D", series[2]), ("3-D (probes at mid-width)", series[3])], ["P1", "P2"],
                        str(out / "compare_2d_3d.png"), title=f"{a.case}: 2-D against 3-D, l0 = {a.l0}",
                        filter_note="5 ms box-filter means")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
