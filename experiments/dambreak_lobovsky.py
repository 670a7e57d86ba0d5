"""Dam-break impact pressure against Lobovsky et al. (2014), the H = 300 mm case.

    python experiments/dambreak_lobovsky.py [--l0 0.02 0.01] [--set KEY=VALUE ...] [--tag NAME]
                                            [--out experiments/results/dambreak_lobovsky.csv]

Runs configs/dambreak_lobovsky.toml (column 0.6 m x H = 0.3 m, tank 1.61 m, no gate) at each l0
(dt scaled with l0 from the config's 5e-4 s at 0.01 m) and compares the far-wall pressure at the
paper's sensors 1 (3 mm above the floor) and 3 (30 mm) with the measured series in tests/data
(p* = p / (rho g H) against t* = t sqrt(g / H); one realisation, "peak event 5", of a repeated
experiment).  Metrics (mpsjax.analysis.impact_metrics): the impact time (first p* > 0.1), the first
peak (largest p* for t* in [2, 3)) and the plateau (mean p* over t* in [4, 5.5)).  The simulated
record is the solver's 2 ms box-filtered series; the measured one is sampled at about 0.3 ms (the
measured peak is a spike of about 1 ms, so a box-filtered peak is not comparable with it: the peak
is reported, the timing and the plateau are what a test asserts).

Writes the CSV, a Markdown table beside it and a PNG of both records.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import analysis, config, simulate  # noqa: E402
from mpsjax.io import read_series  # noqa: E402

H = 0.3
SENSORS = {"P1": "lobovsky2014_H300_pressure_P1_y3mm.csv", "P3": "lobovsky2014_H300_pressure_P3_y30mm.csv"}


def load_ref(name):
    """(t*, p*) of a measured series."""
    d = np.loadtxt(_common.DATA / name, delimiter=",", comments="#", skiprows=4)
    return d[:, 0], d[:, 1]


def run(l0: float, out: str, overrides: dict):
    """Run the scene at l0 into out; returns (cfg, summary, {probe: (t*, p*)})."""
    base = config.load(str(_common.CONFIGS / "dambreak_lobovsky.toml"))
    ov = {"l0": l0, "solver.dt": 5e-4 * l0 / 0.01, "run.progress": False, **overrides}
    m = max(1, round(0.002 / ov["solver.dt"]))
    ov["run.output_interval"] = m * ov["solver.dt"]
    cfg = base.with_overrides(ov)
    s = simulate.run(cfg, out, progress=False, overwrite=True)
    d = read_series(out + "/series.csv")
    g, rho = cfg.fluid.gravity, cfg.fluid.density
    ts = np.asarray(d["time"]) * math.sqrt(g / H)
    return cfg, s, {p: (ts, np.asarray(d[p]) / (rho * g * H)) for p in SENSORS}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=[0.02, 0.01], sets=True, work="/tmp/mpsjax_lobovsky",
                            out=_common.RESULTS / "dambreak_lobovsky.csv")
    ap.add_argument("--tag", default="", help="a name for the overrides' rows")
    a = ap.parse_args(argv)
    overrides = dict(config.parse_override(s) for s in a.set or [])
    refs = {p: load_ref(f) for p, f in SENSORS.items()}
    ref_m = {p: analysis.impact_metrics(*refs[p]) for p in SENSORS}
    rows, records = [], {}
    for l0 in a.l0:
        cfg, s, rec = run(l0, f"{a.work}/{a.tag or 'default'}_l0_{l0:g}", overrides)
        records[l0] = rec
        for p in SENSORS:
            try:
                m = analysis.impact_metrics(*rec[p])
            except ValueError as e:  # an unstable run that stopped early
                m = {"impact": float("nan"), "peak": float("nan"), "peak_time": float("nan"), "plateau": float("nan")}
                print(f"l0 {l0:g} {p}: {e}", file=sys.stderr)
            r = ref_m[p]
            rows.append({"setting": a.tag or "default", "l0": l0, "sensor": p, "status": s["status"],
                         "impact": round(m["impact"], 4), "impact_exp": round(r["impact"], 4),
                         "impact_err_%": round(100 * (m["impact"] / r["impact"] - 1), 2),
                         "plateau": round(m["plateau"], 4), "plateau_exp": round(r["plateau"], 4),
                         "plateau_err_%": round(100 * (m["plateau"] / r["plateau"] - 1), 1),
                         "peak": round(m["peak"], 3), "peak_exp": round(r["peak"], 3),
                         "peak_time": round(m["peak_time"], 3), "peak_time_exp": round(r["peak_time"], 3),
                         "wall_s": round(s["wall_time_s"], 1)})
            print(rows[-1], flush=True)
    out = pathlib.Path(a.out)
    _common.write_table(rows, out, echo=False)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, p in zip(axes, SENSORS):
        ax.plot(*refs[p], color="0.6", lw=0.6, label="Lobovsky et al. 2014 (peak event 5)")
        for l0, rec in records.items():
            ax.plot(*rec[p], lw=1.0, label=f"mpsjax l0 = {l0:g} m")
        ax.set_ylabel(f"{p}: p / (rho g H)")
        ax.set_ylim(-0.1, 2.0)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("t sqrt(g / H)")
    axes[-1].set_xlim(1.5, 7.0)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
