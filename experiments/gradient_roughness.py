"""What makes a design objective rough at the design step: the exact (forward-mode) derivative
against central differences at steps of 0.1 to 2 mm of baffle height (or 0.006-0.12 degrees of
roll amplitude: 0.1-2 % of 2-8 degrees), with one piece of the solver changed at a time.

Scenes (SCENES, overrides of configs/study_case2.toml at l0 = 0.02, float64):
* ``issue``: issue 26's command: 0.05 s of settling, 0.25 s of the 8-degree roll from an
  impulsive start, dt 5e-4, baffle at 0.15 m;
* ``ramp``: the first impacts after a smooth start: 0.5 s of settling as shipped, the roll ramped
  up over 0.5 s, 1.5 s, dt 1e-3;
* ``ramp_amplitude``: the same with the 4-degree roll's amplitude as the design variable (it
  enters after settling); ``ramp_amplitude_nosettle``: without the settling.

Each SCENE:VARIANT runs one batch of values x0 + k * spacing (``--ks``) and one forward-mode run
at x0, stored under --work (an npz of the per-step probes and wall forces and the tangents), and
every objective of OBJECTIVES is evaluated on it (adding one reruns nothing).  Per row:
* AD: the exact derivative at x0 (jvp of the objective on the stored tangents);
* FD k: the central difference at k spacings;
* rough: the rms residual of J about its least-squares line over the ladder (a smooth objective
  has residuals of order curvature x step^2; a rough one, of order its jitter);
* linear until: (peak:P1 rows) how long the per-step P1 of the member one spacing up follows the
  tangent's prediction (within 10 % or 1 Pa), s after t = 0;
* agree: every FD within 20 % of AD.

    python experiments/gradient_roughness.py --out experiments/results/gradient_roughness
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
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
H0 = 0.15
# The scenes, as overrides of --config.  'issue': issue 26's command (0.25 s of the roll from an
# impulsive start after 0.05 s of settling, float64, the config's dt 5e-4); 'ramp': the first
# impacts after a smooth start (settling as shipped, the roll ramped up over 0.5 s, 1.5 s, dt 1e-3
# as the design search's l0 = 0.02 level).
SCENES = {
    "issue": {"baffles.0.height": H0, "l0": 0.02, "run.settle_time": 0.05, "run.end_time": 0.25,
              "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False},
    "ramp": {"baffles.0.height": H0, "l0": 0.02, "baffles.0.thickness": 0.02, "solver.dt": 1e-3,
             "run.end_time": 1.5, "run.peak_after": 0.2, "motion.ramp_time": 0.5,
             "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False},
    # the same first impacts, the design variable the roll amplitude (it enters after settling)
    "ramp_amplitude": {"baffles.0.height": H0, "l0": 0.02, "baffles.0.thickness": 0.02, "solver.dt": 1e-3,
                       "run.end_time": 1.5, "run.peak_after": 0.2, "motion.ramp_time": 0.5,
                       "motion.roll_amplitude": 4.0, "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False},
    # as ramp_amplitude without the relaxed start (forward-mode tangents of a motion parameter are
    # NaN when run.settle_time > 0: a bug found here, docs/limitations.md)
    "ramp_amplitude_nosettle": {"baffles.0.height": H0, "l0": 0.02, "baffles.0.thickness": 0.02, "solver.dt": 1e-3,
                                "run.end_time": 1.5, "run.peak_after": 0.2, "motion.ramp_time": 0.5, "run.settle_time": 0.0,
                                "motion.roll_amplitude": 4.0, "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False},
}
# Each scene's design variable and the ladder's spacing (config units): 0.1 % of a design range
# (baffle height 0.10-0.30 m: 2e-4 m would be 0.1 %; the default 1e-4 m keeps issue 26's 0.1 mm
# step; roll amplitude 2-8 degrees: 0.006 degrees).
SCENE_KEY = {"issue": ("baffles.0.height", None), "ramp": ("baffles.0.height", None),
             "ramp_amplitude": ("motion.roll_amplitude", 0.006), "ramp_amplitude_nosettle": ("motion.roll_amplitude", 0.006)}
# One change at a time from the study form (configs/study_case2.toml as shipped).
VARIANTS = {
    "study": {},
    "no_collision": {"solver.collision": False},
    "no_clamp": {"solver.clamp_negative": False},
    "no_shifting": {"solver.shifting": 0.0},
    "dpc": {"solver.collision_model": "dpc"},
    "ramp_0.5": {"motion.ramp_time": 0.5},
    "no_switches": {"solver.collision": False, "solver.clamp_negative": False, "solver.density_source": "full"},
    "default_form": {"solver.gradient": "diff", "solver.gradient_correction": True,
                     "solver.wall_pressure_in_gradient": "excluded", "solver.collision_model": "dpc"},
}
TAU = objectives.DEFAULT_TEMPERATURE  # 50 Pa
# Objectives evaluated on every batch (from the stored per-step records: adding one reruns nothing).
# (spec, temperature Pa, output interval s or None for the config's)
OBJECTIVES = (("peak:P1", TAU, None), ("peak:P2", TAU, None), ("peak:P1", 500.0, None), ("peak:P2", 500.0, None),
              ("peak:P1", TAU, 0.05), ("peak:P2", TAU, 0.05), ("mean:P1", TAU, None), ("mean:P2", TAU, None),
              ("force:left", TAU, None))
DEFAULT_RUNS = {"issue": ("study", "no_collision", "no_clamp", "no_shifting", "no_switches", "dpc", "ramp_0.5", "default_form"),
                "ramp": ("study",), "ramp_amplitude": ("study",), "ramp_amplitude_nosettle": ("study",)}


def simulate_batch(cfg, key, ks, spacing, path):
    """Run the ladder h0 + ks * spacing (one batch) and forward mode at h0; store the per-step
    probes and wall forces (M, S, P), (M, S, 2) and the tangents at h0 (S, P), (S, 2) in ``path``."""
    prob, design = problem.build(cfg), Design.of(cfg, [key])
    h0 = design.params(prob.params)[1][0, 0]
    t0 = time.perf_counter()
    vals = h0 + np.asarray(ks) * spacing
    run = gradients.design_run(prob, design.params(prob.params, vals[:, None])[0], progress=False)
    ad = gradients.design_run(prob, design.params(prob.params, np.array([[h0]]))[0],
                              tangents=design.directions(prob.params, 1), progress=False)
    np.savez(path, heights=vals, probes=np.asarray(run.steps["probes"]), wall_force=np.asarray(run.steps["wall_force"]),
             probes0=np.asarray(ad.steps["probes"][0]), wall_force0=np.asarray(ad.steps["wall_force"][0]),
             dprobes=np.asarray(ad.tangents["probes"][0, 0]), dwall_force=np.asarray(ad.tangents["wall_force"][0, 0]),
             status=np.array(list(run.status) + list(ad.status)), wall_s=time.perf_counter() - t0)


def measure(cfg, ks, spacing, data, spec, temperature, interval):
    """One objective's row from a stored batch: J on the ladder, AD at h0 (jvp of the objective on
    the stored tangents), FD at every symmetric step, the rms residual about the least-squares line."""
    if interval is not None:
        cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, output_interval=interval))
    obj = objectives.parse(cfg, spec, temperature=temperature)
    f = lambda p, w: objectives.evaluate(obj, cfg, jnp.asarray(p), jnp.asarray(w))  # noqa: E731
    J = np.array([float(f(p, w)) for p, w in zip(data["probes"], data["wall_force"])])
    _, g = jax.jvp(f, (jnp.asarray(data["probes0"]), jnp.asarray(data["wall_force0"])),
                   (jnp.asarray(data["dprobes"]), jnp.asarray(data["dwall_force"])))
    ks = list(ks)
    vals = data["heights"]
    h0 = vals[ks.index(0)]
    row = {"objective": spec, "temperature_Pa": temperature, "interval_s": interval or cfg.run.output_interval,
           "J0_Pa": float(J[ks.index(0)]), "ad_Pa_per_m": float(g)}
    A = np.vstack([np.ones_like(vals), vals - h0]).T
    coef, *_ = np.linalg.lstsq(A, J, rcond=None)
    row["rough_Pa"] = float(np.sqrt(np.mean((J - A @ coef) ** 2)))
    row["range_Pa"] = float(J.max() - J.min())
    fds = {}
    for k in sorted(k for k in ks if k > 0 and -k in ks):
        s = k * spacing
        fds[s] = (J[ks.index(k)] - J[ks.index(-k)]) / (2 * s)
        row[f"fd_{k}"] = float(fds[s])  # the step k * spacing
        row[f"gap_{k}"] = float(abs(fds[s] - row["ad_Pa_per_m"]) / max(abs(fds[s]), 1e-30))
    row["agree"] = bool(all(abs(d - row["ad_Pa_per_m"]) <= 0.2 * abs(d) for d in fds.values()))
    # how long the per-step P1 of the member one step up follows the tangent's prediction
    # (|dP - tangent * step| <= max(10 %, 1 Pa)): the linear horizon at that step, s after t = 0
    dP = data["probes"][ks.index(1), :, 0] - data["probes"][ks.index(0), :, 0] if 1 in ks else None
    if dP is not None and spec == "peak:P1" and interval is None and temperature == TAU:
        lin = data["dprobes"][:, 0] * spacing
        off = np.nonzero(~(np.abs(dP - lin) <= np.maximum(0.1 * np.abs(lin), 1.0)))[0]
        row["linear_until_s"] = float(off[0] * cfg.solver.dt) if off.size else float(len(dP) * cfg.solver.dt)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(_common.CONFIGS / "study_case2.toml"))
    ap.add_argument("--out", default=str(_common.RESULTS / "gradient_roughness"))
    ap.add_argument("--work", default="runs/gradient_roughness", help="per-run batch records (npz)")
    ap.add_argument("--runs", nargs="*", default=None,
                    help="SCENE:VARIANT pairs to run or read (default: " +
                         " ".join(f"{s}:{v}" for s, vs in DEFAULT_RUNS.items() for v in vs) + ")")
    ap.add_argument("--ks", default="-20,-10,-5,-2,-1,0,1,2,5,10,20", help="ladder offsets, in --spacing")
    ap.add_argument("--spacing", type=float, default=1e-4, help="ladder spacing, m")
    ap.add_argument("--fresh", action="store_true", help="rerun batches that are stored")
    a = ap.parse_args(argv)
    ks = [int(v) for v in a.ks.split(",")]
    if 0 not in ks:
        raise SystemExit("--ks must hold 0 (the point of the exact derivative)")
    pairs = a.runs or [f"{s}:{v}" for s, vs in DEFAULT_RUNS.items() for v in vs]
    work = pathlib.Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for pair in pairs:
        scene, _, variant = pair.partition(":")
        if scene not in SCENES or variant not in VARIANTS:
            raise SystemExit(f"--runs {pair!r}: scene one of {list(SCENES)}, variant one of {list(VARIANTS)}")
        cfg = config.load(a.config, {**SCENES[scene], **VARIANTS[variant]})
        key, spacing = SCENE_KEY[scene]
        spacing = spacing or a.spacing
        path = work / f"{scene}_{variant}_{spacing:g}_{'_'.join(map(str, ks))}.npz"
        if a.fresh or not path.exists():
            simulate_batch(cfg, key, ks, spacing, path)
        data = np.load(path)
        status = ",".join(sorted(set(str(s) for s in data["status"])))
        for spec, tau, interval in OBJECTIVES:
            row = {"scene": scene, "variant": variant, "param": key, "status": status,
                   "wall_s": round(float(data["wall_s"]), 1), **measure(cfg, ks, spacing, data, spec, tau, interval)}
            rows.append(row)
        print(f"{pair}: done ({float(data['wall_s']):.0f} s)", file=sys.stderr)
    fd_cols = [c for c in rows[0] if c.startswith("fd_")]
    _common.write_table(rows, os.path.join(a.out, "gradient_roughness"), {
        "scene": ("scene", None), "variant": ("variant", None), "objective": ("objective", None),
        "tau (Pa)": ("temperature_Pa", "g"), "means (s)": ("interval_s", "g"),
        "J(h0)": ("J0_Pa", ".1f"), "AD (/m)": ("ad_Pa_per_m", ".3g"),
        **{f"FD {c[3:]}s": (c, ".3g") for c in fd_cols}, "rough": ("rough_Pa", ".3g"), "linear until (s)": ("linear_until_s", ".4g"),
        "agree": ("agree", None), "status": ("status", None)},
        title=f"Ladder h0 + k x spacing, k in {ks}: baffle height h0 = {H0} m, spacing {a.spacing:g} m; roll amplitude 4 deg, "
              f"spacing {SCENE_KEY['ramp_amplitude'][1]:g} deg (0.1 % of 2-8 deg); J in Pa (force: N/m), derivatives per config unit (m; "
              "degree for motion.roll_amplitude); FD ks: central difference at k ladder spacings; rough = rms residual of J about its line over the ladder; agree = every FD within 20 % of AD "
              "(python experiments/gradient_roughness.py)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
