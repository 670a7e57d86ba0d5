"""The README's figure: the study's Case 3 (8-degree roll, baffle at 0.20 m, l0 = 0.007, 2-D) as
particles at four phases of a forcing cycle beside its probe pressure history.

    python experiments/readme_figure.py [--out docs/figures/overview.png]

Reads the committed study results (experiments/results/study/snapshots.png, made by
reproduce_study.py from its snapshots, and experiments/results/study/case3/series.csv).
"""
from __future__ import annotations

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import _common  # noqa: E402
from mpsjax import io  # noqa: E402

STUDY = str(_common.RESULTS / "study")
OUT = str(_common.ROOT / "docs" / "figures" / "overview.png")


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, out=OUT)
    out = ap.parse_args(argv).out
    img = plt.imread(os.path.join(STUDY, "snapshots.png"))
    h, w = img.shape[:2]
    row = img[int(0.605 * h): int(0.79 * h), : int(0.9 * w)]  # the Case 3 row of the 5 x 4 panel
    s = io.read_series(os.path.join(STUDY, "case3", "series.csv"))
    fig = plt.figure(figsize=(11, 5.2), constrained_layout=True)
    gs = fig.add_gridspec(2, 1, height_ratios=[1.25, 1])
    ax = fig.add_subplot(gs[0])
    ax.imshow(row)
    ax.set_axis_off()
    ax.set_title("Case 3: 8° roll at ω = 4 rad/s, 0.3 m baffle at 0.20 m; fluid coloured by pressure (0–3.7 kPa)", fontsize=10)
    ax = fig.add_subplot(gs[1])
    for p, c in (("P1", "C0"), ("P2", "C1")):
        ax.plot(s["time"], [v / 1e3 for v in s[p]], c, lw=0.7, label=f"{p} (left wall, {'0.06' if p == 'P1' else '0.25'} m)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("p (kPa)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax.set_title("wall pressure, 5 ms box-filter means (l0 = 0.007 m, Δt = 5e-4 s)", fontsize=10)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


if __name__ == "__main__":
    print(main())
