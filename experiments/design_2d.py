"""Where a gradient pays: two design parameters (baffle height and length) of Case 2, a grid
against the random-direction smoothed estimator inside projected Adam, in member-runs to the
same answer (issue 26).

    python experiments/design_2d.py grid       # 5 heights x 5 lengths x 2 seeds (resumable by length)
    python experiments/design_2d.py optimize   # mpsjax.optimize.optimize_directions from 2 starts
    python experiments/design_2d.py analyse    # tables and figure from the two

The scene is the landscape's (``configs/study_case2.toml``, the study form, 10 s of the 8-degree
roll, float32, cg_tol 1e-6) at --l0 (default 0.03: Δt 1.5e-3, a one-layer plate of 0.015 m; at
0.02, the issue's level, Δt 1e-3 and 0.014 m; about 4 times the cost a member-run).  The plate's
length is traced: the config's 0.30 m plate of round(0.30 / l0) columns is stretched or shrunk
(spacing length / columns, within 20 % of l0 over 0.24-0.36 m; mpsjax.baffles).

Chosen before running:
- the grid: heights 0.20-0.30 m (5, spacing 0.025 m; the 1-D landscape's minimum at this l0 lies
  at 0.25-0.267 m), lengths 0.24-0.36 m (5, spacing 0.03 m), seeds 1 and 2 (50 member-runs);
- the optimiser: objective combined:P1+P2 (the design objective with the largest signal), starts
  (0.21, 0.35) and (0.29, 0.25) m (opposite corners, inside the grid), 4 antithetic pairs per
  point (seeds 1-4, common random numbers), smoothing and Adam step a tenth of each range
  (σ = 0.01 / 0.012 m), the significance rule (|z| >= 2 whole step; z from Hotelling's T² on
  2 slopes and 2 degrees of freedom), 2 iterations: 2 x 8 x 3 = 48 member-runs at most.

The grid's answer per objective: the best cell's mean with a 95 % interval (Student's t on the
pooled std over seeds) and the cells not ruled out (interval's lower end at or below the best's
upper end).  The optimiser reaches that answer at the first evaluation whose point lies in the
grid cell (nearest grid point) of a not-ruled-out cell; member-runs are counted to there.
Runs go to --work (default runs/design_2d; cached per chunk), tables and figure to
experiments/results/design_2d/.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

import _common

KEYS = ("baffles.0.height", "baffles.0.length")
HEIGHTS = np.round(np.linspace(0.20, 0.30, 5), 6)
LENGTHS = np.round(np.linspace(0.24, 0.36, 5), 6)
SEEDS = (1, 2)
SPECS = ("cyclepeak:P1", "cyclepeak:P2", "combined:P1+P2")
OPT_SPEC = "combined:P1+P2"
STARTS = [[0.21, 0.35], [0.29, 0.25]]
PAIRS, ITERS = 4, 2
BOUNDS = [(float(HEIGHTS[0]), float(HEIGHTS[-1])), (float(LENGTHS[0]), float(LENGTHS[-1]))]
LEVEL = {0.03: {"solver.dt": 1.5e-3, "baffles.0.thickness": 0.015}, 0.02: {"solver.dt": 1.0e-3, "baffles.0.thickness": 0.014}}
OUT = _common.RESULTS / "design_2d"


def scene(l0: float):
    from mpsjax import config

    over = {"l0": l0, **LEVEL[l0], "solver.precision": "float32", "solver.cg_tol": 1e-6, "run.progress": False}
    return config.load(str(_common.CONFIGS / "study_case2.toml"), over)


def cmd_grid(a) -> None:
    from mpsjax import objectives, optimize, problem

    cfg = scene(a.l0)
    objs = [objectives.parse(cfg, s) for s in SPECS]
    prob = None
    os.makedirs(a.work, exist_ok=True)
    rows_out = []
    OUT.mkdir(parents=True, exist_ok=True)
    committed = committed_rows(OUT / f"grid_l0_{a.l0:g}.csv")
    for L in LENGTHS:
        cache = os.path.join(a.work, f"grid_l0_{a.l0:g}_L{L:g}.json")
        if os.path.exists(cache):
            rows_out += json.load(open(cache))
            continue
        done = [r for r in committed if abs(r["length"] - L) < 1e-9]
        if len(done) == len(HEIGHTS) * len(SEEDS):  # finished in an earlier checkout: the committed CSV's rows
            rows_out += done
            continue
        if a.cached_only:
            continue
        prob = prob or problem.build(cfg)
        rows = np.array([[h, L, s] for h in HEIGHTS for s in SEEDS])
        t0 = time.perf_counter()
        J, status, prob = optimize.evaluate_members(prob, KEYS, objs, rows, progress=a.progress)
        wall = time.perf_counter() - t0
        chunk = [{"height": float(r[0]), "length": float(r[1]), "seed": int(r[2]), "status": str(st),
                  **{sp: float(j) for sp, j in zip(SPECS, Jr)}, "chunk_wall_s": wall} for r, Jr, st in zip(rows, J, status)]
        json.dump(chunk, open(cache, "w"))
        rows_out += chunk
        print(f"grid: length {L:g}: {len(chunk)} members in {wall:.0f} s", flush=True)
        _common.write_csv(rows_out, OUT / f"grid_l0_{a.l0:g}.csv")  # each length as it finishes: commit it
    _common.write_csv(rows_out, OUT / f"grid_l0_{a.l0:g}.csv")


def committed_rows(path) -> list[dict]:
    """The grid CSV's rows (a committed, possibly partial grid), numbers as floats; [] if absent."""
    if not os.path.exists(path):
        return []
    num = ("height", "length", "chunk_wall_s", *SPECS)
    return [{**r, **{k: float(r[k]) for k in num if k in r}, "seed": int(r["seed"])} for r in _common.read_rows(path)]


