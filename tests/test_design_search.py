"""experiments/design_search.py analyse on synthetic levels: the answer tables name each level's
best, its bracket and what holds at every level.

Reference: the analytic landscape the synthetic members are drawn from (a minimum at 0.2 m at
every level, a level shift, seeded noise of 5 Pa against 11 Pa between neighbouring heights)."""
import json
import math
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))

import design_search as ds  # noqa: E402

from mpsjax import search  # noqa: E402


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_analyse_writes_each_levels_answer(tmp_path):
    rng = np.random.default_rng(0)
    truth = lambda h, l0, k: 3000 + k * 4e4 * (h - 0.2) ** 2 + 200 * math.log(0.03 / l0)  # noqa: E731
    levels = tmp_path / "levels"
    levels.mkdir()
    plan = ((0.03, ds.COARSE_GRID, [1, 2, 3], 15.0), (0.02, [0.183333, 0.2, 0.216667], [1, 2], 75.0))
    for l0, values, seeds, cost in plan:
        rows = [{"l0": l0, "value": float(v), "seed": s, "round": 0, "status": "ok",
                 **{sp: truth(v, l0, i + 1) + rng.normal(0, 5) for i, sp in enumerate(ds.SPECS)}}
                for v in values for s in seeds]
        search.write_level(str(levels / f"l0_{l0:g}.csv"), rows, ds.SPECS)
        (levels / f"l0_{l0:g}.json").write_text(json.dumps(
            {"rounds": [{"round": 0, "why": "test", "values": [float(v) for v in values], "members": len(rows),
                         "wall_s": cost * len(rows)}]}))
    assert ds.main(["analyse", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "README.md").read_text()
    for spec in ds.SPECS:
        assert f"## {spec}" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    for spec in ds.SPECS:
        fine = summary["objectives"][spec]["levels"][-1]
        assert fine["best"] == 0.2 and fine["bracketed"]
    assert (tmp_path / "search.png").exists()
    eff = summary["efficiency"][0]
    assert eff["search_members"] == 48 + 6 and eff["even"] == 16 * 2
