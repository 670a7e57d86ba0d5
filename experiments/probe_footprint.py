"""How much of the design search's level shift is the probe's footprint?

    python experiments/probe_footprint.py [--l0 0.03 0.02] [--height 0.275] [--seeds 1 2]
                                          [--out experiments/results/probe_footprint.csv]

The multi-fidelity search (experiments/design_search.py) finds Case 2's cycle-peak means rising
from the coarse levels to the fine ones and settling from l0 = 0.014 on (at 0.275 m: P1 2,769 /
2,911 / 2,928 Pa and P2 751 / 886 / 876 Pa at l0 = 0.02 / 0.014 / 0.01).  The default probe
averages within 2.1 l0 of a point 1 l0 from the wall, so each level reads another region: 6.3 cm
around a point 3 cm out at l0 = 0.03, 2.1 cm around a point 1 cm out at 0.01.  This runs the
search's own level scenes (design_search.scene: its dt, plate thickness, float32) at --height
for each seed under the default footprint and under l0 = 0.01's fixed in metres
(probe.offset_m = 0.01, probe.radius_m = 0.021), and compares both with the l0 = 0.01 level's
mean at that height, read from results/design_search/levels/l0_0.01.csv (a default-footprint row
also shows the search's own member at its l0 and seed, which it should reproduce).  Cycle-peak means of P1
and P2 (mpsjax.objectives), one row per (l0, footprint, seed) and a summary row per (l0,
footprint): the mean and its % from the l0 = 0.01 level.  Rows are cached beside their run
folders under --work (--fresh reruns).
"""
from __future__ import annotations

import argparse
import csv
import pathlib
import sys

import numpy as np

import _common

_common.setup()
import design_search  # noqa: E402
from mpsjax import simulate  # noqa: E402

FIXED = {"probe.offset_m": 0.01, "probe.radius_m": 0.021}  # l0 = 0.01's default footprint, in metres
FOOTPRINTS = {"default": {}, "fixed_1cm": FIXED}


def level_rows(l0: float, height: float) -> list[dict]:
    """The search's ok members at l0 and height (results/design_search/levels/l0_<l0>.csv)."""
    path = design_search.OUT / "levels" / f"l0_{l0:g}.csv"
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return [r for r in csv.DictReader(fh) if abs(float(r["value"]) - height) < 1e-6 and r["status"] == "ok"]


def fine_level(height: float) -> dict:
    """{"P1": mean, "P2": mean, "n": members} of the search's l0 = 0.01 level at height."""
    rows = level_rows(0.01, height)
    if not rows:
        raise SystemExit(f"results/design_search/levels/l0_0.01.csv has no ok member at height {height:g}")
    return {"P1": float(np.mean([float(r["cyclepeak:P1"]) for r in rows])),
            "P2": float(np.mean([float(r["cyclepeak:P2"]) for r in rows])), "n": len(rows)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=[0.03, 0.02], work="/tmp/mpsjax_probe_footprint", fresh=True,
                            out=_common.RESULTS / "probe_footprint.csv")
    ap.add_argument("--height", type=float, default=0.275, help="baffle height, m (default %(default)s)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="run.seed of each member (default 1 2)")
    a = ap.parse_args(argv)
    ref = fine_level(a.height)
    rows, summary = [], []
    for l0 in a.l0:
        for name, ov in FOOTPRINTS.items():
            vals = []
            for seed in a.seeds:
                cfg = design_search.scene(l0).with_overrides({design_search.KEY: a.height, "run.seed": seed, **ov})
                out = f"{a.work}/l0_{l0:g}_{name}_seed{seed}"
                head = {"l0": l0, "footprint": name, "seed": seed}

                def measure(s, cfg=cfg, out=out):
                    _, cp, msgs = _common.cyclepeak_fields(cfg, out, s["status"])
                    return {"status": s["status"], "P1": cp["cyclepeak_P1_Pa"], "P2": cp["cyclepeak_P2_Pa"],
                            "wall_s": round(s["wall_time_s"], 1)}

                row = _common.run_row(pathlib.Path(out, "footprint.json"), head,
                                      lambda cfg=cfg, out=out: simulate.run(cfg, out, progress=False, overwrite=True),
                                      measure, fresh=a.fresh)
                own = [r for r in level_rows(l0, a.height) if int(r["seed"]) == seed] if name == "default" else []
                row = {**row, "search_P1": round(float(own[0]["cyclepeak:P1"]), 1) if own else None,
                       "search_P2": round(float(own[0]["cyclepeak:P2"]), 1) if own else None}
                rows.append(row)
                print(row, flush=True)
                if row["status"] == "ok":
                    vals.append((row["P1"], row["P2"]))
            if vals:
                m = np.mean(vals, axis=0)
                summary.append({"l0": l0, "footprint": name, "members": len(vals),
                                "P1_mean_Pa": round(float(m[0]), 1), "P1_vs_l0_0.01_%": round(100 * (m[0] / ref["P1"] - 1), 1),
                                "P2_mean_Pa": round(float(m[1]), 1), "P2_vs_l0_0.01_%": round(100 * (m[1] / ref["P2"] - 1), 1)})
    summary.append({"l0": 0.01, "footprint": "default (= fixed_1cm)", "members": ref["n"], "P1_mean_Pa": round(ref["P1"], 1),
                    "P1_vs_l0_0.01_%": 0.0, "P2_mean_Pa": round(ref["P2"], 1), "P2_vs_l0_0.01_%": 0.0})
    out = pathlib.Path(a.out)
    title = (f"Case 2 at baffle height {a.height:g} m, the design search's level scenes, cycle-peak means under the "
             f"default probe footprint and l0 = 0.01's fixed in metres, against the search's l0 = 0.01 level "
             f"(results/design_search/levels/l0_0.01.csv).  Command: python experiments/probe_footprint.py --l0 "
             + " ".join(f"{v:g}" for v in a.l0) + f" --height {a.height:g} --seeds " + " ".join(map(str, a.seeds)))
    _common.write_table(summary, out, title=title)
    _common.write_table(rows, out.with_name(out.stem + "_members.csv"), echo=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