def cmd_optimize(a) -> None:
    from mpsjax import objectives, optimize

    cfg = scene(a.l0)
    res = optimize.optimize_directions(cfg, list(KEYS), objectives.parse(cfg, OPT_SPEC), BOUNDS, STARTS, iters=ITERS,
                                       pairs=PAIRS, seeds=list(range(1, PAIRS + 1)), progress=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"optimize_l0_{a.l0:g}.json", "w") as fh:
        json.dump(res, fh, indent=1, default=float)


def grid_answer(rows, spec):
    """The grid's answer for one objective, by mpsjax.search's rules with each (height, length)
    cell as one value: cell means (H, L), counts, pooled std and dof, the best cell, its 95 %
    half-width, and the cells not ruled out (search.contenders; a bool (H, L) array)."""
    from mpsjax import search

    H, L = len(HEIGHTS), len(LENGTHS)
    cell = lambda r: int(np.argmin(np.abs(HEIGHTS - r["height"]))) * L + int(np.argmin(np.abs(LENGTHS - r["length"])))  # noqa: E731
    t = search.level_table([{**r, "value": cell(r)} for r in rows], spec)
    idx = t["values"].astype(int)
    half_run = search.t975(t["dof"]) * t["se"]
    means, counts, half = (np.full(H * L, np.nan) for _ in range(3))
    means[idx], counts[idx], half[idx] = t["means"], t["counts"], half_run
    keep = np.zeros(H * L, bool)
    keep[idx] = search.contenders(t["means"] - half_run, t["means"] + half_run)
    b = np.unravel_index(int(idx[np.argmin(t["means"])]), (H, L))
    return {"means": means.reshape(H, L), "counts": np.nan_to_num(counts).reshape(H, L), "std": t["pooled_std"],
            "dof": t["dof"], "half": half.reshape(H, L), "best": b, "keep": keep.reshape(H, L)}


def cell_of(x) -> tuple[int, int]:
    return int(np.argmin(np.abs(HEIGHTS - x[0]))), int(np.argmin(np.abs(LENGTHS - x[1])))


