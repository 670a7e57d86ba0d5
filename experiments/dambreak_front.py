"""Dam-break surge front against Koshizuka & Oka (1996) and Martin & Moyce (1952).

    python experiments/dambreak_front.py [--l0 0.0073 0.00365] [--end-time 0.25] [--work /tmp/mpsjax_db]
                                         [--out experiments/results/dambreak_front.csv]

Runs configs/dambreak.toml at each l0 (dt scaled to keep CFL at the 2.5 m/s front near 0.17),
and tabulates the front Z = (x_front + l0/2) / L at the measured times T = t sqrt(2 g / L) of both
experiments (Martin & Moyce's column has the same aspect ratio 2, so Z(T) is the same curve in
Froude scaling).  Writes a CSV, a Markdown table and a PNG.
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


def load_ref(name):
    return np.loadtxt(_common.DATA / name, delimiter=",", comments="#", skiprows=3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=[0.0073], end_time=0.25, precision="float64", work="/tmp/mpsjax_db",
                            out=_common.RESULTS / "dambreak_front.csv")
    a = ap.parse_args(argv)
    L = 0.146
    refs = {"Koshizuka & Oka 1996": load_ref("koshizuka_oka_1996_front_pysph.csv"),
            "Martin & Moyce 1952": load_ref("martin_moyce_1952_table2_surge_n2_ocellaris.csv")}
    rows, curves = [], {}
    for l0 in a.l0:
        dt = 5e-4 * l0 / 0.0073
        cfg = config.load(str(_common.CONFIGS / "dambreak.toml"),
                          {"l0": l0, "solver.dt": dt, "run.end_time": a.end_time, "solver.precision": a.precision,
                           "run.output_interval": max(0.0025, dt)})
        out = os.path.join(a.work, f"l0_{l0:g}")
        s = simulate.run(cfg, out, progress=False, overwrite=True)
        d = read_series(os.path.join(out, "series.csv"))
        T = np.array(d["time"]) * np.sqrt(2 * 9.81 / L)
        Z = (np.array(d["front_x"]) + l0 / 2) / L
        curves[l0] = (T, Z, s)
        for name, ref in refs.items():
            for t_, z_ in ref:
                if 0 < t_ <= T[-1] and t_ <= 3.0:
                    zs = float(np.interp(t_, T, Z))
                    rows.append({"l0": l0, "reference": name, "T": t_, "Z_exp": z_, "Z_sim": zs,
                                 "err_pct": 100 * (zs / z_ - 1), "status": s["status"],
                                 "run_s": s["run_time_s"], "cg_mean": s["cg_iterations"]["mean"]})
    _common.write_table(rows, a.out, {"l0": ("l0", "g"), "reference": "reference", "T": ("T", ".2f"),
                                      "Z exp": ("Z_exp", ".3f"), "Z mpsjax": ("Z_sim", ".3f"),
                                      "error": ("err_pct", "{:+.1f} %")})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, ref in refs.items():
        ax.plot(ref[:, 0], ref[:, 1], "o", label=name)
    for l0, (T, Z, s) in curves.items():
        ax.plot(T, Z, "-", label=f"mpsjax l0 = {l0:g} ({s['particles']['fluid']} fluid particles)")
    ax.set_xlabel("T = t sqrt(2g/L)")
    ax.set_ylabel("Z = x_front / L")
    ax.set_xlim(0, 3.2)
    ax.set_ylim(1, 4)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(pathlib.Path(a.out).with_suffix(".png"), dpi=120)


if __name__ == "__main__":
    sys.exit(main())
