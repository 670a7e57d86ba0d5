"""Where design gradients stop being trustworthy: forward-mode AD against central finite
differences of the smooth peak of P1 with respect to baffle height (or any traced --param), as
the horizon grows and as the smoothing temperature changes.

One forward-mode run (the tangent pushed through every step) and one two-member run (h - dh,
h + dh) to the longest horizon give every shorter horizon too: the objective over a horizon T is
the smooth peak over [run.peak_after, T] of the same trajectory.  Writes
``gradient_horizon.csv`` (horizon, temperature, value, AD, FD for each dh, relative gaps) and
``gradient_horizon.png`` under --out, and prints the table.

    python experiments/gradient_horizon.py --max-horizon 10 --out experiments/results/gradient_horizon
    python experiments/gradient_horizon.py --param motion.roll_amplitude --value 4 --ramp-time 0.5 \
        --settle-time 0.5 --peak-after 0.2 --max-horizon 1.5 --horizons 0.5,0.75,1,1.25,1.5 \
        --temperatures 50,500 --dh 0.006,0.03,0.06 --out experiments/results/gradient_horizon_amplitude
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import _common

_common.setup()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mpsjax import config, gradients, objectives, problem  # noqa: E402
from mpsjax.design import Design  # noqa: E402

KEY = "baffles.0.height"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(_common.CONFIGS / "study_case2.toml"))
    _common.add_common_args(ap, l0=0.02, out=_common.RESULTS / "gradient_horizon")
    ap.add_argument("--max-horizon", type=float, default=10.0)
    ap.add_argument("--horizons", default="0.15,0.25,0.5,1,2,5,10")
    ap.add_argument("--temperatures", default="10,50,250")
    ap.add_argument("--dh", default="1e-7,1e-5,1e-3")
    ap.add_argument("--roll", type=float, default=2.0, help="roll amplitude, degrees")
    ap.add_argument("--ramp-time", type=float, default=0.0, help="motion.ramp_time, s (0: impulsive start)")
    ap.add_argument("--settle-time", type=float, default=0.05, help="run.settle_time, s")
    ap.add_argument("--peak-after", type=float, default=0.02, help="start of every horizon's window, s")
    ap.add_argument("--objective", default="peak:P1", help="peak:NAME or mean:NAME (the window ends at the horizon)")
    ap.add_argument("--param", default=KEY, help="the design variable (a traced key, e.g. motion.roll_amplitude)")
    ap.add_argument("--value", type=float, default=0.15, help="its value h0 (config units)")
    a = ap.parse_args(argv)
    T = a.max_horizon
    cfg = config.load(a.config, {"l0": a.l0, "baffles.0.thickness": max(0.014, a.l0), "baffles.0.height": 0.15,
                                 "solver.dt": 1e-3 if a.l0 >= 0.015 else 5e-4, "run.end_time": T, "run.settle_time": a.settle_time,
                                 "run.output_interval": 0.01, "run.peak_after": a.peak_after, "motion.roll_amplitude": a.roll,
                                 "motion.ramp_time": a.ramp_time,
                                 "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False, a.param: a.value})
    horizons = [h for h in (float(v) for v in a.horizons.split(",")) if h <= T + 1e-9]
    temps = [float(v) for v in a.temperatures.split(",")]
    dhs = [float(v) for v in a.dh.split(",")]
    t0 = time.perf_counter()
    prob, design = problem.build(cfg), Design.of(cfg, [a.param])
    base, _ = design.params(prob.params)
    ad = gradients.design_run(prob, base, tangents=design.directions(prob.params, 1), progress=False)
    h0 = a.value
    vals = [v for dh in dhs for v in (h0 - dh, h0 + dh)]
    fd = gradients.design_run(prob, design.params(prob.params, np.array(vals)[:, None])[0], progress=False)
    wall = time.perf_counter() - t0
    dt = cfg.solver.dt
    rows = []
    for H in horizons:
        n = int(round(H / dt))
        for tau in temps:
            obj = objectives.parse(cfg, a.objective, window=(cfg.run.peak_after, H), temperature=tau)
            f = lambda p, w: objectives.evaluate(obj, cfg, p[:n], w[:n])  # noqa: E731
            pr, wf = ad.steps["probes"][0], ad.steps["wall_force"][0]
            val, g = jax.jvp(f, (jnp.asarray(pr), jnp.asarray(wf)),
                             (jnp.asarray(ad.tangents["probes"][0, 0]), jnp.asarray(ad.tangents["wall_force"][0, 0])))
            row = {"horizon_s": H, "temperature_Pa": tau, "value_Pa": float(val), "ad_Pa_per_m": float(g),
                   "ok": all(s == "ok" for s in fd.status) and ad.status[0] == "ok"}
            for k, dh in enumerate(dhs):
                jm = float(f(fd.steps["probes"][2 * k], fd.steps["wall_force"][2 * k]))
                jp = float(f(fd.steps["probes"][2 * k + 1], fd.steps["wall_force"][2 * k + 1]))
                d = (jp - jm) / (2 * dh)
                row[f"fd_{dh:g}"] = d
                row[f"gap_{dh:g}"] = abs(float(g) - d) / max(abs(d), 1e-30)
            rows.append(row)
    _common.write_table(rows, [os.path.join(a.out, "gradient_horizon.csv")], {
        "horizon (s)": ("horizon_s", "g"), "tau (Pa)": ("temperature_Pa", "g"), "J (Pa)": ("value_Pa", ".1f"),
        "AD (Pa per unit of --param)": ("ad_Pa_per_m", ".4g"), **{f"FD dh={dh:g}": (f"fd_{dh:g}", ".4g") for dh in dhs},
        **{f"gap dh={dh:g}": (f"gap_{dh:g}", ".2g") for dh in dhs}},
        title=f"l0 = {a.l0}, roll {a.roll} deg, ramp {a.ramp_time:g} s, settling {a.settle_time:g} s, {a.objective} over [{a.peak_after:g} s, horizon], {a.param} = {a.value:g}; runs took {wall:.0f} s")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(temps), figsize=(4 * len(temps), 3.6), squeeze=False, sharey=True)
    for ax, tau in zip(axes[0], temps):
        rr = [r for r in rows if r["temperature_Pa"] == tau]
        Hs = [r["horizon_s"] for r in rr]
        for dh in dhs:
            ax.loglog(Hs, [max(r[f"gap_{dh:g}"], 1e-12) for r in rr], "o-", label=f"dh = {dh:g} m")
        ax.axhline(0.05, color="gray", ls="--", lw=0.8)
        ax.set_title(f"tau = {tau:g} Pa", fontsize=9)
        ax.set_xlabel("horizon (s)")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("|AD - FD| / |FD|")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "gradient_horizon.png"), dpi=130)
    return 0


if __name__ == "__main__":
    sys.exit(main())
