"""Why Case 1 at l0 = 0.007 does not take steps of 1.25e-3: its impulsive start after the relaxed
start, variant by variant (issue 25's Case 1 target).

    python experiments/impulsive_start.py [--only NAME ...] [--fresh]

Each variant is configs/study_case1.toml at l0 = 0.007 with the cfl control
(``solver.dt_control = "cfl"``, cg_tol 1e-5, float32 unless it says otherwise) run for 0.3 s,
changing one thing from the first row: the precision, the substep target, the step, the relaxed
start's length, a smooth start.  The table says whether each survives and, where not, at which
step and at what speed it stopped.  Runs go to --work (cached rows: --fresh reruns);
the table to experiments/results/impulsive_start.{csv,md}.
"""
from __future__ import annotations

import argparse
import os

import _common

BASE = {"l0": 0.007, "solver.precision": "float32", "solver.cg_tol": 1e-5, "solver.dt": 1.25e-3,
        "solver.dt_control": "cfl", "run.end_time": 0.3, "run.settle_time": 0.5, "run.peak_after": 0.1}
VARIANTS = {  # name: (what changes, overrides on BASE)
    "as_shipped_1.25e-3": ("steps of 1.25e-3, float32, 0.5 s relaxed start, impulsive roll (the base)", {}),
    "float64": ("float64", {"solver.precision": "float64"}),
    "more_substeps": ("cfl_target 0.05, up to 8 substeps", {"solver.cfl_target": 0.05, "solver.max_substeps": 8}),
    "dt_1e-3": ("steps of 1e-3", {"solver.dt": 1e-3}),
    "dt_7.5e-4": ("steps of 7.5e-4", {"solver.dt": 7.5e-4}),
    "settle_0.1": ("0.1 s relaxed start", {"run.settle_time": 0.1}),
    "settle_0.02": ("0.02 s relaxed start", {"run.settle_time": 0.02}),
    "ramp_0.2": ("the roll ramped in over 0.2 s (not the study's start)", {"motion.ramp_time": 0.2}),
}


def measure(cfg, out, s) -> dict:
    return {"status": s["status"], "steps_done": s["steps"], "simulated_s": round(s["simulated_time"], 4),
            "largest_speed_m_s": round(s["final_max_speed"], 2), "worst_cfl": round(s["worst_cfl"], 3),
            "relaxed_start_steps": s["settle"]["steps"], "wall_s": round(s["wall_time_s"], 1),
            "message": s["message"].split(":")[0] if s["status"] != "ok" else ""}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, out=_common.RESULTS / "impulsive_start", only=list(VARIANTS),
                            work=_common.ROOT / "runs" / "impulsive_start", fresh=True)
    a = ap.parse_args(argv)
    _common.setup()
    rows = []
    for name, (what, over) in VARIANTS.items():
        out = os.path.join(a.work, name)
        os.makedirs(out, exist_ok=True)
        row = _common.variant_row(os.path.join(out, "row.json"), a.only is None or name in a.only,
                                  _common.CONFIGS / "study_case1.toml", {**BASE, **over},
                                  {"variant": name, "change": what}, out, measure, fresh=a.fresh)
        if row is not None:
            rows.append(row)
    _common.write_table(rows, a.out, title="Case 1 at l0 = 0.007, 0.3 s, cfl control: which starts survive "
                                           "(experiments/impulsive_start.py; largest speed at the last step done)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
