"""Is a sweep member's value its own?  One member (Case 2, baffle (0.25 m, 0.36 m), run.seed 1)
run in batches with other members, from a fresh Problem and from one whose neighbour buffers an
earlier batch grew (issue 26: the surrogate replay's check).

    python experiments/batch_repro.py      # about 2 min on 2 cores

The scene: configs/study_case2.toml at l0 = 0.03 (Δt 1.5e-3, float32, cg_tol 1e-6, a 0.015 m
plate), 3 s of the 8-degree roll; objectives peak:P1 and peak:P2.  Batches run with
``optimize.evaluate_members`` over two CPU devices (one or two members a device).  Each row says
whether member A's value equals the first row's bit for bit, and the neighbour buffers (a
NeighborSpec's sizes) it started and ended with.  Writes experiments/results/batch_repro.{md,csv}.
"""
from __future__ import annotations

import sys

import numpy as np

import _common

KEYS = ("baffles.0.height", "baffles.0.length")
A, B, C = [0.25, 0.36, 1], [0.30, 0.24, 2], [0.20, 0.30, 3]


def sizes(spec) -> str:
    return (f"capacity {spec.capacity}, short {spec.short_capacity}, cell {spec.cell_capacity}, "
            f"lap {spec.lap_capacity}")


def main(argv=None) -> int:
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", 2)
    except RuntimeError:
        pass
    _common.setup(x64=False)
    from mpsjax import config, objectives, optimize, problem

    over = {"l0": 0.03, "solver.dt": 1.5e-3, "baffles.0.thickness": 0.015, "solver.precision": "float32",
            "solver.cg_tol": 1e-6, "run.progress": False, "run.end_time": 3.0}
    cfg = config.load(str(_common.CONFIGS / "study_case2.toml"), over)
    objs = [objectives.parse(cfg, "peak:P1"), objectives.parse(cfg, "peak:P2")]
    fresh = lambda: problem.build(cfg)  # noqa: E731
    plan = [("[A, B], fresh", [A, B], None), ("[A, C], fresh", [A, C], None),
            ("[A, B, C, B] (two a device), fresh", [A, B, C, B], None),
            ("[A, C], buffers grown by the first batch", [A, C], "first"), ("[A, B] again, fresh", [A, B], None)]
    rows, first = [], None
    for name, members, start in plan:
        prob = first["prob"] if start == "first" else fresh()
        s0 = prob.static.spec
        J, status, prob2 = optimize.evaluate_members(prob, KEYS, objs, np.array(members, float))
        if first is None:
            first = {"J": J[0], "prob": prob2}
        rows.append({"batch": name, "A peak:P1, Pa": f"{J[0, 0]:.3f}", "A peak:P2, Pa": f"{J[0, 1]:.3f}",
                     "A bitwise as the first row": bool(np.array_equal(J[0], first["J"])),
                     "buffers at start": sizes(s0), "buffers at end": sizes(prob2.static.spec), "status": str(status[0])})
        print(rows[-1], flush=True)
    _common.write_table(rows, _common.RESULTS / "batch_repro", title="One member in several batches (experiments/batch_repro.py)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
