"""Where a gradient pays: two design parameters (baffle height and length) of Case 2, a grid
against the random-direction smoothed estimator inside projected Adam, in member-runs to the
same answer (issue 26).

    python experiments/design_2d.py grid       # 5 heights x 5 lengths x 2 seeds (resumable by length)
    python experiments/design_2d.py grid --long  # lengths 0.39-0.45 m (a 0.42 m plate), and the stretch check
    python experiments/design_2d.py optimize   # mpsjax.optimize.optimize_directions from 2 starts
    python experiments/design_2d.py surrogate  # the GP surrogate search over the grid's cells, replayed
    python experiments/design_2d.py surrogate_live  # the same search run, with seeds 3 and 4
    python experiments/design_2d.py replay_check  # two grid members re-run in another batch: replay is exact?
    python experiments/design_2d.py analyse    # tables and figure from the two

The scene is the landscape's (``configs/study_case2.toml``, the study form, 10 s of the 8-degree
roll, float32, cg_tol 1e-6) at --l0 (default 0.03: Δt 1.5e-3, a one-layer plate of 0.015 m; at
0.02, the issue's level, Δt 1e-3 and 0.014 m; about 4 times the cost a member-run).  The plate's
length is traced: the config's 0.30 m plate of round(0.30 / l0) columns is stretched or shrunk
(spacing length / columns, within 20 % of l0 over 0.24-0.36 m; mpsjax.baffles).

Chosen before running:
- the grid: heights 0.20-0.30 m (5, spacing 0.025 m; the 1-D landscape's minimum at this l0 lies
  at 0.25-0.267 m), lengths 0.24-0.36 m (5, spacing 0.03 m), seeds 1 and 2 (50 member-runs);
- the long plates (--long, after the l0 = 0.02 grid put every objective's best on the 0.36 m
  bound): lengths 0.39, 0.42 and 0.45 m at the same heights and seeds (30 member-runs), built from
  a config plate of 0.42 m (21 columns at l0 = 0.02, stretched within 7 %); and the stretch check:
  the 0.36 m plate from the 0.42 m build (columns 14 % short) at heights 0.25 and 0.275 m, seeds 1
  and 2 (4 member-runs), against the grid's 0.36 m cells from the 0.30 m build (20 % long), which
  says how much of a cell's value is the columns' spacing rather than the plate's length;
- the optimiser: objective combined:P1+P2 (the design objective with the largest signal), starts
  (0.21, 0.35) and (0.29, 0.25) m (opposite corners, inside the grid), 4 antithetic pairs per
  point (seeds 1-4, common random numbers), smoothing and Adam step a tenth of each range
  (σ = 0.01 / 0.012 m), the significance rule (|z| >= 2 whole step; z from Hotelling's T² on
  2 slopes and 2 degrees of freedom), 2 iterations: 2 x 8 x 3 = 48 member-runs at most.

- the surrogate search (mpsjax.surrogate over (height, length), one level; rules written after
  the l0 = 0.02 grid was seen, run once as written, not tuned): its candidates are the grid's cells
  (the same resolution), a cell costs its 2 seeds (2 member-runs, the grid's own members: a
  replay; `replay_check` re-runs two of them from a fresh Problem, and experiments/batch_repro.py
  says when a re-run is bitwise the same: with the same neighbour buffers at its start); it starts from
  5 cells of a Latin hypercube on the cell indices, then each round fits the GP to every member
  so far (noise: the pooled variance over seeds) and runs 2 cells: first any missing 4-neighbour
  of its declared best (the run cell of lowest posterior mean), then batch Thompson sampling
  over the cells not run.  It stops when the posterior probability that the minimiser is a cell
  not run is below 5 % and the declared best's neighbours are run.  Replayed from 10 initial
  designs (Latin-hypercube seeds 0-9), on combined:P1+P2 (the optimiser's objective) and on
  each probe, over the 0.24-0.36 m grid (the optimiser's bounds) and over 0.24-0.45 m;
  `surrogate_live` runs it once on combined:P1+P2 over 0.24-0.45 m with seeds 3 and 4.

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
LONG_LENGTHS = np.round(np.linspace(0.39, 0.45, 3), 6)  # --long: built from a LONG_BASE plate
ALL_LENGTHS = np.concatenate([LENGTHS, LONG_LENGTHS])
BASE, LONG_BASE = 0.30, 0.42  # the config's plate length (static column count) of each set, m
STRETCH_CHECK = {"heights": (0.25, 0.275), "length": 0.36}  # from the LONG_BASE build
SEEDS = (1, 2)
SPECS = ("cyclepeak:P1", "cyclepeak:P2", "combined:P1+P2")
OPT_SPEC = "combined:P1+P2"
STARTS = [[0.21, 0.35], [0.29, 0.25]]
PAIRS, ITERS = 4, 2
BOUNDS = [(float(HEIGHTS[0]), float(HEIGHTS[-1])), (float(LENGTHS[0]), float(LENGTHS[-1]))]
LEVEL = {0.03: {"solver.dt": 1.5e-3, "baffles.0.thickness": 0.015}, 0.02: {"solver.dt": 1.0e-3, "baffles.0.thickness": 0.014}}
OUT = _common.RESULTS / "design_2d"


def scene(l0: float, base: float = BASE):
    """The member scene at spacing l0 (m) with a config plate of ``base`` m (its column count)."""
    from mpsjax import config

    over = {"l0": l0, **LEVEL[l0], "solver.precision": "float32", "solver.cg_tol": 1e-6, "run.progress": False,
            "baffles.0.length": base}
    return config.load(str(_common.CONFIGS / "study_case2.toml"), over)


def cmd_grid(a) -> None:
    from mpsjax import objectives, problem

    base = LONG_BASE if a.long else BASE
    cfg = scene(a.l0, base)
    objs = [objectives.parse(cfg, s) for s in SPECS]
    state = {"prob": None}
    os.makedirs(a.work, exist_ok=True)
    OUT.mkdir(parents=True, exist_ok=True)
    gpath = OUT / f"grid_l0_{a.l0:g}.csv"
    committed = committed_rows(gpath)
    lengths = LONG_LENGTHS if a.long else LENGTHS
    rows_out = [r for r in committed if not of_lengths([r], lengths)]

    def chunk_of(tag, rows):
        """Members rows (M, 3) of (height, length, seed) from the ``base`` build, cached as ``tag``."""
        cache = os.path.join(a.work, f"grid_l0_{a.l0:g}_{tag}.json")
        if os.path.exists(cache):
            return json.load(open(cache))
        state["prob"] = state["prob"] or problem.build(cfg)
        return run_chunk(state, KEYS, objs, rows, base, cache, a.progress)

    for L in lengths:
        done = of_lengths(committed, [L])
        if len(done) == len(HEIGHTS) * len(SEEDS):  # finished in an earlier checkout: the committed CSV's rows
            rows_out += done
            continue
        if a.cached_only and not os.path.exists(os.path.join(a.work, f"grid_l0_{a.l0:g}_L{L:g}.json")):
            continue
        chunk = chunk_of(f"L{L:g}", np.array([[h, L, s] for h in HEIGHTS for s in SEEDS]))
        rows_out += chunk
        print(f"grid: length {L:g}: {len(chunk)} members in {chunk[0]['chunk_wall_s']:.0f} s", flush=True)
        _common.write_csv(rows_out, gpath)  # each length as it finishes: commit it
    _common.write_csv(rows_out, gpath)
    if a.long and not a.cached_only:
        spath = OUT / f"stretch_check_l0_{a.l0:g}.csv"
        if not spath.exists():
            rows = np.array([[h, STRETCH_CHECK["length"], s] for h in STRETCH_CHECK["heights"] for s in SEEDS])
            chunk = chunk_of("stretch_check", rows)
            _common.write_csv(chunk, spath)
            print(f"stretch check: {len(chunk)} members in {chunk[0]['chunk_wall_s']:.0f} s", flush=True)


def run_chunk(state, keys, objs, rows, base, cache, progress) -> list[dict]:
    """Run members ``rows`` (M, 3) in one batched call, cache them as JSON, return their rows."""
    from mpsjax import optimize

    t0 = time.perf_counter()
    J, status, state["prob"] = optimize.evaluate_members(state["prob"], keys, objs, rows, progress=progress)
    wall = time.perf_counter() - t0
    chunk = [{"height": float(r[0]), "length": float(r[1]), "seed": int(r[2]), "status": str(st),
              **{sp: float(j) for sp, j in zip(SPECS, Jr)}, "chunk_wall_s": wall, "plate_base_m": base}
             for r, Jr, st in zip(rows, J, status)]
    json.dump(chunk, open(cache, "w"))
    return chunk


def of_lengths(rows, lengths) -> list[dict]:
    """The member rows whose plate length is one of ``lengths`` (m, to 1e-9 m)."""
    return [r for r in rows if np.min(np.abs(np.asarray(lengths) - r["length"])) < 1e-9]


def has_lengths(rows, lengths) -> bool:
    """Whether the rows hold every one of ``lengths`` (a grid's columns all run)."""
    return all(of_lengths(rows, [L]) for L in lengths)


def committed_rows(path) -> list[dict]:
    """The grid CSV's rows (a committed, possibly partial grid), numbers as floats; [] if absent."""
    if not os.path.exists(path):
        return []
    num = ("height", "length", "chunk_wall_s", *SPECS)
    return [{**r, **{k: float(r[k]) for k in num if k in r}, "seed": int(r["seed"]),
             "plate_base_m": float(r.get("plate_base_m") or BASE)} for r in _common.read_rows(path)]


def cmd_optimize(a) -> None:
    from mpsjax import objectives, optimize

    cfg = scene(a.l0)
    res = optimize.optimize_directions(cfg, list(KEYS), objectives.parse(cfg, OPT_SPEC), BOUNDS, STARTS, iters=ITERS,
                                       pairs=PAIRS, seeds=list(range(1, PAIRS + 1)), progress=True)
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"optimize_l0_{a.l0:g}.json", "w") as fh:
        json.dump(res, fh, indent=1, default=float)


