"""experiments/design_2d.py's surrogate search, replayed over synthetic grid cells.

Reference: an analytic bowl over (height, length) with its minimum on one cell of the grid
(0.25 m, 0.42 m), seeded noise of 20 Pa per member against 120-500 Pa between the best cell and
its neighbours; a search that ignored its surrogate, or stopped before bracketing, would not stop
on that cell in fewer member-runs than the grid."""
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))

import design_2d as d2  # noqa: E402


def test_latin_cells_spread_over_heights_and_lengths():
    for seed in range(5):
        cells = d2.latin_cells(5, 8, 5, seed)
        hi, li = np.divmod(cells, 8)
        assert sorted(hi) == [0, 1, 2, 3, 4]  # each height once
        assert sorted(li) == [0, 2, 4, 5, 7]  # five lengths spread over the eight
    assert d2.latin_cells(5, 8, 5, 0) != d2.latin_cells(5, 8, 5, 1)


def synthetic_rows(rng):
    spec = "combined:P1+P2"
    rows = []
    for h in d2.HEIGHTS:
        for L in d2.ALL_LENGTHS:
            J = 3500 + 2.0e5 * (h - 0.25) ** 2 + 2.0e4 * (L - 0.42) ** 2
            rows += [{"height": float(h), "length": float(L), "seed": s, "status": "ok",
                      **{sp: J + rng.normal(0, 20) for sp in d2.SPECS if sp == spec},
                      **{sp: 0.0 for sp in d2.SPECS if sp != spec}} for s in d2.SEEDS]
    return rows, spec


@pytest.mark.slow  # about a minute of GP fits on 2 cores
def test_surrogate_search_stops_on_the_minimum_in_fewer_runs_than_the_grid():
    rows, spec = synthetic_rows(np.random.default_rng(0))
    cells, members = d2.cells_of(rows, d2.ALL_LENGTHS)
    truth = d2.grid_answer(rows, spec, d2.ALL_LENGTHS)
    assert (d2.HEIGHTS[truth["best"][0]], d2.ALL_LENGTHS[truth["best"][1]]) == (0.25, 0.42)
    bounds = [(0.20, 0.30), (0.24, 0.45)]
    res = d2.surrogate_search(cells, members, spec, bounds, len(d2.ALL_LENGTHS), 0, truth)
    assert res["final_is_grid_best"], res["final_best"]
    assert res["stop_members"] < len(rows)  # the grid: 80 member-runs
    last = res["trace"][-1]
    assert last["stop"] and last["missing_neighbours"] == 0 and last["p_minimiser_not_run"] < d2.SUR_STOP
    assert [t["members"] for t in res["trace"]] == sorted({t["members"] for t in res["trace"]})  # grows every round


@pytest.mark.slow  # about a minute of GP fits on 2 cores
def test_a_live_search_asks_for_exactly_the_cells_it_reads():
    rows, spec = synthetic_rows(np.random.default_rng(1))
    cells, full = d2.cells_of(rows, d2.ALL_LENGTHS)
    truth = d2.grid_answer(rows, spec, d2.ALL_LENGTHS)
    bounds = [(0.20, 0.30), (0.24, 0.45)]
    live = [[] for _ in cells]
    asked = []

    def evaluate(idx):
        assert not any(live[i] for i in idx)  # never a cell twice
        asked.extend(idx)
        for i in idx:
            live[i] = list(full[i])

    res = d2.surrogate_search(cells, live, spec, bounds, len(d2.ALL_LENGTHS), 2, truth, evaluate=evaluate)
    replay = d2.surrogate_search(cells, full, spec, bounds, len(d2.ALL_LENGTHS), 2, truth)
    assert res["trace"] == replay["trace"]  # the same decisions from the same members
    assert 2 * len(asked) == res["stop_members"]


def bowl(h, L, h0=0.25, L0=0.42, scale=1.0):
    """The synthetic objective, Pa: a bowl over (height, length), m, with its minimum at (h0, L0)."""
    return scale * (3500 + 2.0e5 * (h - h0) ** 2 + 2.0e4 * (L - L0) ** 2)


def test_refine_starts_from_the_coarse_answer_and_its_neighbours():
    rows, spec = synthetic_rows(np.random.default_rng(0))
    cells, _ = d2.cells_of([], d2.ALL_LENGTHS)
    first = {tuple(np.round(cells[i], 6)) for i in d2.first_cells(cells, rows, d2.ALL_LENGTHS)}
    keep = d2.grid_answer(rows, spec, d2.ALL_LENGTHS)["keep"]
    assert {(0.25, 0.42), (0.225, 0.42), (0.275, 0.42), (0.25, 0.39), (0.25, 0.45)} <= first  # the best and its 4-neighbours
    assert len(first) == len({*map(tuple, np.argwhere(keep))} | {(1, 6), (3, 6), (2, 5), (2, 7)})  # and the not-ruled-out, no more
    assert (0.2, 0.24) not in first


@pytest.mark.slow  # a few GP fits over two levels, about a minute on 2 cores
def test_refine_follows_the_fine_level_when_its_minimum_moves():
    """The coarse level (l0 = 0.02) has its minimum at (0.25, 0.42) m; the fine one (0.014) sits
    5 % higher with its minimum two lengths shorter, (0.25, 0.36) m, outside round 0's cells: the
    search must walk there through the declared best's neighbours and stop with them run."""
    rng = np.random.default_rng(3)
    coarse, spec = synthetic_rows(rng)
    cells, _ = d2.cells_of([], d2.ALL_LENGTHS)
    fine, asked = [], []

    def evaluate(idx, rnd):
        asked.append(list(idx))
        for i in idx:
            h, L = cells[i]
            fine.extend({"height": float(h), "length": float(L), "seed": s, "status": "ok", "round": rnd,
                         **{sp: 0.0 for sp in d2.SPECS}, spec: bowl(h, L, L0=0.36, scale=1.05) + rng.normal(0, 20)}
                        for s in d2.REFINE_SEEDS)

    trace = d2.refine_search(cells, {0.02: coarse}, 0.02, 0.014, evaluate, fine)
    assert tuple(np.round(trace[-1]["best"], 6)) == (0.25, 0.36), trace[-1]
    assert trace[-1]["missing_neighbours"] == 0
    assert len(trace) <= d2.REFINE_ROUNDS + 1
    assert len({i for a in asked for i in a}) == sum(map(len, asked))  # no cell run twice
    assert trace[-1]["members"] == len(fine) < 2 * len(cells)  # fewer than the fine grid's member-runs


def test_confirm_takes_the_best_cell_and_the_best_of_another_height():
    cells, _ = d2.cells_of([], d2.ALL_LENGTHS)
    spec = "combined:P1+P2"
    run = {(0.25, 0.45): 3700.0, (0.25, 0.42): 3750.0, (0.275, 0.24): 3890.0, (0.275, 0.45): 3920.0, (0.225, 0.45): 4790.0}
    rows = [{"height": h, "length": L, "seed": s, "status": "ok", **{sp: 0.0 for sp in d2.SPECS}, spec: J + (-1) ** s * 10}
            for (h, L), J in run.items() for s in (1, 2)]
    got = [tuple(np.round(cells[i], 6)) for i in d2.confirm_cells(cells, rows)]
    assert got == [(0.25, 0.45), (0.275, 0.24)]  # not (0.25, 0.42): the same height as the best
