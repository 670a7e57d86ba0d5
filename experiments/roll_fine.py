"""The study's 8-degree roll at a fine resolution under the formulation candidates: the fluid's
volume over the whole run, the cycle-peak means the design objective reads, and the pressure noise.

    python experiments/roll_fine.py [--case 3] [--l0 0.01] [--end-time 10] [--only default study full ...]
                                    [--out experiments/results/roll_fine.csv]

Runs configs/study_case<N>.toml (the baffled roll of the reference study: 8 deg at 4 rad/s, 0.5 s
relaxed start) at --l0 for --end-time s in float32 with cg_tol 1e-6 (the settings of the l0 = 0.01
runs in docs/formulation.md), once per variant (VARIANTS below; each starts from the package
defaults, the study configs' own form pinned back with mpsjax.config.DEFAULT_GRADIENT_FORM, except
the rows that name the study form).  Per run:

- status, and the worst number of escaped particles;
- the fluid's volume drift over the run (summary.json's volume: last step against the first step
  after the relaxed start) and its largest |drift|, %;
- the cycle-peak means of P1 and P2 (mpsjax.objectives, "cyclepeak:P1": the mean over the whole
  forcing cycles after the first two of each cycle's smooth maximum of the 5 ms rows), Pa;
- the noise of P1 and P2: the rms of the 5 ms rows about their centred 0.1 s moving mean over
  t >= 0.1 s, Pa (issue 24's measure);
- wall time, s (other runs were on the machine: not a benchmark).

Each run's row is cached beside its run directory under --work (--fresh reruns; --reanalyse
measures the kept run folders again); the CSV and a
Markdown table beside it hold the rows of every cached run of the chosen case and l0.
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

VARIANTS = {
    "default": ("package defaults (diff + correction, walls excluded, DPC 0.95 l0 lambda 0.1, compression-only source)", {}),
    "study": ("the study configs' form: (P_j + P_i), uncorrected, wall P solved, Lee's collision", _common.STUDY_FORM),
    "full": ("package defaults + density_source full (two-sided, gamma 0.01)", {"solver.density_source": "full"}),
    "study_full": ("the study configs' form + density_source full", {**_common.STUDY_FORM, "solver.density_source": "full"}),
    "full_surfhyd": ("package defaults + density_source full + surface_pressure hydrostatic",
                     {"solver.density_source": "full", "solver.surface_pressure": "hydrostatic"}),
    "full_l0": ("density_source full + DPC collision part only (lambda 0)",
                {"solver.density_source": "full", "solver.dpc_lambda": 0.0}),
}
NOISE_WINDOW = 0.1  # s


def noise(t, p, window=NOISE_WINDOW, after=0.1) -> float:
    """rms of p about its centred moving mean over window s, for t >= after (rows of equal spacing)."""
    keep = t >= after
    t, p = t[keep], p[keep]
    w = max(3, int(round(window / float(np.median(np.diff(t))))) | 1)
    if len(p) <= w:
        return float("nan")
    ma = np.convolve(p, np.ones(w) / w, mode="valid")
    return float(np.sqrt(np.mean((p[w // 2: w // 2 + len(ma)] - ma) ** 2)))


def measure(cfg, out: str, s: dict) -> dict:
    """The row of one finished (or stopped) run in out."""
    vol = s.get("volume") or {}
    row = {"status": s["status"], "simulated_s": round(float(s["simulated_time"]), 3),
           "escaped": int(s["escaped_particles"]), "message": s["message"] if s["status"] != "ok" else "",
           "volume_drift_%": None if vol.get("drift") is None else round(100 * vol["drift"], 3),
           "volume_max_abs_drift_%": None if vol.get("max_abs_drift") is None else round(100 * vol["max_abs_drift"], 3)}
    d, cp, msgs = _common.cyclepeak_fields(cfg, out, s["status"])
    row["message"] = "; ".join(([row["message"]] if row["message"] else []) + msgs)
    t = d["time"]
    for name in ("P1", "P2"):
        row[f"cyclepeak_{name}_Pa"] = cp[f"cyclepeak_{name}_Pa"]
        row[f"noise_{name}_Pa"] = round(noise(t, d[name]), 1) if t.size > 3 else None
    row["wall_s"] = round(s["wall_time_s"], 0)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=0.01, end_time=10.0, only=VARIANTS, work="/tmp/mpsjax_roll_fine", fresh=True,
                            out=_common.RESULTS / "roll_fine.csv")
    ap.add_argument("--case", type=int, default=3, choices=(1, 2, 3, 4), help="study case (default %(default)s)")
    ap.add_argument("--reanalyse", action="store_true", help="recompute cached rows from their run folders (no rerun)")
    a = ap.parse_args(argv)
    rows = []
    for name, (label, ov) in VARIANTS.items():
        over = {**config.DEFAULT_GRADIENT_FORM, "l0": a.l0, "run.end_time": a.end_time, "run.progress": False,
                "run.snapshot_times": [], "solver.precision": "float32", "solver.cg_tol": 1e-6, **ov}
        out = os.path.join(a.work, f"case{a.case}_{name}_l0{a.l0:g}_T{a.end_time:g}")
        head = {"case": a.case, "variant": name, "label": label, "l0": a.l0, "end_time": a.end_time}
        row = _common.variant_row(pathlib.Path(out, "roll_fine.json"), not a.only or name in a.only,
                                  _common.CONFIGS / f"study_case{a.case}.toml", over, head, out, measure,
                                  fresh=a.fresh, reanalyse=a.reanalyse)
        if row is not None:
            rows.append(row)
            print(row, flush=True)
    return _common.write_rows(rows, a.out)


if __name__ == "__main__":
    sys.exit(main())
