"""Adaptive time steps and float32 on the study's cases: does a run with solver.dt_control = 'cfl'
(or in float32) reproduce the fixed-step float64 run's peaks, and how much wall time does it save?

    python experiments/time_step.py [--cases 1 2 3 4] [--l0 0.02] [--end-time 10] [--only f64 f32 ...]
                                    [--out experiments/results/time_step_l0_0.02.csv]

Runs configs/study_case<N>.toml as bundled (the study's form, its Lee collision, 0.5 s relaxed
start, 5 ms rows) at --l0 for --end-time s, once per variant (VARIANTS below):

- ``f64``: float64 at the config's fixed dt = 5e-4 s (the reference every other row is compared with);
- ``f64_seed1``: the reference with run.seed = 1 (its lattice jittered by 1e-3 l0): a second
  realisation, whose difference from f64 is the yardstick the other rows' differences are read
  against (a difference inside it is not one that the run can show);
- ``f32``: float32 at the same dt (cg_tol 1e-6: float32 cannot reach 1e-8): the cost of precision alone;
- ``f64_seed2``: a third float64 realisation (run.seed = 2; in the reference mean where it ran):
  is two realisations' difference the scatter of a realisation?
- ``f32_seed1``: f32 with run.seed = 1, float32's own second realisation (is f32's difference
  from the reference a bias, or float32's scatter?);
- ``f64_tol1e-6``: float64 at f32's CG tolerance, 1e-6: the tolerance's part of f32's difference;
- ``mixed``, ``mixed_seed1``: solver.precision = 'mixed' (positions, velocities, pressure and the
  clock in float64; the pair work and the CG in float32, at f32's tolerance), two realisations;
- ``f64_cfl1.25e-3``: float64, dt_control = 'cfl', steps of 1.25e-3 s split into up to 3 substeps
  (down to 4.2e-4 s) at cfl_target 0.2: the cost of the adaptive step alone;
- ``f32_cfl1.25e-3``, ``f32_cfl2.5e-3`` (up to 5 substeps, down to 5e-4 s; solver.substep_gamma
  'constant', as it was run): both together;
- ``f32_cfl1.25e-3_t0.05``: as f32_cfl1.25e-3 at cfl_target 0.05 (splits from 0.8 m/s at l0 = 0.02)
  with solver.substep_gamma = 'constant' (gamma in every substep), and ``..._sg`` with 'scaled'
  (gamma / k^2 in a step split k ways: the default).  The rows without a split are the same
  under either.

The record step stays a divisor of the configs' 5 ms rows (4 or 2 steps a row), so every variant's
rows are the same 5 ms box filter.  Per run: status; simulated time; the reported peaks of P1 and
P2 (summary.json, t >= 0.1 s) and the cycle-peak means (mpsjax.objectives "cyclepeak:P1", the
design objective), each also as % from its case's reference, the mean of its float64
realisations (f64, f64_seed1 and f64_seed2 where it ran), with their spread beside it (:func:`compare`); summary.json's time_step (mean
and smallest substep, the fraction of steps split); worst CFL; wall time and wall s per simulated
s (other runs were on the machine unless the table says otherwise: ratios between rows of one
table are what to read, and only where the rows ran side by side under the same load).

``--cached`` runs nothing and writes the table of the rows already cached.  ``--overhead`` times only the substep loop's own cost (still water where nothing splits, against
the fixed step; :func:`overhead`).

Each run's row is cached beside its run folder under --work (--fresh reruns); the CSV and its
Markdown twin hold every cached row of the chosen cases and l0.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import config  # noqa: E402

F32 = {"solver.precision": "float32", "solver.cg_tol": 1e-6}
F64 = {"solver.precision": "float64", "solver.cg_tol": 1e-8}  # the package default tolerance (study_case1 ships 1e-5, for float32)
VARIANTS = {
    "f64": ("float64, fixed dt 5e-4 (the reference)", {**F64, "solver.dt": 5e-4}),
    "f64_seed1": ("float64, fixed dt 5e-4, run.seed 1 (a second realisation of the reference: its spread)",
                  {**F64, "solver.dt": 5e-4, "run.seed": 1}),
    "f64_seed2": ("float64, fixed dt 5e-4, run.seed 2 (a third realisation)",
                  {**F64, "solver.dt": 5e-4, "run.seed": 2}),
    "f32": ("float32, fixed dt 5e-4", {**F32, "solver.dt": 5e-4}),
    "f32_seed1": ("float32, fixed dt 5e-4, run.seed 1 (float32's own second realisation)",
                  {**F32, "solver.dt": 5e-4, "run.seed": 1}),
    "f64_tol1e-6": ("float64, fixed dt 5e-4, cg_tol 1e-6 (float32's tolerance in float64)",
                    {**F64, "solver.cg_tol": 1e-6, "solver.dt": 5e-4}),
    "mixed": ("mixed precision (float64 state, float32 pair work and CG at cg_tol 1e-6), fixed dt 5e-4",
              {"solver.precision": "mixed", "solver.cg_tol": 1e-6, "solver.dt": 5e-4}),
    "mixed_seed1": ("mixed precision, fixed dt 5e-4, run.seed 1", {"solver.precision": "mixed", "solver.cg_tol": 1e-6,
                                                                  "solver.dt": 5e-4, "run.seed": 1}),
    "f64_cfl1.25e-3": ("float64, cfl control: steps of 1.25e-3 in up to 3 substeps, cfl_target 0.2",
                       {**F64, "solver.dt": 1.25e-3, "solver.dt_control": "cfl",
                        "solver.max_substeps": 3, "solver.cfl_target": 0.2}),
    "f32_cfl1.25e-3": ("float32, cfl control: steps of 1.25e-3 in up to 3 substeps, cfl_target 0.2",
                       {**F32, "solver.dt": 1.25e-3, "solver.dt_control": "cfl", "solver.max_substeps": 3,
                        "solver.cfl_target": 0.2}),
    "f32_cfl1.25e-3_t0.05": ("float32, cfl control: steps of 1.25e-3 in up to 3 substeps, cfl_target 0.05, gamma constant",
                             {**F32, "solver.dt": 1.25e-3, "solver.dt_control": "cfl", "solver.max_substeps": 3,
                              "solver.cfl_target": 0.05, "solver.substep_gamma": "constant"}),
    "f32_cfl1.25e-3_t0.05_sg": ("float32, cfl control: steps of 1.25e-3 in up to 3 substeps, cfl_target 0.05, gamma / k^2",
                                {**F32, "solver.dt": 1.25e-3, "solver.dt_control": "cfl", "solver.max_substeps": 3,
                                 "solver.cfl_target": 0.05, "solver.substep_gamma": "scaled"}),
    "f32_cfl2.5e-3": ("float32, cfl control: steps of 2.5e-3 in up to 5 substeps, cfl_target 0.2, gamma constant",
                      {**F32, "solver.dt": 2.5e-3, "solver.dt_control": "cfl", "solver.max_substeps": 5,
                       "solver.cfl_target": 0.2, "solver.substep_gamma": "constant"}),
}


ROW_KEYS = ("status", "simulated_s", "message", "peak_P1_Pa", "cyclepeak_P1_Pa", "peak_P2_Pa", "cyclepeak_P2_Pa",
            "mean_substep_s", "min_substep_s", "split_fraction", "worst_cfl", "cg_mean", "wall_s", "wall_per_sim_s")


def measure(cfg, out: str, s: dict) -> dict:
    """The row of one finished (or stopped) run in out (without the comparison columns)."""
    ts = s.get("time_step") or {}
    _, cp, msgs = _common.cyclepeak_fields(cfg, out, s["status"])
    row = {"status": s["status"], "simulated_s": round(float(s["simulated_time"]), 3),
           "message": "; ".join(([s["message"]] if s["status"] != "ok" else []) + msgs)}
    for name in ("P1", "P2"):
        row[f"peak_{name}_Pa"] = None if s["peaks"].get(name) is None else round(s["peaks"][name], 1)
        row[f"cyclepeak_{name}_Pa"] = cp[f"cyclepeak_{name}_Pa"]
    row.update({"mean_substep_s": ts.get("mean_substep"), "min_substep_s": ts.get("min_substep"),
                "split_fraction": None if ts.get("split_fraction") is None else round(ts["split_fraction"], 4),
                "worst_cfl": round(s["worst_cfl"], 3), "cg_mean": round(s["cg_iterations"]["mean"], 1),
                "wall_s": round(s["wall_time_s"], 1),
                "wall_per_sim_s": round(s["wall_time_s"] / max(float(s["simulated_time"]), 1e-9), 1)})
    return row


REALISATIONS = ("f64", "f64_seed1", "f64_seed2")  # the float64 runs at dt = 5e-4 whose mean is the reference


def compare(rows: list[dict]) -> list[dict]:
    """Each row with its peaks' and cycle-peak means' % from the reference of its case, the mean
    of its float64 realisations (REALISATIONS that ran; f64 alone where no second one did,
    the float32 run at Δt = 5e-4 where no float64 run was made; column ``reference``),
    with the realisations' own spread beside it (``spread_*_%``, their largest minus their
    smallest over their mean: a difference of that size is not one the runs can show), and its
    wall time against the f64 row's."""
    keys = ("peak_P1_Pa", "peak_P2_Pa", "cyclepeak_P1_Pa", "cyclepeak_P2_Pa")
    num = lambda v: None if v in (None, "") else float(v)  # noqa: E731
    refs = {}
    for case in {r["case"] for r in rows}:
        real = [r for r in rows if r["case"] == case and r["variant"] in REALISATIONS and r["status"] == "ok"]
        real = real or [r for r in rows if r["case"] == case and r["variant"] == "f32" and r["status"] == "ok"]
        if real:
            vals = {k: [num(r.get(k)) for r in real if num(r.get(k)) is not None] for k in keys}
            refs[case] = ({k: float(np.mean(v)) if v else None for k, v in vals.items()},
                          {k: 100 * (max(v) - min(v)) / np.mean(v) if len(v) >= 2 else None for k, v in vals.items()},
                          next((r for r in real if r["variant"] == "f64"), None))
    out = []
    for r in rows:
        r = dict(r)
        mean, spread, f64 = refs.get(r["case"], ({}, {}, None))
        names = [x["variant"] for x in rows if x["case"] == r["case"] and x["variant"] in REALISATIONS and x["status"] == "ok"]
        r["reference"] = (" + ".join(names) if len(names) >= 2 else "f64" if f64 else "f32" if mean else None)
        for k in keys:
            a, b = num(r.get(k)), mean.get(k)
            name = k.removesuffix("_Pa")
            r[name + "_vs_ref_%"] = None if a is None or not b else round(100 * (a / b - 1), 2)
            r["spread_" + name + "_%"] = None if spread.get(k) is None else round(spread[k], 2)
        r["wall_vs_f64"] = None if not f64 or r["status"] != "ok" else round(float(r["wall_s"]) / float(f64["wall_s"]), 3)
        out.append(r)
    return out


