"""Where a gradient pays: two design parameters (baffle height and length) of Case 2, a grid
against the random-direction smoothed estimator inside projected Adam, in member-runs to the
same answer (issue 26).

    python experiments/design_2d.py grid       # 5 heights x 5 lengths x 2 seeds (resumable by length)
    python experiments/design_2d.py grid --long  # lengths 0.39-0.45 m (a 0.42 m plate), and the stretch check
    python experiments/design_2d.py optimize   # mpsjax.optimize.optimize_directions from 2 starts
    python experiments/design_2d.py surrogate  # the GP surrogate search over the grid's cells, replayed
    python experiments/design_2d.py surrogate_live  # the same search run, with seeds 3 and 4
    python experiments/design_2d.py replay_check  # two grid members re-run in another batch: replay is exact?
    python experiments/design_2d.py refine --l0 0.014  # the next level: a two-level surrogate picks its cells
    python experiments/design_2d.py confirm --l0 0.01  # the finest level: two cells of the 0.014 answer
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

- the next level (`refine --l0 0.014`, written after the l0 = 0.02 grid, its long plates and the
  live search, run once as written): the cells are the 0.24-0.45 m grid's 40 (the same
  resolution); l0 = 0.014 as design_search.py's level there (Δt 1.25e-3 with cfl control, a
  0.014 m plate), each length built from its own config plate (round(L / l0) columns at about l0:
  no stretch), seeds 1 and 2, a fresh Problem a batch.  Round 0 runs the coarser level's answer for
  combined:P1+P2: its cells not ruled out and the 4-neighbours of its best (at 0.014 from the
  l0 = 0.02 grid: 0.25 m x 0.33-0.45 m, and 0.225 / 0.275 m at 0.45 m; 7 cells, 14 member-runs).
  Each later round fits the surrogate over (height, length, ln l0) to every member of every level
  run (at 0.014: the l0 = 0.03 grid over 0.24-0.36 m, the 0.02 grid over 0.24-0.45 m and this
  level's members; each level's pooled variance over seeds as its noise), declares the fine level's best (the cell
  run there of lowest posterior mean at the fine l0), runs its missing 4-neighbours, then batch
  Thompson sampling at the fine l0 over the cells not run there, 2 cells a round; it stops when
  P(the fine level's minimiser is a cell not run there) < 5 % with the best's neighbours run, or
  after 3 rounds beyond the first (26 member-runs at most: the budget of one session).  The fine
  level's answer per objective is then the grid rule over the cells it ran (best, 95 % interval,
  cells not ruled out) beside the surrogate's probability that a cell not run is the minimiser.
- the finest level (`confirm --l0 0.01`, written while the l0 = 0.014 refine ran, before its
  answer was read; what one session's remaining budget buys, about 20 minutes): two cells of the
  l0 = 0.014 members, its lowest mean of combined:P1+P2 and its lowest at any other height (the
  other basin), seeds 1 and 2, the 0.014 level's scene at l0 = 0.01; it says whether the two
  keep their order, not where the 0.01 minimum lies.  `confirm --l0 0.01 --more` (written after
  the two seeds read a tie, 3,826 / 3,828 Pa, with a pooled std on 2 dof): seeds 3 and 4 for the
  same two cells, what the session's remaining 20 minutes buy (6 dof).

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
ALL_BOUNDS = [(float(HEIGHTS[0]), float(HEIGHTS[-1])), (float(ALL_LENGTHS[0]), float(ALL_LENGTHS[-1]))]  # the 40 cells'
CFL = {"solver.dt": 1.25e-3, "solver.dt_control": "cfl"}  # design_search.py's fine levels
LEVEL = {0.03: {"solver.dt": 1.5e-3, "baffles.0.thickness": 0.015}, 0.02: {"solver.dt": 1.0e-3, "baffles.0.thickness": 0.014},
         0.014: {**CFL, "baffles.0.thickness": 0.014}, 0.01: {**CFL, "baffles.0.thickness": 0.014}}
COARSER = {0.014: 0.02, 0.01: 0.014}  # refine: a level and the level whose answer seeds its first round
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


def neighbours(c: int, nl: int) -> list[int]:
    """The 4-neighbours (lower, higher, shorter, longer) of cell index c on the HEIGHTS x nl
    lengths grid (row-major), those inside it."""
    bi, bj = divmod(c, nl)
    return [ii * nl + jj for ii, jj in ((bi - 1, bj), (bi + 1, bj), (bi, bj - 1), (bi, bj + 1))
            if 0 <= ii < len(HEIGHTS) and 0 <= jj < nl]


def next_cells(s, cells, l0: float, run, missing, p_min, seed: int) -> list[int]:
    """The next SUR_Q cells to run: the declared best's ``missing`` neighbours first, then batch
    Thompson sampling (seed) at l0 over the cells not run; if no draw votes for one, the cell not
    run of highest minimiser probability p_min (C,)."""
    from mpsjax import surrogate

    nxt = missing[:SUR_Q]
    if len(nxt) < SUR_Q:
        ex = run.copy()
        ex[nxt] = True
        nxt += surrogate.thompson_batch(s, cells, l0, SUR_Q - len(nxt), exclude=ex, seed=seed)
    return nxt or [int(np.flatnonzero(~run)[np.argmax(p_min[~run])])]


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
        missing = [c for c in neighbours(best, nl) if not run[c]]
        p_unrun = float(p_min[~run].sum())
        stop = (p_unrun < SUR_STOP and not missing) or run.all()
        trace.append({"members": n_members, "cells_run": int(run.sum()), "best": cells[best].tolist(),
                      "best_mean": float(mu[best]), "best_not_ruled_out": bool(keep[best]),
                      "best_is_grid_best": best == int(np.ravel_multi_index(truth["best"], truth["keep"].shape)),
                      "p_minimiser_not_run": p_unrun, "missing_neighbours": len(missing), "stop": bool(stop)})
        if stop:
            break
        nxt = next_cells(s, cells, l0, run, missing, p_min, seed + 1000 * len(trace))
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
    res = surrogate_search(cells, members, OPT_SPEC, ALL_BOUNDS, len(ALL_LENGTHS), LIVE_START, truth, evaluate=evaluate, l0=a.l0)
    calls = {(r["round"], r["plate_base_m"]): r["chunk_wall_s"] for r in done}  # one wall time per batched call
    res["seeds"], res["wall_s"], res["calls"] = list(LIVE_SEEDS), float(sum(calls.values())), len(calls)
    with open(OUT / f"surrogate_live_l0_{a.l0:g}.json", "w") as fh:
        json.dump(res, fh, indent=1)
    print(json.dumps({k: v for k, v in res.items() if k != "trace"}), flush=True)


REFINE_SEEDS, REFINE_ROUNDS = (1, 2), 3  # refine: realisations, and rounds after the first at most
CONFIRM_MORE_SEEDS = (3, 4)  # confirm --more: two more realisations of the same two cells


def level_rows(l0: float) -> list[dict]:
    """Every member row at level l0 (m): the grid's (all lengths) and refine's, each with its 'l0'."""
    rows = committed_rows(OUT / f"grid_l0_{l0:g}.csv") + step_rows("refine", l0)
    return [{**r, "l0": l0} for r in rows]


def levels_from(coarse: float) -> dict:
    """{l0: rows} of every level at or coarser than ``coarse`` (m), coarsest first (level_rows)."""
    return {lv: level_rows(lv) for lv in sorted(LEVEL, reverse=True) if lv >= coarse}


def step_rows(tag: str, l0: float) -> list[dict]:
    """The committed member rows of step ``tag`` ('refine' or 'confirm') at l0 (numbers as
    floats, 'round' an int); [] if none."""
    return [{**r, "round": int(r["round"])} for r in committed_rows(OUT / f"{tag}_l0_{l0:g}.csv")]


def first_cells(cells, rows, lengths) -> list[int]:
    """Round 0 of refine: the cells (indices into ``cells``) of the coarser level's answer for
    OPT_SPEC over its ``rows``: those not ruled out and the 4-neighbours of its best."""
    g = grid_answer(rows, OPT_SPEC, lengths)
    L = g["keep"].shape[1]
    pick = {i * L + j for i, j in np.argwhere(g["keep"])}
    pick |= set(neighbours(int(np.ravel_multi_index(g["best"], g["keep"].shape)), L))
    return sorted(int(c) for c in pick)


def level_fit(cells, rows_by_level, spec: str, bounds):
    """The surrogate over (height, length, ln l0) fitted to every ok member of every level
    (rows_by_level: {l0: rows}), each level's noise its pooled variance over seeds."""
    from mpsjax import search, surrogate

    X, l0s, y, nv = [], [], [], []
    for l0, rows in rows_by_level.items():
        ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r[spec])]
        t = search.level_table([{**r, "value": cell_index(cells, r)} for r in ok], spec)
        X += [[r["height"], r["length"]] for r in ok]
        l0s += [l0] * len(ok)
        y += [r[spec] for r in ok]
        nv += [t["pooled_std"] ** 2] * len(ok)
    return surrogate.fit(X, l0s, y, nv, bounds, pad=16)


