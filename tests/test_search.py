"""The multi-fidelity search (mpsjax.search): its statistics and decisions on synthetic
members, the level loop and its resumption with the member runs replaced by a known landscape,
and (slow) one real two-level search of a small tank.

Reference: the analytic landscape of the synthetic members (a minimum at a known height, a
level shift, seeded noise of known spread) and hand-computed values of the rules."""
import math
import os

import numpy as np
import pytest

from mpsjax import search

BOUNDS = (0.05, 0.30)
GRID = np.round(np.linspace(*BOUNDS, 31), 6)
COARSE = np.round(np.linspace(*BOUNDS, 16), 6)
STEP = float(COARSE[1] - COARSE[0])


def truth(h, l0):
    return 3000.0 + 4.0e4 * (h - 0.2) ** 2 + 200.0 * math.log(0.03 / l0)


def rows_of(values, seeds, l0=0.03, noise=20.0, spec="J", round_=0):
    rng = np.random.default_rng(int(1e6 * l0) + round_)
    return [{"l0": l0, "value": float(v), "seed": s, "round": round_, "status": "ok",
             spec: truth(v, l0) + rng.normal(0, noise)} for v in values for s in seeds]


def test_rules_by_hand():
    assert search.contenders([1, 2, 5], [3, 4, 9]).tolist() == [True, True, False]
    assert search.seeds_needed(30.0, 30.0) == 9  # se <= gap / 3: (30 / 10)^2
    assert search.seeds_needed(30.0, 90.0) == 1
    assert search.seeds_needed(30.0, 0.0) > 1000
    assert search.neighbours([0.1, 0.2, 0.3], 0.2) == (0.1, 0.3)
    assert search.neighbours([0.1, 0.2], 0.2) == (0.1, None)
    assert search.t975(3) == pytest.approx(3.182) and search.t975(0) == math.inf


def test_answer_reports_the_bracket_and_the_seeds_it_needs():
    rows = rows_of(COARSE, [1, 2, 3])
    a = search.answer(rows, "J", BOUNDS)
    assert abs(a["best"] - 0.2) <= STEP + 1e-9
    assert a["bracketed"] and a["below"]["value"] < a["best"] < a["above"]["value"]
    assert a["dof"] == 16 * 2 and 5 < a["pooled_std"] < 40
    assert a["seeds_needed"] == search.seeds_needed(a["pooled_std"], a["decided_gap"])
    assert a["best"] in a["not_ruled_out"] and 0.05 not in a["not_ruled_out"]
    edge = search.answer(rows_of([0.25, 0.3], [1, 2]), "J", BOUNDS)  # best at an end: not bracketed
    assert edge["best"] == 0.25 and edge["below"] is None and not edge["bracketed"]


def test_plan_round_adds_a_missing_neighbour_then_seeds():
    lv = search.Level(0.02, None, seeds=2, max_heights=5, max_seeds=4, max_rounds=3)
    rows = rows_of([0.15, 0.183333, 0.2], [1, 2], l0=0.02)  # best 0.2: nothing evaluated above it
    p = search.plan_round(rows, lv, ["J"], GRID, STEP, BOUNDS, 1)
    assert p["values"] == [search.snap(0.2 + STEP, GRID)] and "bracket" in p["why"]
    rows += rows_of(p["values"], [1, 2], l0=0.02, round_=1)
    p = search.plan_round(rows, lv, ["J"], GRID, STEP, BOUNDS, 2)
    assert p is not None and "seeds" in p["why"]
    assert all(s == [3, 4] for s in p["seeds"].values())  # topped up to max_seeds, new seed numbers
    assert search.plan_round(rows, lv, ["J"], GRID, STEP, BOUNDS, 3) is None  # max_rounds


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_plan_level_runs_the_contenders_and_brackets_the_predicted_best():
    prior = rows_of(COARSE, [1, 2, 3])
    lv = search.Level(0.02, None, seeds=2, max_heights=5)
    plan = search.plan_level(prior, lv, ["J"], GRID, STEP, BOUNDS)
    v = plan["values"]
    assert 3 <= len(v) <= 5 and min(v) < 0.2 < max(v)
    assert all(abs(x - 0.2) <= 0.05 for x in v)  # far heights are ruled out by the coarse level
    p_min = np.array(plan["predictions"]["J"]["p_min"])
    assert abs(GRID[np.argmax(p_min)] - 0.2) <= STEP + 1e-9
    assert p_min[0] < p_min.max() / 10 and p_min[-1] < p_min.max() / 4  # the ends are unlikely minimisers
    assert sum(plan["predictions"]["J"]["contender"]) < len(GRID)