def overhead(rounds: int, steps: int, out) -> int:
    """The cost of the substep loop itself: ms per step of still water (configs/hydrostatic.toml,
    l0 = 0.01, float32, multigrid, dt 1e-3) under the fixed step and under dt_control = 'cfl' where
    nothing splits (k = 1 every step), from the same warmed state, in interleaved rounds."""
    from mpsjax import bench

    base = config.load("hydrostatic", {"solver.precision": "float32", "solver.cg_tol": 1e-5})
    ws = {name: bench.warmed(base.with_overrides(ov), 0.05, steps) for name, ov in
          (("fixed", {}), ("cfl, no split", {"solver.dt_control": "cfl"}))}
    times = {name: [] for name in ws}
    for w in ws.values():
        bench.timed_chunk(w)
    for _ in range(rounds):
        for name, w in ws.items():
            t, obs = bench.timed_chunk(w)
            assert int(np.max(obs["substeps"])) == 1
            times[name].append(1e3 * t)
    rows = [{"control": n, "ms_per_step_median": round(float(np.median(v)), 2), "ms_per_step_min": round(float(np.min(v)), 2),
             "rounds": rounds, "steps": steps} for n, v in times.items()]
    ratio = rows[1]["ms_per_step_median"] / rows[0]["ms_per_step_median"]
    _common.write_table(rows, out, title=f"The substep loop's cost (still water, l0 = 0.01, float32, 4,492 particles): "
                                         f"cfl control without a split / fixed = {ratio:.3f} (medians).  Command: "
                                         f"python experiments/time_step.py --overhead")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--overhead", action="store_true", help="time only the substep loop's cost (see overhead())")
    ap.add_argument("--cached", action="store_true", help="run nothing: write the table of the cached rows only")
    _common.add_common_args(ap, l0=0.02, end_time=10.0, only=VARIANTS, work="/tmp/mpsjax_time_step", fresh=True)
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2, 3, 4], choices=(1, 2, 3, 4), help="study cases")
    ap.add_argument("--out", default=None, help="CSV (default experiments/results/time_step_l0<L0>.csv)")
    a = ap.parse_args(argv)
    if a.overhead:
        return overhead(7, 50, a.out or _common.RESULTS / "time_step_overhead.csv")
    out_csv = a.out or _common.RESULTS / f"time_step_l0_{a.l0:g}.csv"
    # a row neither run now nor cached under --work (another machine's run) is read back from the
    # CSV this script wrote before, so that running one variant keeps the table's other rows
    before = {(str(r["case"]), r["variant"]): r for r in (_common.read_rows(out_csv) if pathlib.Path(out_csv).exists() else [])
              if float(r["l0"]) == a.l0 and float(r["end_time"]) == a.end_time}
    rows = []
    for case in a.cases:
        for name, (label, ov) in VARIANTS.items():
            over = {"l0": a.l0, "run.end_time": a.end_time, "run.progress": False, "run.snapshot_times": [], **ov}
            out = os.path.join(a.work, f"case{case}_{name}_l0{a.l0:g}_T{a.end_time:g}")
            head = {"case": case, "variant": name, "label": label, "l0": a.l0, "end_time": a.end_time}
            row = _common.variant_row(pathlib.Path(out, "time_step.json"), not a.cached and (not a.only or name in a.only),
                                      _common.CONFIGS / f"study_case{case}.toml", over, head, out, measure, fresh=a.fresh)
            if row is None and (str(case), name) in before:
                row = {**{k: v for k, v in before[(str(case), name)].items() if k in ROW_KEYS}, **head}
            if row is not None:
                row["label"] = label  # the variant's current wording (a cached row keeps the one it ran under)
                rows.append(row)
                print(row, flush=True)
    return _common.write_rows(compare(rows), out_csv)


if __name__ == "__main__":
    sys.exit(main())