def cmd_refine(a) -> None:
    """The next level of the two-parameter question (the docstring's rules): round 0 the coarser
    level's answer, then rounds chosen by the two-level surrogate at this l0, each round's cells
    run as one batch per plate length (its own build, a fresh Problem), cached per batch in
    --work, the members written to results/design_2d/refine_l0_<l0>.csv as they come."""
    if a.l0 not in COARSER:
        raise SystemExit(f"refine: --l0 must be one of {sorted(COARSER)} (a level with a coarser one), got {a.l0:g}")
    coarse = COARSER[a.l0]
    data = levels_from(coarse)
    if not has_lengths(data.get(0.02, []), ALL_LENGTHS):
        raise SystemExit("refine: needs the l0 = 0.02 grid over 0.24-0.45 m (grid --l0 0.02, then grid --l0 0.02 --long)")
    cells, _ = cells_of([], ALL_LENGTHS)
    os.makedirs(a.work, exist_ok=True)
    OUT.mkdir(parents=True, exist_ok=True)
    csv_path = OUT / f"refine_l0_{a.l0:g}.csv"
    fine: list[dict] = []

    def evaluate(idx, rnd):
        run_cells(a, cells, idx, rnd, "refine", fine, csv_path)

    refine_search(cells, data, coarse, a.l0, evaluate, fine, OUT / f"refine_l0_{a.l0:g}.json")