def test_run_resumes_level_by_level(tmp_path, monkeypatch):
    calls = []

    def fake_round(level, key, values, seeds, out, progress):
        calls.append((level.l0, tuple(values)))
        return [(level.l0, tuple(values), {x: tuple(seeds[x]) for x in values})]

    def fake_rows(d, objs, l0, round_):
        _, values, seeds = d
        rng = np.random.default_rng(len(values) + round_)
        return [{"l0": l0, "value": x, "seed": s, "round": round_, "status": "ok",
                 **{k: truth(x, l0) + rng.normal(0, 20.0) for k in objs}} for x in values for s in seeds[x]]

    monkeypatch.setattr(search, "_run_round", fake_round)
    monkeypatch.setattr(search, "member_rows", fake_rows)
    from scenes import design_config

    cfg = design_config()
    spec = "mean:P1"
    levels = [search.Level(0.03, cfg, 3, 16, 4, 2), search.Level(0.02, cfg, 2, 4, 3, 2)]
    a = search.run(levels, "baffles.0.height", [spec], GRID, BOUNDS, STEP, str(tmp_path / "runs"), str(tmp_path / "out"),
                   coarse_grid=COARSE, log=lambda s: None)
    assert os.path.isfile(tmp_path / "out" / "levels" / "l0_0.03.csv") and os.path.isfile(tmp_path / "out" / "levels" / "l0_0.02.csv")
    fine = search.answer(a["levels"][1]["rows"], spec, BOUNDS)
    assert abs(fine["best"] - 0.2) <= STEP + 1e-9 and fine["below"] and fine["above"]
    n_calls = len(calls)
    b = search.run(levels, "baffles.0.height", [spec], GRID, BOUNDS, STEP, str(tmp_path / "runs"), str(tmp_path / "out"),
                   coarse_grid=COARSE, log=lambda s: None)
    assert len(calls) == n_calls  # both levels read back: nothing rerun
    assert b["levels"][1]["plan"]["values"] == a["levels"][1]["plan"]["values"]
    assert [r["value"] for r in b["levels"][1]["rows"]] == pytest.approx([r["value"] for r in a["levels"][1]["rows"]])
    with pytest.raises(search.ConfigError, match="coarse to fine"):
        search.run(levels[::-1], "baffles.0.height", [spec], GRID, BOUNDS, STEP, str(tmp_path), str(tmp_path))


@pytest.mark.slow
def test_a_real_two_level_search_of_a_small_tank(tmp_path):
    """Two levels of the study's Case 2 tank at l0 = 0.04 and 0.03, 0.3 s: members run, the
    finer level runs only the contenders, and a second call reads both back."""
    from mpsjax import config

    def sc(l0):
        return config.load(os.path.join(os.path.dirname(__file__), "..", "configs", "study_case2.toml"),
                           {"l0": l0, "solver.dt": 1.5e-3, "baffles.0.thickness": 0.03, "solver.precision": "float32",
                            "run.end_time": 0.3, "run.settle_time": 0.05})

    bounds, grid = (0.1, 0.3), np.round(np.linspace(0.1, 0.3, 11), 6)
    levels = [search.Level(0.04, sc(0.04), 2, 8, 2, 1), search.Level(0.03, sc(0.03), 2, 3, 2, 1)]
    args = (levels, "baffles.0.height", ["mean:P1"], grid, bounds, 0.04, str(tmp_path / "runs"), str(tmp_path / "out"))
    a = search.run(*args, coarse_grid=grid[::2], progress=False, log=lambda s: None)
    coarse, fine = a["levels"]
    assert len(coarse["rows"]) == 12 and all(r["status"] == "ok" for r in coarse["rows"])
    assert 3 <= len({r["value"] for r in fine["rows"]}) <= 5
    assert all(math.isfinite(r["mean:P1"]) and r["mean:P1"] > 0 for r in fine["rows"])
    b = search.run(*args, coarse_grid=grid[::2], progress=False, log=lambda s: None)
    assert [r["mean:P1"] for r in b["levels"][1]["rows"]] == pytest.approx([r["mean:P1"] for r in fine["rows"]], rel=1e-5)
