"""experiments/reproduce_study.py end to end on a coarse, short version of two cases (slow: two scenes
compile): every output the issue names is written, and a second invocation keeps the finished runs."""
import csv
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_reproduce_study_coarse(tmp_path, capsys):
    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    import reproduce_study

    args = ["--l0", "0.014", "--end-time", "0.3", "--dt", "1e-3", "--cases", "case1", "case2", "--out", str(tmp_path)]
    assert reproduce_study.main(args) == 0
    for f in ("histories.png", "snapshots.png", "peaks.csv", "peaks.md"):
        assert (tmp_path / f).stat().st_size > 0, f
    rows = list(csv.DictReader(open(tmp_path / "peaks.csv")))
    assert [r["case"] for r in rows] == ["case1", "case2"]
    assert all(r["status"] == "ok" and float(r["peak_P1"]) > 0 and r["escaped"] == "0" for r in rows)
    assert rows[0]["dP1_vs_case1_pct"] in ("", "None") and float(rows[1]["dP1_vs_case1_pct"]) == pytest.approx(
        100 * (float(rows[1]["peak_P1"]) / float(rows[0]["peak_P1"]) - 1), abs=0.05)
    for case in ("case1", "case2"):
        assert (tmp_path / case / "snapshots.pvd").exists() and (tmp_path / case / "series.csv").exists()
    capsys.readouterr()
    assert reproduce_study.main(args) == 0
    out = capsys.readouterr().out
    assert out.count("kept the finished run") == 2, out