def run_cells(a, cells, idx, rnd: int, tag: str, rows: list, csv_path, seeds=REFINE_SEEDS) -> None:
    """Run cells ``idx`` (indices into ``cells``) at --l0 with ``seeds``, one batch per plate
    length (each length its own config plate, a fresh Problem), cached in --work as
    <tag>_l0_<l0>_r<rnd>_L<length>.json; append their rows (with 'round') to ``rows`` and write
    them all to ``csv_path`` after each batch."""
    from mpsjax import objectives, problem

    for L in sorted({float(cells[i][1]) for i in idx}):
        mine = [i for i in idx if abs(cells[i][1] - L) < 1e-9]
        cache = os.path.join(a.work, f"{tag}_l0_{a.l0:g}_r{rnd}_L{L:g}.json")
        if os.path.exists(cache):
            part = json.load(open(cache))
        else:
            cfg = scene(a.l0, L)
            objs = [objectives.parse(cfg, sp) for sp in SPECS]
            rws = np.array([[*cells[i], sd] for i in mine for sd in seeds])
            part = run_chunk({"prob": problem.build(cfg)}, KEYS, objs, rws, L, cache, a.progress)
        rows.extend({**r, "round": rnd} for r in part)
        _common.write_csv(rows, csv_path)
        print(f"{tag} l0 {a.l0:g} round {rnd}: length {L:g}, heights {[float(cells[i][0]) for i in mine]}, "
              f"{len(part)} members in {part[0]['chunk_wall_s']:.0f} s", flush=True)


def confirm_cells(cells, rows) -> list[int]:
    """The confirm step's cells (indices into ``cells``): among the cells run in ``rows`` (a
    level's members), the lowest mean of OPT_SPEC, and the lowest at any other height."""
    g = grid_answer(rows, OPT_SPEC, ALL_LENGTHS)
    return [int(np.ravel_multi_index(c, g["means"].shape)) for c in (g["best"], other_height_best(g))]


def other_height_best(g) -> tuple[int, int]:
    """(height, length) indices of the lowest cell run, among grid_answer ``g``'s, at a height
    other than its best's."""
    m = np.where(np.isfinite(g["means"]), g["means"], np.inf)
    m[g["best"][0]] = np.inf
    return tuple(int(k) for k in np.unravel_index(int(np.argmin(m)), m.shape))


