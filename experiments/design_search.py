"""The baffle-height answer at the study's resolution: a multi-fidelity search of Case 2
(8 degrees, 4 rad/s, 10 s) over l0 = 0.03, 0.02, 0.014 and 0.01 (:mod:`mpsjax.search`).

    python experiments/design_search.py run [--max-level 0.01]   # resumable, level by level
    python experiments/design_search.py basin                    # the low basin's heights at l0 = 0.014
    python experiments/design_search.py basin_more               # 12 more seeds at 0.10 m, l0 = 0.014
    python experiments/design_search.py analyse                  # tables and figure from the CSVs

Levels (float32, cg_tol 1e-6, the study's form of the solver as ``configs/study_case2.toml``):

| l0, m | time step | plate | first round | caps (heights, seeds, rounds) |
|---|---|---|---|---|
| 0.03 | 1.5e-3 fixed (as the landscape) | 0.015 m (one layer) | 16 heights x 3 seeds | -, 6, 3 |
| 0.02 | 1.0e-3 fixed (as the landscape) | 0.014 m | contenders x 2 seeds | 6, 3, 2 |
| 0.014 | 1.25e-3, cfl control (the fast member of time_step.py) | 0.014 m | contenders x 2 seeds | 4, 3, 2 |
| 0.01 | 1.25e-3, cfl control | 0.014 m | contenders x 2 seeds | 3, 3, 2 |

The caps fit the search into about 1.5 hours on 2 cores (member-runs of about 21, 70, 125 and
250 s at the four levels); they, not the seeds rule, limit the finest levels' seeds, and the
tables say how many seeds the rule would need.  The coarsest level sweeps 0.05-0.30 m at
0.0167 m (16 heights, the landscape's grid); finer levels choose from the 31-height grid of spacing 0.00833 m, with bracket
neighbours one coarse spacing (0.0167 m) either side of each objective's best.  The float32
step of 1.25e-3 with the cfl control gave Case 2's cycle-peak means at l0 = 0.01 within
-1.4 / -2.1 % of float64 at 5e-4 (experiments/results/time_step_l0_0.01.md), inside two float64
realisations' own 1.5 / 2.9 %.

Member runs go under --runs (default runs/design_search, not committed); each finished level's
members are committed in experiments/results/design_search/levels/l0_X.csv, so an interrupted
search continues where it stopped (finished levels are read back; an unfinished level replays
its plan from its finished rounds and resumes the running sweep from its checkpoints).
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

ROOT = str(_common.ROOT)
KEY = "baffles.0.height"
SPECS = ("cyclepeak:P1", "cyclepeak:P2", "combined:P1+P2")
BOUNDS = (0.05, 0.30)
COARSE_GRID = np.round(np.linspace(0.05, 0.30, 16), 6)
GRID = np.round(np.linspace(0.05, 0.30, 31), 6)
BRACKET = float(COARSE_GRID[1] - COARSE_GRID[0])
CFL = {"solver.dt": 1.25e-3, "solver.dt_control": "cfl"}
LEVELS = {  # l0: (overrides, seeds, max_heights, max_seeds, max_rounds)
    0.03: ({"solver.dt": 1.5e-3, "baffles.0.thickness": 0.015}, 3, 16, 6, 3),
    0.02: ({"solver.dt": 1.0e-3, "baffles.0.thickness": 0.014}, 2, 6, 3, 2),
    0.014: ({**CFL, "baffles.0.thickness": 0.014}, 2, 4, 3, 2),
    0.01: ({**CFL, "baffles.0.thickness": 0.014}, 2, 3, 3, 2),
}
OUT = _common.RESULTS / "design_search"
# The low basin (the second minimum near 0.10 m at l0 = 0.03, never run finer): chosen before running,
# the two lowest basin heights of the l0 = 0.03 level for P1 (2,878 and 2,926 Pa), at the first level
# whose scatter over seeds is small (l0 = 0.014: 14-25 Pa), 4 seeds each (`basin` step).
BASIN_L0 = 0.014
BASIN_HEIGHTS = (0.066667, 0.1)
BASIN_SEEDS = 4
# The P1 basin at 0.10 m was left undecided by its 4 seeds (+43 Pa, Welch z +1.0, scatter 84 Pa over
# seeds); chosen before running from that scatter: 12 more seeds (16 in all), the count that gives
# z = 2 if the gap stays (`basin_more` step, written beside the basin CSV).
BASIN_MORE_HEIGHT = 0.1
BASIN_MORE_SEEDS = tuple(range(BASIN_SEEDS + 1, 17))


def scene(l0: float):
    from mpsjax import config

    ov = {"l0": l0, **LEVELS[l0][0], "solver.precision": "float32", "solver.cg_tol": 1e-6, "run.progress": False}
    return config.load(os.path.join(ROOT, "configs", "study_case2.toml"), ov)


def levels(max_level: float):
    from mpsjax import search

    return [search.Level(l0, scene(l0), *LEVELS[l0][1:]) for l0 in sorted(LEVELS, reverse=True) if l0 >= max_level - 1e-12]


def cmd_run(a) -> None:
    from mpsjax import search

    t0 = time.perf_counter()
    log = lambda s: print(f"[{time.perf_counter() - t0:7.0f} s] {s}", flush=True)  # noqa: E731
    res = search.run(levels(a.max_level), KEY, SPECS, GRID, BOUNDS, BRACKET, a.runs, a.out, coarse_grid=COARSE_GRID,
                     progress=a.progress, log=log)
    log(f"search done: {sum(len(lv['rows']) for lv in res['levels'])} members")


def basin_path(out: str, more: bool = False) -> str:
    return os.path.join(out, "basin", f"l0_{BASIN_L0:g}{'_more' if more else ''}.csv")


def cmd_basin(a) -> None:
    """The low basin's heights at BASIN_L0 with BASIN_SEEDS seeds: one resumable sweep into
    --runs/basin_l0_X, its members written to out/basin/l0_X.csv (the level CSV's columns)."""
    from mpsjax import objectives, search, sweep

    more = a.step == "basin_more"
    heights, seeds = ([BASIN_MORE_HEIGHT], list(BASIN_MORE_SEEDS)) if more else (list(BASIN_HEIGHTS), list(range(1, BASIN_SEEDS + 1)))
    cfg = scene(BASIN_L0)
    d = os.path.join(a.runs, f"basin_l0_{BASIN_L0:g}{'_more' if more else ''}")
    t0 = time.perf_counter()
    sweep.sweep(cfg, KEY, heights, d, seeds=seeds, resume=os.path.isdir(d), progress=a.progress)
    rows = search.member_rows(d, {sp: objectives.parse(cfg, sp) for sp in SPECS}, BASIN_L0, 0)
    path = basin_path(a.out, more)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    search.write_level(path, rows, SPECS)
    print(f"{a.step}: {len(rows)} members in {time.perf_counter() - t0:.0f} s -> {path}", flush=True)


def basin_section(levels, out: str) -> list[str]:
    """The analysis's section on the low basin: its heights at BASIN_L0 against that level's own
    members (the same level's pooled statistics over both), per objective."""
    from mpsjax import search

    path = basin_path(out)
    level = [rows for l0, rows, _ in levels if abs(l0 - BASIN_L0) < 1e-9]
    if not os.path.exists(path) or not level:
        return []
    basin = search.read_level(path, SPECS)
    more = basin_path(out, True)
    n_more = 0
    if os.path.exists(more):  # the 0.10 m seeds added by `basin_more`
        extra = search.read_level(more, SPECS)
        n_more = len(extra)
        basin = basin + extra
    both = level[0] + basin
    rows_md = []
    for spec in SPECS:
        ans = search.answer(both, spec, BOUNDS)
        t = search.level_table(both, spec)
        best_i = int(np.argmin(t["means"]))
        for x in BASIN_HEIGHTS:
            j = int(np.argmin(np.abs(t["values"] - x)))
            d = float(t["means"][j] - t["means"][best_i])
            z = d / math.hypot(t["se"][j], t["se"][best_i])
            own = lambda v: np.array([r[spec] for r in both if r["status"] == "ok" and abs(r["value"] - v) < 1e-9])  # noqa: E731
            a_, b_ = own(t["values"][j]), own(t["values"][best_i])
            welch = d / math.hypot(a_.std(ddof=1) / math.sqrt(len(a_)), b_.std(ddof=1) / math.sqrt(len(b_)))
            rows_md.append({"objective": spec, "height": f"{x:.3f}", "mean": f"{t['means'][j]:.0f} ({t['counts'][j]} seeds)",
                            "std": f"{a_.std(ddof=1):.0f} / {b_.std(ddof=1):.0f}",
                            "best": f"{ans['best']:.3f}: {ans['best_mean']:.0f} +- {ans['best_half95']:.0f}",
                            "diff": f"{d:+.0f} (z {z:+.1f})", "welch": f"{welch:+.1f}",
                            "ruled_out": "yes" if x not in ans["not_ruled_out"] else "NO"})
    return ["## The low basin at l0 = %g" % BASIN_L0, "",
            f"Heights {', '.join(f'{x:.3f}' for x in BASIN_HEIGHTS)} m (the basin of the second minimum at l0 = 0.03, "
            f"chosen before running) with {BASIN_SEEDS} seeds each at l0 = {BASIN_L0:g} (`python experiments/design_search.py "
            "basin`), against that level's own members; the statistics pool both (the level's std over seeds)."
            + (f" {BASIN_MORE_HEIGHT:.2f} m has {n_more} more seeds ({BASIN_MORE_SEEDS[0]}-{BASIN_MORE_SEEDS[-1]}, "
               "`python experiments/design_search.py basin_more`), their count chosen before running from the "
               "4-seed scatter." if n_more else ""), "",
            _common.markdown_table(rows_md, {"objective": "objective", "basin height, m": "height", "its mean, Pa": "mean",
                                             "std over seeds, Pa: basin / best": "std",
                                             "the level's best, m: mean +- 95 %": "best",
                                             "basin minus best, Pa (z, pooled std)": "diff",
                                             "z, each height's own std (Welch)": "welch",
                                             "ruled out (interval above the best's)": "ruled_out"}),
            "", "The basin's scatter over seeds is several times the level's near its best, so the pooled z and the "
                "Welch z (each height's own spread) are both given; a height is settled only where both exceed 2.", ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["run", "basin", "basin_more", "analyse"])
    ap.add_argument("--max-level", type=float, default=0.01, help="the finest l0 to run (default %(default)s)")
    ap.add_argument("--runs", default=os.environ.get("MPSJAX_SEARCH_RUNS", os.path.join(ROOT, "runs", "design_search")))
    ap.add_argument("--progress", action="store_true", help="the sweeps' progress bars on stderr")
    ap.add_argument("--cpu-devices", type=int, default=0, help="host CPU devices (0: one per core)")
    _common.add_common_args(ap, out=OUT)
    a = ap.parse_args(argv)
    if a.step == "analyse":
        return cmd_analyse(a)
    import jax

    from mpsjax.cli import cpu_device_count

    try:  # members split over one CPU device per core
        jax.config.update("jax_num_cpu_devices", cpu_device_count(a.cpu_devices, 64))
    except RuntimeError:
        pass
    _common.setup(x64=False)  # the scene is float32
    cmd_basin(a) if a.step.startswith("basin") else cmd_run(a)
    return 0


def load_levels(out: str):
    """[(l0, rows, meta)] of the finished levels under out/levels, coarse to fine."""
    from mpsjax import search

    d = os.path.join(out, "levels")
    found = []
    for f in sorted(os.listdir(d)) if os.path.isdir(d) else []:
        if f.endswith(".csv"):
            rows = search.read_level(os.path.join(d, f), SPECS)
            meta_path = os.path.join(d, f[:-4] + ".json")
            meta = json.load(open(meta_path)) if os.path.exists(meta_path) else {}
            found.append((rows[0]["l0"], rows, meta))
    return sorted(found, key=lambda t: -t[0])


def _span(values) -> str:
    """The heights of a set: listed when few, else their range and count (a set need not be contiguous)."""
    v = sorted(values)
    if len(v) <= 4:
        return ", ".join(f"{x:.3f}" for x in v) or "-"
    return f"{v[0]:.3f}-{v[-1]:.3f} ({len(v)} heights)"


def cmd_analyse(a) -> int:
    import matplotlib

    from mpsjax import search, surrogate

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = load_levels(a.out)
    if not levels:
        raise SystemExit(f"analyse: no finished level under {a.out}/levels (run first)")
    lines = ["# Multi-fidelity search of the baffle height (written by `python experiments/design_search.py analyse`)", "",
             "Case 2 of the study (8 degrees, 4 rad/s, 10 s), float32, the study form; levels and rules in the "
             "script's docstring and docs/design.md. Each level's answer: the best evaluated height, its mean "
             "+- the 95 % half-width (Student's t on the level's pooled std over seeds), the bracketing "
             "neighbours (difference and z = difference / its standard error), the heights not ruled out "
             "(interval's lower end at or below the best's upper end), and the surrogate's 95 % credible set of "
             "the minimiser at that level (fitted to that level and the coarser ones).", ""]
    summary = {"levels": [], "objectives": {}}
    cost = {}
    for l0, rows, meta in levels:
        rounds = meta.get("rounds", [])
        members = len(rows)
        wall = sum(r.get("wall_s", 0.0) for r in rounds)
        cost[l0] = {"members": members, "wall_s": wall, "per_member_s": wall / members if members and wall else float("nan"),
                    "heights": len({r["value"] for r in rows}), "failed": sum(r["status"] != "ok" for r in rows),
                    "rounds": [(r["round"], r["why"], r["members"]) for r in rounds]}
        summary["levels"].append({"l0": l0, **cost[l0]})
    lines += ["## Levels run", "", _common.markdown_table(
        [{"l0": f"{l0:g}", **c, "rounds": "; ".join(f"{r}: {w} ({m})" for r, w, m in c["rounds"])} for l0, c in cost.items()],
        {"l0, m": "l0", "member-runs": "members", "heights": "heights", "not ok": "failed",
         "wall, min (sweeps, 2 cores)": lambda r: f"{r['wall_s'] / 60:.1f}",
         "wall per member-run, s": ("per_member_s", ".0f"), "rounds (why, member-runs)": "rounds"}), ""]
    grid_fig = np.linspace(*BOUNDS, 101)
    fig, axes = plt.subplots(len(SPECS), 1, figsize=(8, 3.2 * len(SPECS)), sharex=True)
    for ax, spec in zip(axes, SPECS):
        rows_md, per_level = [], []
        for k, (l0, rows, _) in enumerate(levels):
            ans = search.answer(rows, spec, BOUNDS)
            upto = [r for lv in levels[: k + 1] for r in lv[1]]
            s = search.surrogate_of(upto, spec, BOUNDS)
            con, prob = surrogate.credible_minimisers(s, GRID, l0)
            cred = [float(x) for x in GRID[con]]
            ran_here = np.array(sorted({r["value"] for r in rows}))
            unexplored = [x for x in cred if np.min(np.abs(ran_here - x)) > BRACKET + 1e-9]
            nb = lambda side: ans[side]  # noqa: E731
            rows_md.append({
                "l0": f"{l0:g}", "members": len(rows), "best": f"{ans['best']:.3f}",
                "mean": f"{ans['best_mean']:.0f} +- {ans['best_half95']:.0f} ({ans['seeds_at_best']} seeds)",
                "below": "none" if nb("below") is None else f"{nb('below')['value']:.3f}: {nb('below')['diff']:+.0f} (z {nb('below')['z']:+.1f})",
                "above": "none" if nb("above") is None else f"{nb('above')['value']:.3f}: {nb('above')['diff']:+.0f} (z {nb('above')['z']:+.1f})",
                "bracketed": ("yes, z >= 2 both sides" if ans["bracketed_significant"] else "yes" if ans["bracketed"] else "NO"),
                "not_ruled_out": _span(ans["not_ruled_out"]), "credible": _span(cred),
                "mode": f"{GRID[int(np.argmax(prob))]:.3f}",
                "unexplored": _span(unexplored) if unexplored else "none",
                "se_gap": f"{ans['se_over_gap']:.2f}" if np.isfinite(ans["se_over_gap"]) else "-",
                "need": ans["seeds_needed"] if ans["seeds_needed"] is not None and ans["seeds_needed"] < 10 ** 6 else "-",
                "std": f"{ans['pooled_std']:.0f}"})
            per_level.append({**ans, "l0": l0, "credible": cred, "unexplored": unexplored, "mode": float(GRID[int(np.argmax(prob))]),
                              "p_min": prob.tolist()})
            t = search.level_table(rows, spec)
            half = search.t975(t["dof"]) * t["se"]
            ax.errorbar(t["values"], t["means"], yerr=half, fmt="o", ms=4, capsize=2, color=f"C{k}",
                        label=f"l0 = {l0:g}: means, 95 %")
            mu, sd = surrogate.predict(s, grid_fig, l0)
            ax.plot(grid_fig, mu, "-", color=f"C{k}", lw=1)
            ax.fill_between(grid_fig, mu - 1.96 * sd, mu + 1.96 * sd, color=f"C{k}", alpha=0.12)
        ax.set_ylabel(f"{spec}, Pa")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        lines += [f"## {spec}", "", _common.markdown_table(rows_md, {
            "l0, m": "l0", "member-runs": "members", "best height, m": "best", "its mean, Pa, 95 %": "mean",
            "neighbour below: diff, Pa": "below", "neighbour above: diff, Pa": "above", "bracketed": "bracketed",
            "not ruled out (this level), m": "not_ruled_out", "surrogate: most probable, m": "mode",
            "surrogate: 95 % credible set, m": "credible",
            "of it, not run at this level (further than 0.0167 m from a run height), m": "unexplored",
            "pooled std, Pa": "std", "se / decided gap": "se_gap",
            "seeds for se <= gap / 3": "need"}), ""]
        # what holds at every level
        finest = per_level[-1]
        holds = []
        common = set(finest["credible"])
        for p in per_level:
            common &= set(p["credible"]) | set(p["not_ruled_out"])
        near = lambda x, pool: bool(pool) and min(abs(x - y) for y in pool) <= BRACKET / 2 + 1e-9  # noqa: E731
        holds.append(("the finest level's best lies (within half a coarse spacing) in every level's credible set or "
                      "not-ruled-out set", all(near(finest["best"], p["credible"] + p["not_ruled_out"]) for p in per_level)))
        holds.append(("every level's best lies within one coarse spacing (0.0167 m) of the finest level's",
                      all(abs(p["best"] - finest["best"]) <= BRACKET + 1e-9 for p in per_level)))
        holds.append(("the finest level's minimum is bracketed (both neighbours higher)", finest["bracketed"]))
        holds.append(("... with both differences significant (z >= 2)", finest["bracketed_significant"]))
        holds.append(("the surrogate rules out, at the finest level, every height not run there",
                      not finest["unexplored"]))
        ran = {}
        for p in per_level:
            for v in p["values"]:
                ran.setdefault(round(v, 6), []).append(v not in p["not_ruled_out"])
        out_everywhere = sorted(v for v, flags in ran.items() if len(flags) >= 2 and all(flags))
        lines += ["What holds at every level:", "", _common.markdown_table(
            [{"c": c, "v": "yes" if v else "NO"} for c, v in holds], {"conclusion": "c", "holds": "v"}), "",
            f"Heights run at two or more levels and ruled out at every one: {', '.join(f'{v:.3f}' for v in out_everywhere) or 'none'}. "
            f"Heights that every level leaves possible (credible or not ruled out) and the finest level's credible set holds: "
            f"{', '.join(f'{v:.3f}' for v in sorted(common)) or 'none'}.", ""]
        summary["objectives"][spec] = {"levels": per_level, "holds": holds, "ruled_out_everywhere": out_everywhere}
    axes[-1].set_xlabel("baffle height, m")
    axes[0].set_title("Case 2, multi-fidelity search: level means (95 %) and the surrogate (95 % band) per level")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "search.png"), dpi=110)
    # the coarsest level against the committed landscape (the same settings and seeds, an earlier code version)
    land_path = _common.RESULTS / "design" / "landscape.csv"
    if os.path.exists(land_path) and levels[0][0] == 0.03:
        import csv

        land = [{"l0": 0.03, "value": float(r["height"]), "seed": int(r["seed"]), "round": 0, "status": r["status"],
                 **{sp: float(r[sp]) for sp in SPECS}} for r in csv.DictReader(open(land_path)) if r["l0"] == "0.03"]
        first = [r for r in levels[0][1] if r["round"] == 0]
        rows_c, zs = [], []
        for spec in SPECS:
            ta, tb = search.level_table(first, spec), search.level_table(land, spec)
            for x, ma, sa in zip(ta["values"], ta["means"], ta["se"]):
                j = int(np.argmin(np.abs(tb["values"] - x)))
                z = (ma - tb["means"][j]) / math.hypot(sa, tb["se"][j])
                zs.append(z)
            rows_c.append({"objective": spec, "best_now": float(ta["values"][np.argmin(ta["means"])]),
                           "best_then": float(tb["values"][np.argmin(tb["means"])]), "std_now": ta["pooled_std"],
                           "std_then": tb["pooled_std"], "z": f"{np.sqrt(np.mean(np.square(zs[-len(ta['values']):]))):.2f}",
                           "zmax": f"{np.max(np.abs(zs[-len(ta['values']):])):.1f}"})
        lines += ["## The coarsest level against the committed landscape", "",
                  "The first round at l0 = 0.03 repeats `design_landscape.py sweep` (the same settings, heights and seeds 1-3) "
                  "with today's code. The members are not bitwise the same (the step's floating-point order has changed since "
                  "5199c64, and the roll amplifies any difference into another realisation), so the check is statistical: the "
                  "16 heights' mean differences in units of their standard error (two samples of 3 seeds, pooled std).", "",
                  _common.markdown_table(rows_c, {"objective": "objective", "best height now, m": ("best_now", ".3f"),
                                                  "best height then, m": ("best_then", ".3f"),
                                                  "pooled std now, Pa": ("std_now", ".0f"), "then, Pa": ("std_then", ".0f"),
                                                  "rms z over the 16 heights (1 if the same landscape)": "z",
                                                  "largest abs z": "zmax"}), ""]
        summary["landscape_check"] = rows_c
    # sample efficiency: the search against an evenly spaced seeded sweep at the finest level
    l0f = levels[-1][0]
    per_f = cost[l0f]["per_member_s"]
    used = sum(c["members"] * c["per_member_s"] / per_f for c in cost.values()) if np.isfinite(per_f) else float("nan")
    eff = []
    for spec in SPECS:
        fin = summary["objectives"][spec]["levels"][-1]
        n = fin["seeds_at_best"]
        for H, what in ((len(COARSE_GRID), "16 heights (0.0167 m, the coarse grid)"), (len(GRID), "31 heights (0.0083 m, the fine grid)")):
            eff.append({"objective": spec, "sweep": what, "seeds": n, "even": H * n, "search_members": sum(c["members"] for c in cost.values()),
                        "search_fine_eq": used, "ratio": H * n / used if used else float("nan")})
    lines += ["## Sample efficiency", "",
              f"The search's member-runs at every level, counted in finest-level (l0 = {l0f:g}) member-runs by the measured "
              "wall time per member-run of each level, against an evenly spaced sweep at the finest level with the seeds "
              "the search has at its best there (the same standard error of the best's mean). The even sweep is a count, "
              "not a run.", "", _common.markdown_table(eff, {
                  "objective": "objective", "even sweep at the finest level": "sweep", "seeds per height": "seeds",
                  "even sweep, finest member-runs": "even", "search, member-runs (all levels)": "search_members",
                  "search, finest-level equivalents": ("search_fine_eq", ".1f"), "even / search": ("ratio", ".1f")}), ""]
    summary["efficiency"] = eff
    lines += basin_section(levels, a.out)
    with open(os.path.join(a.out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1, default=float)
    with open(os.path.join(a.out, "README.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