SUR_INIT, SUR_Q, SUR_STOP, SUR_REPLAYS = 5, 2, 0.05, 10


def cells_of(rows, lengths):
    """The grid's cells over HEIGHTS x lengths: (C, 2) (height, length) rows and, per cell, its
    members' rows (a list of dicts; C lists)."""
    cells = np.array([[h, L] for h in HEIGHTS for L in lengths])
    members = [[r for r in rows if abs(r["height"] - h) < 1e-9 and abs(r["length"] - L) < 1e-9] for h, L in cells]
    return cells, members


def cell_index(cells, r) -> int:
    """The index of member row r's (height, length) among ``cells`` (C, 2) (exact to 1e-9 m)."""
    return int(np.flatnonzero((np.abs(cells[:, 0] - r["height"]) < 1e-9) & (np.abs(cells[:, 1] - r["length"]) < 1e-9))[0])


def latin_cells(nh: int, nl: int, n: int, seed: int) -> list[int]:
    """n cell indices (row-major over nh x nl) of a Latin hypercube on the indices: each of n evenly
    spread height and length indices once, paired by a seeded shuffle."""
    rng = np.random.default_rng(seed)
    hi = np.round(np.linspace(0, nh - 1, n)).astype(int)
    li = rng.permutation(np.round(np.linspace(0, nl - 1, n)).astype(int))
    return [int(i * nl + j) for i, j in zip(rng.permutation(hi), li)]