def cmd_confirm(a) -> None:
    """The finest level's check (the docstring's rules): the coarser level's best cell for
    OPT_SPEC and its best at another height, seeds 1 and 2 (and 3, 4 with --more), at --l0."""
    if a.l0 not in COARSER:
        raise SystemExit(f"confirm: --l0 must be one of {sorted(COARSER)} (a level with a coarser one), got {a.l0:g}")
    coarse = step_rows("refine", COARSER[a.l0])
    if not coarse:
        raise SystemExit(f"confirm: needs the refine step at l0 = {COARSER[a.l0]:g} first")
    cells, _ = cells_of([], ALL_LENGTHS)
    os.makedirs(a.work, exist_ok=True)
    rows: list[dict] = []
    pick, csv_path = confirm_cells(cells, coarse), OUT / f"confirm_l0_{a.l0:g}.csv"
    run_cells(a, cells, pick, 0, "confirm", rows, csv_path)
    if a.more:  # round 1: the same cells, CONFIRM_MORE_SEEDS
        run_cells(a, cells, pick, 1, "confirm", rows, csv_path, seeds=CONFIRM_MORE_SEEDS)


def refine_search(cells, data, coarse: float, l0: float, evaluate, fine: list, path=None) -> list[dict]:
    """The refine rounds (the docstring's rules) at level l0 over ``cells`` (C, 2): data {l0: rows}
    of the coarser levels, coarse the one whose answer is round 0; evaluate(cell indices, round)
    runs those cells at l0 and appends their rows to ``fine``.  Returns the trace (one dict a
    round), also written to ``path`` (JSON) after every round."""
    from mpsjax import surrogate

    nl = len(ALL_LENGTHS)
    evaluate(first_cells(cells, data[coarse], ALL_LENGTHS), 0)
    trace, rnd = [], 0
    while True:
        run = np.zeros(len(cells), bool)
        run[[cell_index(cells, r) for r in fine]] = True
        s = level_fit(cells, {**data, l0: fine}, OPT_SPEC, ALL_BOUNDS)
        mu, sd = surrogate.predict(s, cells, l0)
        p_min = surrogate.minimiser_probability(s, cells, l0, seed=rnd)
        best = int(np.flatnonzero(run)[np.argmin(mu[run])])
        missing = [c for c in neighbours(best, nl) if not run[c]]
        p_unrun = float(p_min[~run].sum())
        stop = (p_unrun < SUR_STOP and not missing) or run.all() or rnd >= REFINE_ROUNDS
        trace.append({"round": rnd, "members": len(fine), "cells_run": int(run.sum()), "best": cells[best].tolist(),
                      "best_mean": float(mu[best]), "best_sd": float(sd[best]), "p_minimiser_not_run": p_unrun,
                      "most_probable_not_run": cells[int(np.flatnonzero(~run)[np.argmax(p_min[~run])])].tolist() if (~run).any() else None,
                      "missing_neighbours": len(missing), "stop": bool(stop),
                      "why": ("stop rule" if p_unrun < SUR_STOP and not missing else "every cell run" if run.all()
                              else "round budget" if rnd >= REFINE_ROUNDS else ""),
                      "hyper": s.hyper})
        print(f"refine l0 {l0:g} after round {rnd}: {len(fine)} members, best {cells[best].tolist()} "
              f"({mu[best]:.0f} +- {sd[best]:.0f} Pa), P(minimiser not run) {p_unrun:.3f}, missing neighbours {len(missing)}", flush=True)
        if path is not None:
            with open(path, "w") as fh:
                json.dump({"l0": l0, "coarser": coarse, "seeds": list(REFINE_SEEDS), "max_rounds": REFINE_ROUNDS,
                           "stop_p_unrun": SUR_STOP, "cells_per_round": SUR_Q, "trace": trace}, fh, indent=1)
        if stop:
            return trace
        nxt = next_cells(s, cells, l0, run, missing, p_min, 1000 + rnd)
        rnd += 1
        evaluate(sorted(nxt), rnd)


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


def batch_walls(rows) -> dict:
    """Wall time (s) of each batched call among grid or refine member rows (one call per plate
    length, and per round for refine): {(round, plate build, length): s}."""
    return {(r.get("round", 0), r["plate_base_m"], r["length"]): r["chunk_wall_s"] for r in rows}


