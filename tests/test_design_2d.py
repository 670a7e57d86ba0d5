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
