"""experiments/baffle_design.ipynb runs top to bottom (its code cells, in order, in one namespace,
with the non-interactive matplotlib backend), so the notebook a user opens is one that works."""
import json
import os

import matplotlib
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_baffle_design_notebook_runs(monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.setenv("MPSJAX_ROOT", ROOT)
    nb = json.load(open(os.path.join(ROOT, "experiments", "baffle_design.ipynb")))
    ns = {"__name__": "__notebook__"}
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"baffle_design.ipynb cell {i}", "exec"), ns)
    evaluations = len({h["iteration"] for h in ns["opt"]["history"]})  # 1, where the significance rule stopped it
    assert ns["opt"]["best"] is not None and ns["opt"]["cost_forward_runs"] == 2 * 2 * 2 * evaluations
    assert all("action" in h and "z" in h for h in ns["opt"]["history"])
    assert all(m["status"] == "ok" for m in ns["res"]["members"])
    assert len({round(v, 6) for _, _, v in ns["live"]}) == len(ns["live"])  # every height and seed its own value
    assert ns["r"].stderr is not None and ns["r"].status == "ok"  # an estimators.Estimate