def refine_section(l0: float) -> list[str]:
    """The refine step's level: its rounds, the answer per objective over the cells it ran, the
    surrogate's view of the cells it did not, what holds at both levels, and its cost."""
    from mpsjax import search, surrogate

    jpath = OUT / f"refine_l0_{l0:g}.json"
    if not jpath.exists():
        return []
    res = json.load(open(jpath))
    coarse = res["coarser"]
    fine = [{**r, "l0": l0} for r in step_rows("refine", l0)]
    data = levels_from(coarse)
    cells, _ = cells_of([], ALL_LENGTHS)
    run = np.zeros(len(cells), bool)
    run[[cell_index(cells, r) for r in fine]] = True
    fw = batch_walls(fine)
    cw = batch_walls(data[coarse])
    fine_per, coarse_per = sum(fw.values()) / len(fine), sum(cw.values()) / len(data[coarse])  # s per member-run
    tr = [{"round": t["round"], "member-runs": t["members"], "cells run": t["cells_run"],
           "declared best (h, L), m": f"({t['best'][0]:.3f}, {t['best'][1]:.2f})",
           "its posterior mean, Pa": f"{t['best_mean']:.0f} +- {t['best_sd']:.0f}",
           "P(minimiser not run)": f"{t['p_minimiser_not_run']:.3f}",
           "most probable cell not run": "-" if not t["most_probable_not_run"] else f"({t['most_probable_not_run'][0]:.3f}, {t['most_probable_not_run'][1]:.2f})",
           "missing neighbours": t["missing_neighbours"], "stop": t["why"] or "-"} for t in res["trace"]]
    lines = [f"# The next level: l0 = {l0:g} (refine)", "",
             f"`python experiments/design_2d.py refine --l0 {l0:g}` (rules in the script's docstring, written before running): "
             f"round 0 runs the l0 = {coarse:g} answer for {OPT_SPEC} (its cells not ruled out and its best's 4-neighbours), later rounds "
             f"what the surrogate over (height, length, ln l0), fitted to every level run, asks for at l0 = {l0:g}. "
             f"{len(fine)} member-runs (seeds {', '.join(map(str, res['seeds']))}, {int(run.sum())} cells, "
             f"{sum(r['status'] != 'ok' for r in fine)} not ok) in {sum(fw.values()):.0f} s ({len(fw)} batched calls, one per plate length "
             f"and round, each length its own build, a fresh Problem each; 2 cores, as run: docs/design.md says what ran beside): {fine_per:.0f} s per member-run, "
             f"against {coarse_per:.0f} s at l0 = {coarse:g}.", "", _common.markdown_table(tr), ""]
    both = []
    for spec in SPECS:
        g = grid_answer(fine, spec, ALL_LENGTHS)
        gc = grid_answer(data[coarse], spec, ALL_LENGTHS)
        sfit = level_fit(cells, {**data, l0: fine}, spec, ALL_BOUNDS)
        p_min = surrogate.minimiser_probability(sfit, cells, l0, seed=0)
        i, j = g["best"]
        ci, cj = gc["best"]
        nl = len(ALL_LENGTHS)
        cell = lambda ii, jj: ("-" if not np.isfinite(g["means"][ii, jj]) else  # noqa: E731
                               f"{g['means'][ii, jj]:.0f}" + (" *" if g["keep"][ii, jj] else ""))
        table = [{"height, m": f"{h:.3f}", **{f"L = {L:.2f}": cell(ii, jj) for jj, L in enumerate(ALL_LENGTHS)}}
                 for ii, h in enumerate(HEIGHTS)]
        nb = []
        for name, (ii, jj) in (("lower", (i - 1, j)), ("higher", (i + 1, j)), ("shorter", (i, j - 1)), ("longer", (i, j + 1))):
            if not (0 <= ii < len(HEIGHTS) and 0 <= jj < nl):
                nb.append(f"{name}: on the bound")
            elif not np.isfinite(g["means"][ii, jj]):
                nb.append(f"{name}: not run")
            else:
                d = g["means"][ii, jj] - g["means"][i, j]
                se = g["std"] * math.sqrt(1 / g["counts"][i, j] + 1 / g["counts"][ii, jj])
                nb.append(f"{name}: {d:+.0f} Pa (z {d / se:+.1f})")
        mp = int(np.flatnonzero(~run)[np.argmax(p_min[~run])]) if (~run).any() else None
        lines += [f"## {spec} at l0 = {l0:g}", "",
                  f"Best cell run: height {HEIGHTS[i]:.3f} m, length {ALL_LENGTHS[j]:.2f} m, {g['means'][i, j]:.0f} +- {g['half'][i, j]:.0f} Pa "
                  f"(95 %, {int(g['counts'][i, j])} seeds; pooled std {g['std']:.0f} Pa on {g['dof']} dof). Not ruled out among the cells run "
                  f"(marked *): {int(g['keep'].sum())} of {int(run.sum())}. Its neighbours: {'; '.join(nb)}. The surrogate (every level, "
                  f"fitted to {spec}): P(the l0 = {l0:g} minimiser is a cell not run) = {float(p_min[~run].sum()):.3f}"
                  + (f", the most probable of them ({cells[mp][0]:.3f}, {cells[mp][1]:.2f}) at {p_min[mp]:.3f}." if mp is not None else "."),
                  "", _common.markdown_table(table), ""]
        oi, oj = other_height_best(g)
        gap = float(g["means"][oi, oj] - g["means"][i, j])
        shared = run & np.isfinite(gc["means"].ravel())
        shift = (g["means"].ravel()[shared] / gc["means"].ravel()[shared] - 1) * 100
        both.append({"objective": spec, f"best at {coarse:g}": f"({HEIGHTS[ci]:.3f}, {ALL_LENGTHS[cj]:.2f})",
                     f"best at {l0:g}": f"({HEIGHTS[i]:.3f}, {ALL_LENGTHS[j]:.2f})",
                     f"{coarse:g}'s best not ruled out at {l0:g}": "yes" if g["keep"][ci, cj] else ("not run" if not run[ci * nl + cj] else "no"),
                     f"{l0:g}'s best not ruled out at {coarse:g}": "yes" if gc["keep"][i, j] else "no",
                     f"cells run at both: {l0:g} against {coarse:g}, %": f"{np.mean(shift):+.1f} mean [{np.min(shift):+.1f}, {np.max(shift):+.1f}]",
                     f"best's mean {coarse:g} -> {l0:g}, Pa": f"{np.nanmin(gc['means']):.0f} -> {g['means'][i, j]:.0f}",
                     f"best at another height, {l0:g}": f"({HEIGHTS[oi]:.3f}, {ALL_LENGTHS[oj]:.2f}): {gap:+.0f} Pa",
                     "seeds a cell for se <= that gap / 3": search.seeds_needed(g["std"], gap)})
    n_grid = len(cells) * len(SEEDS)
    walls = {lv: sum(batch_walls(rows).values()) for lv, rows in data.items() if rows}
    lines += [f"## What holds at l0 = {coarse:g} and {l0:g}", "", _common.markdown_table(both), "",
              f"Cost: this level's {len(fine)} member-runs ({sum(fw.values()):.0f} s) on top of the coarser levels' "
              + ", ".join(f"{len(data[lv])} at l0 = {lv:g} ({w:.0f} s, as run)" for lv, w in walls.items())
              + f" that the surrogate was fitted to: {len(fine) + sum(walls.values()) / fine_per:.0f} member-runs at this level's "
              f"pace in all, against {n_grid} for the {len(cells)}-cell grid at l0 = {l0:g} with {len(SEEDS)} seeds "
              f"(about {n_grid * fine_per:.0f} s at the same pace; a count, not a run). "
              + ("The search stopped on its round budget, not its rule, so it did not reach the confidence that the grid's "
                 "count stands for." if res["trace"][-1]["why"] == "round budget" else f"The search stopped: {res['trace'][-1]['why']}."),
              ""]
    return lines