def surrogate_search(cells, members, spec, bounds, nl: int, seed: int, truth, evaluate=None, l0: float = 0.02) -> dict:
    """One replay of the surrogate search (the docstring's rules) over ``cells`` (C, 2) whose
    ``members`` (C lists of rows) are read instead of run.  truth: the grid's answer
    (:func:`grid_answer` over the same cells).  evaluate(cell indices): run those cells and fill
    their ``members`` entries (a live search; None: a replay).  Returns the trace (one dict per
    round) and the member-runs at which it first ran a not-ruled-out cell and at its stop.  l0: the
    members' spacing, m (one level: the surrogate's resolution coordinate is 0 throughout)."""
    from mpsjax import search, surrogate

    C = len(cells)
    run = np.zeros(C, bool)
    first = latin_cells(len(HEIGHTS), nl, SUR_INIT, seed)
    if evaluate is not None:
        evaluate(first)
    run[first] = True
    keep = truth["keep"].ravel()
    trace, first_keep = [], None
    while True:
        ms = [r for c in np.flatnonzero(run) for r in members[c] if r["status"] == "ok"]
        n_members = sum(len(members[c]) for c in np.flatnonzero(run))
        if first_keep is None and keep[run].any():
            first_keep = n_members
        t = search.level_table([{**r, "value": cell_index(cells, r)} for r in ms], spec)
        s = surrogate.fit([[r["height"], r["length"]] for r in ms], l0, [r[spec] for r in ms], t["pooled_std"] ** 2, bounds, pad=16)
        mu, _ = surrogate.predict(s, cells, l0)
        p_min = surrogate.minimiser_probability(s, cells, l0, seed=seed)
        best = int(np.flatnonzero(run)[np.argmin(mu[run])])
        bi, bj = divmod(best, nl)
        nbrs = [ii * nl + jj for ii, jj in ((bi - 1, bj), (bi + 1, bj), (bi, bj - 1), (bi, bj + 1))
                if 0 <= ii < len(HEIGHTS) and 0 <= jj < nl]
        missing = [c for c in nbrs if not run[c]]
        p_unrun = float(p_min[~run].sum())
        stop = (p_unrun < SUR_STOP and not missing) or run.all()
        trace.append({"members": n_members, "cells_run": int(run.sum()), "best": cells[best].tolist(),
                      "best_mean": float(mu[best]), "best_not_ruled_out": bool(keep[best]),
                      "best_is_grid_best": best == int(np.ravel_multi_index(truth["best"], truth["keep"].shape)),
                      "p_minimiser_not_run": p_unrun, "missing_neighbours": len(missing), "stop": bool(stop)})
        if stop:
            break
        nxt = missing[:SUR_Q]
        if len(nxt) < SUR_Q:
            ex = run.copy()
            ex[nxt] = True
            nxt += surrogate.thompson_batch(s, cells, l0, SUR_Q - len(nxt), exclude=ex, seed=seed + 1000 * len(trace))
        if not nxt:  # no votes left for a cell not run: run the most probable one
            nxt = [int(np.flatnonzero(~run)[np.argmax(p_min[~run])])]
        if evaluate is not None:
            evaluate(nxt)
        run[nxt] = True
    settled = next((tr["members"] for i, tr in enumerate(trace) if all(t2["best_not_ruled_out"] for t2 in trace[i:])), None)
    return {"seed": seed, "trace": trace, "first_not_ruled_out_members": first_keep, "settled_members": settled,
            "stop_members": trace[-1]["members"], "final_best": trace[-1]["best"],
            "final_not_ruled_out": trace[-1]["best_not_ruled_out"], "final_is_grid_best": trace[-1]["best_is_grid_best"]}


