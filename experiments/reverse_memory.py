"""Peak memory of reverse-mode gradients with and without jax.checkpoint: XLA's memory analysis of
the compiled value-and-gradient of a 2-D run (default l0 = 0.01, 2 s of Case 2, baffle height),
for remat 'none' (every step's intermediates kept for the backward pass), 'chunk', 'step' and
'both' (jax.checkpoint on chunks of the scan and on each step).  Compiles only; prints a table
and writes reverse_memory.csv under --out.

    python experiments/reverse_memory.py --l0 0.01 --end-time 2 --out experiments/results
"""
from __future__ import annotations

import argparse
import os
import sys

import _common

_common.setup()
from mpsjax import config, gradients, objectives, problem  # noqa: E402
from mpsjax.design import Design  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=0.01, end_time=2.0, out=_common.RESULTS)
    ap.add_argument("--remat", default="none,chunk,step,both")
    a = ap.parse_args(argv)
    cfg = config.load(str(_common.CONFIGS / "study_case2.toml"),
                      {"l0": a.l0, "run.end_time": a.end_time, "run.settle_time": 0.0, "solver.precision": "float64", "solver.cg_tol": 1e-8,
                       "baffles.0.thickness": max(0.014, a.l0)})
    prob = problem.build(cfg)
    design, obj = Design.of(cfg, ["baffles.0.height"]), objectives.parse(cfg, "peak:P1")
    n = prob.consts.rest.shape[0]
    rows = []
    for r in a.remat.split(","):
        m = gradients.reverse_memory(prob, design, obj, r)
        m.update(l0=a.l0, end_time_s=a.end_time, particles=n, steps=int(round(a.end_time / cfg.solver.dt)))
        rows.append(m)
        print(f"remat {r:5s}: temp {m['temp_bytes'] / 1e9:8.3f} GB, total {m['total_bytes'] / 1e9:8.3f} GB "
              f"(compile {m['compile_s']:.0f} s)", flush=True)
    _common.write_table(rows, [os.path.join(a.out, "reverse_memory.csv")], echo=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