def confirm_section(l0: float) -> list[str]:
    """The confirm step at l0: its two cells at every level that ran them, and their order."""
    from mpsjax import search

    rows = step_rows("confirm", l0)
    if not rows:
        return []
    more = any(r["round"] for r in rows)  # --more ran
    coarse = COARSER[l0]
    cells, _ = cells_of([], ALL_LENGTHS)
    pick = confirm_cells(cells, step_rows("refine", coarse))  # the coarser level's best, then its best at another height
    levels = {**levels_from(coarse), l0: rows}  # a level without both cells is left out
    walls = batch_walls(rows)
    lines = [f"# The finest level: l0 = {l0:g} (confirm)", "",
             f"`python experiments/design_2d.py confirm --l0 {l0:g}" + (" --more" if more else "")
             + f"` (rules in the script's docstring: the cells chosen before the l0 = {coarse:g} answer was read"
             + (f", seeds {', '.join(map(str, CONFIRM_MORE_SEEDS))} added after the first two tied" if more else "")
             + f"): the l0 = {coarse:g} members' lowest cell for {OPT_SPEC} and their lowest at "
             f"another height, seeds {', '.join(map(str, sorted({r['seed'] for r in rows})))}; {len(rows)} member-runs "
             f"({sum(r['status'] != 'ok' for r in rows)} not ok) in {sum(walls.values()):.0f} s ({len(walls)} batched calls; 2 cores, "
             f"as run: docs/design.md says what ran beside): {sum(walls.values()) / len(rows):.0f} s per member-run. Means over each level's seeds; the difference is the "
             f"second cell (the other height) minus the first (the l0 = {coarse:g} best), z on the level's pooled std over every cell it ran (at l0 = {l0:g} the two cells only: few dof).", ""]
    for spec in SPECS:
        out = []
        for lv, lr in levels.items():
            sub = [r for r in lr if cell_index(cells, r) in pick and r["status"] == "ok"] if lr else []
            if {cell_index(cells, r) for r in sub} != set(pick):
                continue
            g = grid_answer(lr, spec, ALL_LENGTHS)  # the two cells' means and the level's pooled std over every cell it ran
            means, counts = g["means"].ravel()[pick], g["counts"].ravel()[pick]
            d = means[1] - means[0]
            se = g["std"] * math.sqrt(1 / counts[0] + 1 / counts[1])
            out.append({"l0, m": f"{lv:g}", **{f"({cells[c][0]:.3f}, {cells[c][1]:.2f}), Pa": f"{means[k]:.0f}" for k, c in enumerate(pick)},
                        "difference, Pa": f"{d:+.0f}", "z": f"{d / se:+.1f}" if se > 0 else "-",
                        "pooled std, Pa (dof)": f"{g['std']:.0f} ({g['dof']})",
                        "seeds a cell for se <= the difference / 3": search.seeds_needed(g["std"], abs(d))})
        lines += [f"## {spec}", "", _common.markdown_table(out), ""]
    return lines