def cmd_surrogate(a) -> None:
    _common.setup(x64=False)
    rows = committed_rows(OUT / f"grid_l0_{a.l0:g}.csv")
    path = OUT / f"surrogate_l0_{a.l0:g}.json"
    rules = {"init_cells": SUR_INIT, "cells_per_round": SUR_Q, "stop_p_unrun": SUR_STOP, "replays": SUR_REPLAYS}
    out = json.load(open(path)) if path.exists() else {"rules": rules, "grids": {}}
    if out["rules"] != rules:
        raise SystemExit(f"surrogate: {path} was made under other rules {out['rules']}; move it away to re-run")
    for name, lengths in (("0.24-0.36", LENGTHS), ("0.24-0.45", ALL_LENGTHS)):
        if a.grid and name != a.grid:
            continue
        if not has_lengths(rows, lengths):
            print(f"surrogate: grid {name} m not complete; skipped", flush=True)
            continue
        cells, members = cells_of(rows, lengths)
        sub = of_lengths(rows, lengths)
        bounds = [(float(HEIGHTS[0]), float(HEIGHTS[-1])), (float(lengths[0]), float(lengths[-1]))]
        per = {}
        for spec in SPECS:
            truth = grid_answer(sub, spec, lengths)
            reps = []
            for seed in range(SUR_REPLAYS):
                t0 = time.perf_counter()
                reps.append(surrogate_search(cells, members, spec, bounds, len(lengths), seed, truth, l0=a.l0))
                print(f"surrogate {name} {spec} replay {seed}: first not-ruled-out {reps[-1]['first_not_ruled_out_members']}, "
                      f"settled {reps[-1]['settled_members']}, stop {reps[-1]['stop_members']} member-runs, final best "
                      f"{reps[-1]['final_best']} ({'grid best' if reps[-1]['final_is_grid_best'] else 'not ruled out' if reps[-1]['final_not_ruled_out'] else 'RULED OUT'}), "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
            per[spec] = {"grid_member_runs": len(sub), "grid_best": [float(HEIGHTS[truth["best"][0]]), float(lengths[truth["best"][1]])],
                         "grid_not_ruled_out": int(truth["keep"].sum()), "replays": reps}
        out["grids"][name] = per
        with open(path, "w") as fh:
            json.dump(out, fh, indent=1)


LIVE_SEEDS, LIVE_START = (3, 4), 0  # the live search's realisations (not the grid's 1 and 2) and Latin start


def cmd_surrogate_live(a) -> None:
    """The surrogate search run live over the 0.24-0.45 m cells with seeds 3 and 4 (realisations
    the grid did not run), from Latin start 0, on combined:P1+P2: each round's cells run as one
    batch per build (a fresh Problem each, so every member repeats bitwise), cached by round in
    --work, the members written to results as they come.  Its stop is then judged against the
    grid's answer from seeds 1 and 2: out-of-sample."""
    from mpsjax import objectives, problem

    rows = committed_rows(OUT / f"grid_l0_{a.l0:g}.csv")
    cells, _ = cells_of(rows, ALL_LENGTHS)
    members = [[] for _ in cells]
    cfgs = {b: scene(a.l0, b) for b in (BASE, LONG_BASE)}
    objs = {b: [objectives.parse(c, sp) for sp in SPECS] for b, c in cfgs.items()}
    os.makedirs(a.work, exist_ok=True)
    done: list[dict] = []
    csv_path = OUT / f"surrogate_live_l0_{a.l0:g}.csv"
    n_round = [0]

    def evaluate(idx):
        cache = os.path.join(a.work, f"surrogate_live_l0_{a.l0:g}_r{n_round[0]}.json")
        if os.path.exists(cache):
            chunk = json.load(open(cache))
        else:
            chunk = []
            for b in (BASE, LONG_BASE):
                mine = [i for i in idx if (cells[i][1] > LENGTHS[-1] + 1e-9) == (b == LONG_BASE)]  # beyond 0.36 m: the long build
                if mine:
                    rws = np.array([[*cells[i], sd] for i in mine for sd in LIVE_SEEDS])
                    part = run_chunk({"prob": problem.build(cfgs[b])}, KEYS, objs[b], rws, b, cache + ".part", a.progress)
                    chunk += [{**r, "round": n_round[0]} for r in part]
            json.dump(chunk, open(cache, "w"))
        for r in chunk:
            members[cell_index(cells, r)].append(r)
        done.extend(chunk)
        _common.write_csv(done, csv_path)
        wall = sum({r["plate_base_m"]: r["chunk_wall_s"] for r in chunk}.values())
        print(f"live round {n_round[0]}: cells {[cells[i].tolist() for i in idx]}, {len(chunk)} members, {wall:.0f} s", flush=True)
        n_round[0] += 1

    truth = grid_answer(rows, OPT_SPEC, ALL_LENGTHS)
    bounds = [(float(HEIGHTS[0]), float(HEIGHTS[-1])), (float(ALL_LENGTHS[0]), float(ALL_LENGTHS[-1]))]
    res = surrogate_search(cells, members, OPT_SPEC, bounds, len(ALL_LENGTHS), LIVE_START, truth, evaluate=evaluate, l0=a.l0)
    calls = {(r["round"], r["plate_base_m"]): r["chunk_wall_s"] for r in done}  # one wall time per batched call
    res["seeds"], res["wall_s"], res["calls"] = list(LIVE_SEEDS), float(sum(calls.values())), len(calls)
    with open(OUT / f"surrogate_live_l0_{a.l0:g}.json", "w") as fh:
        json.dump(res, fh, indent=1)
    print(json.dumps({k: v for k, v in res.items() if k != "trace"}), flush=True)


def cmd_replay_check(a) -> None:
    """Two of the grid's members re-run as a batch of two from a fresh Problem (one per device,
    where the grid ran five per device, with the Problem of its earlier lengths): the member from
    the grid's first length (a fresh Problem there too) should repeat bit for bit; the one from its
    last may not (its buffers had grown: experiments/batch_repro.py), and then the difference is
    one more draw of the member's realisation, to set against the pooled std."""
    from mpsjax import objectives, problem

    cfg = scene(a.l0)
    objs = [objectives.parse(cfg, s) for s in SPECS]
    rows = committed_rows(OUT / f"grid_l0_{a.l0:g}.csv")
    pick = [(0.25, 0.36, 1), (0.275, 0.24, 2)]
    state = {"prob": problem.build(cfg)}
    os.makedirs(a.work, exist_ok=True)
    chunk = run_chunk(state, KEYS, objs, np.array(pick, float), BASE, os.path.join(a.work, "replay_check.json"), a.progress)
    out = []
    for c in chunk:
        g = next(r for r in rows if abs(r["height"] - c["height"]) < 1e-9 and abs(r["length"] - c["length"]) < 1e-9 and r["seed"] == c["seed"])
        out.append({"height": c["height"], "length": c["length"], "seed": c["seed"],
                    **{f"{sp} rerun": c[sp] for sp in SPECS}, **{f"{sp} grid": g[sp] for sp in SPECS},
                    "largest relative difference": max(abs(c[sp] - g[sp]) / abs(g[sp]) for sp in SPECS)})
    _common.write_csv(out, OUT / f"replay_check_l0_{a.l0:g}.csv")
    print(_common.markdown_table(out), flush=True)


def grid_answer(rows, spec, lengths=LENGTHS):
    """The grid's answer for one objective, by mpsjax.search's rules with each (height, length)
    cell as one value: cell means (H, L), counts, pooled std and dof, the best cell, its 95 %
    half-width, and the cells not ruled out (search.contenders; a bool (H, L) array)."""
    from mpsjax import search

    rows = of_lengths(rows, lengths)  # this grid's lengths only
    H, L = len(HEIGHTS), len(lengths)
    cell = lambda r: int(np.argmin(np.abs(HEIGHTS - r["height"]))) * L + int(np.argmin(np.abs(lengths - r["length"])))  # noqa: E731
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


def cell_of(x, lengths=LENGTHS) -> tuple[int, int]:
    """(height index, length index) of the grid cell nearest the point x = (height, length), m."""
    return int(np.argmin(np.abs(HEIGHTS - x[0]))), int(np.argmin(np.abs(lengths - x[1])))


def grid_section(rows, lengths, title: str):
    """Markdown lines (one table per objective) and the answers {spec: grid_answer} of one grid."""
    lines, answers = [], {}
    for spec in SPECS:
        g = grid_answer(rows, spec, lengths)
        answers[spec] = g
        i, j = g["best"]
        cell = lambda ii, jj: ("not run" if not np.isfinite(g["means"][ii, jj]) else  # noqa: E731
                               f"{g['means'][ii, jj]:.0f}" + (" *" if g["keep"][ii, jj] else ""))
        table = [{"height, m": f"{h:.3f}", **{f"L = {L:.2f}": cell(ii, jj) for jj, L in enumerate(lengths)}}
                 for ii, h in enumerate(HEIGHTS)]
        lines += [f"## {spec}{title}", "",
                  f"Best cell: height {HEIGHTS[i]:.3f} m, length {lengths[j]:.2f} m, {g['means'][i, j]:.0f} +- {g['half'][i, j]:.0f} Pa "
                  f"(95 %, {int(g['counts'][i, j])} seeds; pooled std {g['std']:.0f} Pa on {g['dof']} dof). Cells not ruled out "
                  f"(marked *): {int(g['keep'].sum())} of the {int(np.isfinite(g['means']).sum())} run.", "", _common.markdown_table(table), ""]
    return lines, answers


def stretch_section(l0: float, rows) -> list[str]:
    """The stretch check: the 0.36 m plate from the LONG_BASE build against the grid's cells."""
    path = OUT / f"stretch_check_l0_{l0:g}.csv"
    if not path.exists():
        return []
    chk = committed_rows(path)
    out = []
    for h in STRETCH_CHECK["heights"]:
        same = lambda r: abs(r["height"] - h) < 1e-9 and abs(r["length"] - STRETCH_CHECK["length"]) < 1e-9  # noqa: E731
        a_, b_ = [r for r in rows if same(r) and r["plate_base_m"] == BASE], [r for r in chk if same(r)]
        row = {"height, m": f"{h:.3f}"}
        for sp in SPECS:
            ma, mb = np.mean([r[sp] for r in a_]), np.mean([r[sp] for r in b_])
            row[f"{sp}: {BASE:g} m build"] = f"{ma:.0f}"
            row[f"{sp}: {LONG_BASE:g} m build"] = f"{mb:.0f}"
            row[f"{sp}: difference"] = f"{mb - ma:+.0f} Pa ({(mb - ma) / ma * 100:+.1f} %)"
        out.append(row)
    stds = {sp: grid_answer(rows, sp)["std"] for sp in SPECS}
    return ["# The stretch check", "",
            f"The {STRETCH_CHECK['length']:g} m plate built two ways at l0 = {l0:g}: {round(BASE / l0)} columns of a {BASE:g} m "
            f"config plate stretched {STRETCH_CHECK['length'] / BASE * 100 - 100:+.0f} % (the grid's cells) and {round(LONG_BASE / l0)} "
            f"columns of a {LONG_BASE:g} m plate shrunk {STRETCH_CHECK['length'] / LONG_BASE * 100 - 100:+.0f} %, seeds 1 and 2 each "
            f"(means of two). A difference of two-seed means has a standard deviation of one pooled std ("
            + ", ".join(f"{sp} {v:.0f} Pa" for sp, v in stds.items()) + ").", "", _common.markdown_table(out), ""]


def replay_section(l0: float) -> list[str]:
    path = OUT / f"replay_check_l0_{l0:g}.csv"
    if not path.exists():
        return []
    rows = _common.read_rows(path)
    worst = max(float(r["largest relative difference"]) for r in rows)
    return ["# Replay check", "", f"Two grid members re-run as a batch of two (`python experiments/design_2d.py replay_check --l0 {l0:g}`): "
            f"largest relative difference from the grid's values {worst:.1e} over the three objectives"
            + (" - the replayed search reads exactly what running it would give." if worst == 0 else
               ". A member repeats bit for bit only from the same neighbour buffers (experiments/batch_repro.py); the grid "
               "reused its Problem from length to length, so a member of a later length is one draw of its realisation, "
               "and a live search would read another draw of the same scatter."), "",
            _common.markdown_table(rows), ""]


def surrogate_section(l0: float) -> list[str]:
    path = OUT / f"surrogate_l0_{l0:g}.json"
    if not path.exists():
        return []
    res = json.load(open(path))
    out = []
    for name, per in res["grids"].items():
        for spec, v in per.items():
            reps = v["replays"]
            q = lambda k: np.array([np.nan if r[k] is None else r[k] for r in reps], float)  # noqa: E731
            fmt = lambda x: f"{np.nanmedian(x):.0f} [{np.nanmin(x):.0f}-{np.nanmax(x):.0f}]" + (  # noqa: E731
                f", {int(np.isnan(x).sum())} never" if np.isnan(x).any() else "")
            out.append({"grid, m": name, "objective": spec, "grid member-runs": v["grid_member_runs"],
                        "grid best (h, L), m": f"({v['grid_best'][0]:.3f}, {v['grid_best'][1]:.2f})",
                        "cells not ruled out": v["grid_not_ruled_out"],
                        "first runs a not-ruled-out cell": fmt(q("first_not_ruled_out_members")),
                        "declared best not ruled out from then on": fmt(q("settled_members")),
                        "stops": fmt(q("stop_members")),
                        "stops on the grid best": f"{sum(r['final_is_grid_best'] for r in reps)}/{len(reps)}",
                        "stops not ruled out": f"{sum(r['final_not_ruled_out'] for r in reps)}/{len(reps)}"})
    r = res["rules"]
    return ["# The surrogate search, replayed over the grid's cells", "",
            f"`python experiments/design_2d.py surrogate --l0 {l0:g}`: {r['replays']} replays from Latin-hypercube starts of "
            f"{r['init_cells']} cells, {r['cells_per_round']} cells a round, stop when P(minimiser among cells not run) < "
            f"{r['stop_p_unrun']:g} with the declared best's neighbours run (the script's docstring). Member-runs, median "
            "[range] over the replays; a cell costs 2.", "", _common.markdown_table(out), ""]


def live_section(l0: float) -> list[str]:
    path = OUT / f"surrogate_live_l0_{l0:g}.json"
    if not path.exists():
        return []
    res = json.load(open(path))
    rows = committed_rows(OUT / f"grid_l0_{l0:g}.csv")
    g = grid_answer(rows, OPT_SPEC, ALL_LENGTHS)
    tr = [{"member-runs": t["members"], "cells run": t["cells_run"], "declared best (h, L), m": f"({t['best'][0]:.3f}, {t['best'][1]:.2f})",
           "its posterior mean, Pa": f"{t['best_mean']:.0f}", "P(minimiser not run)": f"{t['p_minimiser_not_run']:.3f}",
           "grid (seeds 1, 2): not ruled out": "yes" if t["best_not_ruled_out"] else "no",
           "grid's best": "yes" if t["best_is_grid_best"] else "no"} for t in res["trace"]]
    fb = res["final_best"]
    i, j = cell_of(fb, ALL_LENGTHS)
    return ["# The surrogate search, live (seeds 3 and 4)", "",
            f"`python experiments/design_2d.py surrogate_live --l0 {l0:g}`: {OPT_SPEC} over the 0.24-0.45 m cells with seeds "
            f"{', '.join(map(str, res['seeds']))}, realisations the grid did not run, Latin start {LIVE_START}; "
            f"{res['stop_members']} member-runs in {res['wall_s']:.0f} s ({res['calls']} batched calls, a fresh Problem each). "
            f"It stopped at ({fb[0]:.3f} m, {fb[1]:.2f} m); the grid's own seeds read that cell {g['means'][i, j]:.0f} Pa against "
            f"their best {np.nanmin(g['means']):.0f} Pa, " + ("not ruled out" if res["final_not_ruled_out"] else "ruled out") + ".",
            "", _common.markdown_table(tr), ""]


def cmd_analyse(a) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gpath, opath = OUT / f"grid_l0_{a.l0:g}.csv", OUT / f"optimize_l0_{a.l0:g}.json"
    if not gpath.exists():
        raise SystemExit(f"analyse: no {gpath} (run the grid first)")
    rows_all = committed_rows(gpath)
    rows = of_lengths(rows_all, LENGTHS)
    lines = [f"# Two design parameters: baffle height and length (written by `python experiments/design_2d.py analyse --l0 {a.l0:g}`)",
             "", f"Case 2 (the study form, 10 s, float32) at l0 = {a.l0:g}: the grid, {len(HEIGHTS)} heights x "
             f"{len(LENGTHS)} lengths x {len(SEEDS)} seeds ({len(rows)} member-runs, {sum(r['status'] != 'ok' for r in rows)} not ok), "
             "and the random-direction optimiser (the script's docstring has the choices, made before running).", ""]
    text, answers = grid_section(rows, LENGTHS, "")
    lines += text
    long_done = has_lengths(rows_all, LONG_LENGTHS)
    if long_done:
        text, answers_long = grid_section(rows_all, ALL_LENGTHS, " (lengths to 0.45 m)")
        n_long = len(of_lengths(rows_all, LONG_LENGTHS))
        lines += ["# Longer plates: lengths 0.24-0.45 m", "",
                  f"The 0.39-0.45 m columns ({n_long} member-runs) come from a {LONG_BASE:g} m config plate "
                  f"({round(LONG_BASE / a.l0)} columns), the others from {BASE:g} m ({round(BASE / a.l0)} columns); "
                  "the stretch check below says how much the build changes a cell.", ""] + text
    lines += stretch_section(a.l0, rows_all) + replay_section(a.l0) + surrogate_section(a.l0) + live_section(a.l0)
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
    if long_done:  # the three objectives over the long grid, the not-ruled-out cells starred
        fig, axs = plt.subplots(1, len(SPECS), figsize=(13, 3.8))
        for ax, spec in zip(axs, SPECS):
            g = answers_long[spec]
            im = ax.pcolormesh(ALL_LENGTHS, HEIGHTS, g["means"], shading="nearest", cmap="viridis")
            fig.colorbar(im, ax=ax, label="Pa (mean of 2 seeds)")
            kk = np.argwhere(g["keep"])
            ax.plot(ALL_LENGTHS[kk[:, 1]], HEIGHTS[kk[:, 0]], "w*", ms=8)
            ax.axvline(0.5 * (LENGTHS[-1] + LONG_LENGTHS[0]), color="w", lw=0.8, ls="--")
            ax.set_xlabel("baffle length, m")
            ax.set_title(spec, fontsize=9)
        axs[0].set_ylabel("baffle height, m")
        fig.suptitle(f"Case 2 at l0 = {a.l0:g}: grid means (* not ruled out; dashed: {BASE:g} m | {LONG_BASE:g} m builds)", fontsize=9)
        fig.tight_layout()
        fig.savefig(OUT / f"design_2d_long_l0_{a.l0:g}.png", dpi=110)
    text = "\n".join(lines) + "\n"
    (OUT / f"README_l0_{a.l0:g}.md").write_text(text)
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["grid", "optimize", "surrogate", "surrogate_live", "replay_check", "analyse"])
    ap.add_argument("--l0", type=float, default=0.03, choices=sorted(LEVEL), help="particle spacing, m (default %(default)s)")
    ap.add_argument("--progress", action="store_true", help="progress bars on stderr")
    ap.add_argument("--cached-only", action="store_true", help="grid: write the CSV from the lengths already run, run none")
    ap.add_argument("--grid", choices=["0.24-0.36", "0.24-0.45"], help="surrogate: replay over this grid only (m of length)")
    ap.add_argument("--long", action="store_true", help="grid: the long plates (0.39-0.45 m) and the stretch check")
    _common.add_common_args(ap, work=_common.ROOT / "runs" / "design_2d")
    a = ap.parse_args(argv)
    if a.step == "analyse":
        return cmd_analyse(a)
    if a.step == "surrogate":
        return cmd_surrogate(a) or 0
    if a.step == "grid" and a.cached_only:
        return cmd_grid(a) or 0
    import jax

    from mpsjax.cli import cpu_device_count

    try:  # members split over one CPU device per core
        jax.config.update("jax_num_cpu_devices", cpu_device_count(0, 64))
    except RuntimeError:
        pass
    _common.setup(x64=False)
    {"grid": cmd_grid, "optimize": cmd_optimize, "replay_check": cmd_replay_check, "surrogate_live": cmd_surrogate_live}[a.step](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
