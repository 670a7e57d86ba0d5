"""The fluid-volume observable (series.csv's ``volume``, ``mpsjax.probes.fluid_volume``) against
two volumes known without the solver: still water (the tank's filled area, which must stay) and
the Lobovsky dam break (the released column, 0.6 m x 0.3 m, which must stay as it collapses).

    python experiments/volume_check.py [--end-time 1.0] [--only still dambreak] [--out experiments/results/volume_check]

Runs configs/hydrostatic.toml as bundled (l0 = 0.01, float32) and configs/dambreak_lobovsky.toml at
l0 = 0.02 (dt 1e-3, the default suite's resolution), each under the package default and under the
study configs' form ((P_j + P_i), uncorrected, wall P solved, Lee's collision).  Per run: the
estimate at the first step after the relaxed start against the known volume, its drift to the end
(last / first - 1) and largest |drift|, and the free-surface particle count at both ends (the
estimator counts a surface particle as one cell, and the row under the surface, whose support the
surface cuts without flagging it, as a little more than one: the estimate grows with the surface's
length even at a constant volume).  Table: experiments/results/volume_check.{md,csv}.
"""
from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np

import _common

_common.setup()
from mpsjax import config, simulate  # noqa: E402
from mpsjax.io import read_series  # noqa: E402

FORMS = {"default": {}, "study": _common.STUDY_FORM}
SCENES = {  # name: (config, overrides, known volume m^2 per m of width, what it is)
    "still": ("hydrostatic.toml", {}, 0.92 * 0.31, "tank 0.92 m x fill 0.31 m"),
    "dambreak": ("dambreak_lobovsky.toml", {"l0": 0.02, "solver.dt": 1e-3}, 0.6 * 0.3, "column 0.6 m x 0.3 m"),
}


def one(scene: str, form: str, end_time: float, work: str) -> dict:
    name, over, known, what = SCENES[scene]
    cfg = config.load(os.path.join(_common.ROOT, "configs", name), {**over, **FORMS[form], "run.end_time": end_time})
    out = os.path.join(work, f"{scene}_{form}")
    s = simulate.run(cfg, out, progress=False)
    d = read_series(os.path.join(out, "series.csv"))
    v, ns = s["volume"], np.asarray(d["n_surface"])
    return {"scene": scene, "form": form, "status": s["status"], "simulated s": round(s["simulated_time"], 3),
            "known volume": what, "first step / known - 1": f"{v['first_step'] / known - 1:+.2%}",
            "drift": f"{v['drift']:+.2%}", "largest abs drift": f"{v['max_abs_drift']:.2%}",
            "surface particles first, last row": f"{ns[0]:.0f}, {ns[-1]:.0f}"}


def main(argv=None) -> int:
    ap = _common.add_common_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]),
                                 out=_common.RESULTS / "volume_check", end_time=1.0, only=SCENES)
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for scene in a.only or SCENES:
            for form in FORMS:
                rows.append(one(scene, form, a.end_time, work))
    _common.write_table(rows, a.out, title=f"The fluid-volume observable against known volumes, {a.end_time:g} s after the "
                                           "relaxed start (made by experiments/volume_check.py)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