def cmd_analyse(a) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gpath, opath = OUT / f"grid_l0_{a.l0:g}.csv", OUT / f"optimize_l0_{a.l0:g}.json"
    if not gpath.exists() and ((OUT / f"refine_l0_{a.l0:g}.json").exists() or (OUT / f"confirm_l0_{a.l0:g}.csv").exists()):
        text = "\n".join([f"# Two design parameters at l0 = {a.l0:g} (written by `python experiments/design_2d.py analyse --l0 {a.l0:g}`)",
                          "", "Case 2 (the study form, 10 s, float32); the coarser levels' grids are in README_l0_0.02.md.", ""]
                         + refine_section(a.l0) + confirm_section(a.l0)) + "\n"
        (OUT / f"README_l0_{a.l0:g}.md").write_text(text)
        print(text)
        return 0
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
    ap.add_argument("step", choices=["grid", "optimize", "surrogate", "surrogate_live", "replay_check", "refine", "confirm", "analyse"])
    ap.add_argument("--l0", type=float, default=0.03, choices=sorted(LEVEL), help="particle spacing, m (default %(default)s)")
    ap.add_argument("--progress", action="store_true", help="progress bars on stderr")
    ap.add_argument("--cached-only", action="store_true", help="grid: write the CSV from the lengths already run, run none")
    ap.add_argument("--grid", choices=["0.24-0.36", "0.24-0.45"], help="surrogate: replay over this grid only (m of length)")
    ap.add_argument("--long", action="store_true", help="grid: the long plates (0.39-0.45 m) and the stretch check")
    ap.add_argument("--more", action="store_true", help="confirm: seeds 3 and 4 too, for the same two cells")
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
    {"grid": cmd_grid, "optimize": cmd_optimize, "replay_check": cmd_replay_check, "surrogate_live": cmd_surrogate_live,
     "refine": cmd_refine, "confirm": cmd_confirm}[a.step](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