def cmd_analyse(a) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gpath, opath = OUT / f"grid_l0_{a.l0:g}.csv", OUT / f"optimize_l0_{a.l0:g}.json"
    if not gpath.exists():
        raise SystemExit(f"analyse: no {gpath} (run the grid first)")
    rows = committed_rows(gpath)
    lines = [f"# Two design parameters: baffle height and length (written by `python experiments/design_2d.py analyse --l0 {a.l0:g}`)",
             "", f"Case 2 (the study form, 10 s, float32) at l0 = {a.l0:g}: the grid, {len(HEIGHTS)} heights x "
             f"{len(LENGTHS)} lengths x {len(SEEDS)} seeds ({len(rows)} member-runs, {sum(r['status'] != 'ok' for r in rows)} not ok), "
             "and the random-direction optimiser (the script's docstring has the choices, made before running).", ""]
    answers = {}
    for spec in SPECS:
        g = grid_answer(rows, spec)
        answers[spec] = g
        i, j = g["best"]
        cell = lambda ii, jj: ("not run" if not np.isfinite(g["means"][ii, jj]) else  # noqa: E731
                               f"{g['means'][ii, jj]:.0f}" + (" *" if g["keep"][ii, jj] else ""))
        table = [{"height, m": f"{h:.3f}", **{f"L = {L:.2f}": cell(ii, jj) for jj, L in enumerate(LENGTHS)}}
                 for ii, h in enumerate(HEIGHTS)]
        lines += [f"## {spec}", "",
                  f"Best cell: height {HEIGHTS[i]:.3f} m, length {LENGTHS[j]:.2f} m, {g['means'][i, j]:.0f} +- {g['half'][i, j]:.0f} Pa "
                  f"(95 %, {int(g['counts'][i, j])} seeds; pooled std {g['std']:.0f} Pa on {g['dof']} dof). Cells not ruled out "
                  f"(marked *): {int(g['keep'].sum())} of the {int(np.isfinite(g['means']).sum())} run.", "", _common.markdown_table(table), ""]
    if opath.exists():
        res = json.load(open(opath))
        g = answers[OPT_SPEC]
        hist = res["history"]
        reached = None
        for hrow in hist:
            if hrow["objective"] is not None and g["keep"][cell_of(hrow["x"])]:
                reached = hrow
                break
        rows_md = [{"iteration": hrow["iteration"], "start": hrow["start"], "height, m": f"{hrow['x'][0]:.4f}",
                    "length, m": f"{hrow['x'][1]:.4f}",
                    "objective (mean of its pairs), Pa": "-" if hrow["objective"] is None else f"{hrow['objective']:.0f} +- {hrow['objective_se']:.0f}",
                    "dJ/dh, Pa/m": "-" if not hrow["grad"] else f"{hrow['grad'][0]:.0f} +- {hrow['grad_se'][0]:.0f}",
                    "dJ/dL, Pa/m": "-" if not hrow["grad"] else f"{hrow['grad'][1]:.0f} +- {hrow['grad_se'][1]:.0f}",
                    "z (combined)": "-" if hrow["z"] is None else f"{hrow['z']:.2f}", "action": hrow["action"],
                    "grid cell not ruled out": "yes" if g["keep"][cell_of(hrow["x"])] else "no",
                    "member-runs so far": hrow["members"]} for hrow in hist]
        per_eval = 2 * PAIRS * len(STARTS)
        lines += [f"## The random-direction optimiser on {OPT_SPEC}", "", _common.markdown_table(rows_md), "",
                  f"Member-runs: {res['members']} in all ({per_eval} per evaluation of {len(STARTS)} starts)"
                  + (f"; stopped: {res['stopped']}" if res.get("stopped") else "") + ". "
                  + (f"A point in a not-ruled-out grid cell first at iteration {reached['iteration']} (start {reached['start']}), "
                     f"after {reached['members']} member-runs, against the grid's {len(rows)}."
                     if reached else f"No evaluated point lies in a not-ruled-out grid cell; the grid took {len(rows)} member-runs."),
                  ""]
        fig, ax = plt.subplots(figsize=(6, 4.5))
        m = g["means"]
        im = ax.pcolormesh(LENGTHS, HEIGHTS, m, shading="nearest", cmap="viridis")
        fig.colorbar(im, ax=ax, label=f"{OPT_SPEC}, Pa (grid means)")
        kk = np.argwhere(g["keep"])
        ax.plot(LENGTHS[kk[:, 1]], HEIGHTS[kk[:, 0]], "w*", ms=9, label="not ruled out")
        for s in range(len(STARTS)):
            path = np.array([hrow["x"] for hrow in hist if hrow["start"] == s])
            ax.plot(path[:, 1], path[:, 0], "o-", color=f"C{s + 1}", label=f"optimiser start {s}")
        ax.set_xlabel("baffle length, m")
        ax.set_ylabel("baffle height, m")
        ax.legend(fontsize=7)
        ax.set_title(f"Case 2 at l0 = {a.l0:g}: grid and optimiser paths")
        fig.tight_layout()
        fig.savefig(OUT / f"design_2d_l0_{a.l0:g}.png", dpi=110)
    text = "\n".join(lines) + "\n"
    (OUT / f"README_l0_{a.l0:g}.md").write_text(text)
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["grid", "optimize", "analyse"])
    ap.add_argument("--l0", type=float, default=0.03, choices=sorted(LEVEL), help="particle spacing, m (default %(default)s)")
    ap.add_argument("--progress", action="store_true", help="progress bars on stderr")
    ap.add_argument("--cached-only", action="store_true", help="grid: write the CSV from the lengths already run, run none")
    _common.add_common_args(ap, work=_common.ROOT / "runs" / "design_2d")
    a = ap.parse_args(argv)
    if a.step == "analyse":
        return cmd_analyse(a)
    if a.step == "grid" and a.cached_only:
        return cmd_grid(a) or 0
    import jax

    from mpsjax.cli import cpu_device_count

    try:  # members split over one CPU device per core
        jax.config.update("jax_num_cpu_devices", cpu_device_count(0, 64))
    except RuntimeError:
        pass
    _common.setup(x64=False)
    cmd_grid(a) if a.step == "grid" else cmd_optimize(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
