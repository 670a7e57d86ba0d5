"""The scene jax-sph can run: the Koshizuka & Oka dam break, mpsjax against jax-sph and the experiment.

    python experiments/peers/compare_dambreak.py [--l0 0.0024333] [--precision float64]

Runs configs/dambreak.toml with mpsjax at l0 = L/60 (7,200 fluid particles, the resolution of
jax-sph's accuracy run in experiments/results/peers/jaxsph.csv; dt scaled from 5e-4 s at L/20, so
the CFL number at the front stays near 0.17) to T = t sqrt(2g/L) = 2.55, and reads jax-sph's front
(experiments/results/peers/jaxsph_dambreak_front.csv, made by jaxsph_bench.py in the peer's own
environment).  Both fronts use the same convention: Z = (largest fluid x + dx/2) / L (jax-sph's file
holds x / L, so dx/2 is added here).  Writes experiments/results/peers/dambreak_vs_jaxsph.{csv,md,png}:
Z(T) of both and of the experiment (tests/data/koshizuka_oka_1996_front_pysph.csv), the error at
the experiment's points, and each solver's wall seconds per simulated second at its own time step.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys

import numpy as np

import importlib.util

# experiments/_common.py, the scripts' shared helper: loaded by its path (sys.path stays as it is)
_spec = importlib.util.spec_from_file_location("_common", pathlib.Path(__file__).resolve().parents[1] / "_common.py")
_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_common)

_common.setup()
from mpsjax import config, simulate  # noqa: E402
from mpsjax.io import read_series  # noqa: E402

L = 0.146
DATA = _common.DATA / "koshizuka_oka_1996_front_pysph.csv"
RES = _common.RESULTS / "peers"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=L / 60, precision="float64", out=RES / "dambreak_vs_jaxsph")  # jax-sph ran in float64
    ap.add_argument("--T-end", type=float, default=2.55)
    a = ap.parse_args(argv)
    dt = 5e-4 * a.l0 / 0.0073
    end = a.T_end / np.sqrt(2 * 9.81 / L)
    cfg = config.load(str(_common.CONFIGS / "dambreak.toml"),
                      {"l0": a.l0, "solver.dt": dt, "run.end_time": end, "solver.precision": a.precision,
                       "solver.cg_tol": 1e-8 if a.precision == "float64" else 1e-5,
                       "run.output_interval": max(0.0025, dt), "run.progress": False})
    out = "/tmp/mpsjax_db_vs_jaxsph"
    s = simulate.run(cfg, out, progress=False, overwrite=True)
    d = read_series(os.path.join(out, "series.csv"))
    T_m = np.asarray(d["time"]) * np.sqrt(2 * 9.81 / L)
    Z_m = (np.asarray(d["front_x"]) + a.l0 / 2) / L
    med = (s.get("step_time_s") or {}).get("median") or s["run_time_s"] / max(s["steps"], 1)
    n_m = s["particles"]["fluid"] + s["particles"]["wall"] + s["particles"]["dummy"]
    mps = {"solver": f"mpsjax ({a.precision})", "dx": a.l0, "fluid": s["particles"]["fluid"], "total": n_m, "dt": dt,
           "s_per_step": med, "wall_s_per_sim_s": med / dt, "cg_mean": s["cg_iterations"]["mean"]}
    peers = _common.read_rows(RES / "jaxsph.csv") if (RES / "jaxsph.csv").exists() else []
    quiet = [r for r in peers if r["case"] == "dambreak" and int(r["particles_fluid"]) == mps["fluid"]]
    quiet = min(quiet, key=lambda r: float(r["s_per_step_median"])) if quiet else None
    curves = {f"mpsjax L/{round(L / a.l0)}": (T_m, Z_m)}
    if (RES / "jaxsph_dambreak_front.csv").exists() and quiet is not None:
        f = np.loadtxt([ln for ln in open(RES / "jaxsph_dambreak_front.csv") if ln[:1].isdigit()], delimiter=",")
        curves[f"jax-sph L/{round(L / float(quiet['dx']))}"] = (f[:, 0], f[:, 1] + float(quiet["dx"]) / (2 * L))
    exp = np.loadtxt(DATA, delimiter=",", comments="#", skiprows=3)
    rows = []
    for t_, z_ in exp:
        row = {"T": t_, "Z_exp": z_}
        for name, (T, Z) in curves.items():
            ok = T[0] <= t_ <= T[-1]
            row[name] = float(np.interp(t_, T, Z)) if ok else float("nan")
            row[f"{name} err %"] = 100 * (row[name] / z_ - 1) if ok else float("nan")
        rows.append(row)
    base = pathlib.Path(a.out)
    cost = [mps]
    if quiet is not None:
        cost.append({"solver": "jax-sph 0.1.0 (WCSPH, float64)", "dx": float(quiet["dx"]), "fluid": int(quiet["particles_fluid"]),
                     "total": int(quiet["particles_total"]), "dt": float(quiet["dt"]),
                     "s_per_step": float(quiet["s_per_step_median"]), "wall_s_per_sim_s": float(quiet["wall_s_per_sim_s"]),
                     "cg_mean": float("nan")})
    front = {"T": ("T", ".2f"), "experiment": ("Z_exp", ".3f"),
             **{n: (lambda r, n=n: _common.fmt(r[n], "{:.3f} ") + _common.fmt(r[n + " err %"], "({:+.1f} %)", "")) for n in curves}}
    md = [_common.markdown_table(rows, front), _common.markdown_table(cost, {
        "solver": "solver", "dx, m": ("dx", ".5f"), "particles (fluid)": lambda c: f"{c['total']} ({c['fluid']})",
        "dt, s": ("dt", ".3g"), "s/step (median)": ("s_per_step", ".3g"), "wall s per simulated s": ("wall_s_per_sim_s", ".4g")})]
    if len(cost) == 2:
        md.append(f"mpsjax needs {cost[1]['wall_s_per_sim_s'] / cost[0]['wall_s_per_sim_s']:.1f} times fewer wall seconds "
                  "per simulated second (each at the time step its own stability needs).")
    text = "\n\n".join(md)
    base.parent.mkdir(parents=True, exist_ok=True)
    _common.write_csv(rows, str(base) + ".csv")
    pathlib.Path(str(base) + ".md").write_text(text + "\n")
    print(text)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(exp[:, 0], exp[:, 1], "ks", label="Koshizuka & Oka 1996 (experiment)")
    for name, (T, Z) in curves.items():
        ax.plot(T, Z, label=name)
    ax.set_xlabel("T = t sqrt(2g/L)")
    ax.set_ylabel("Z = (x_front + dx/2) / L")
    ax.set_xlim(0, a.T_end)
    ax.legend()
    ax.set_title("Dam break front, 7,200 fluid particles", fontsize=10)
    fig.tight_layout()
    fig.savefig(str(base) + ".png", dpi=120)
    print(f"written {base}.csv/.md/.png", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
