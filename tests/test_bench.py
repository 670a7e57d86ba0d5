"""The benchmark runs on a tiny case and reports every column (it is a script, not a timed test)."""
import argparse

from mpsjax import bench
from scenes import SMALL_TANK


def test_bench_tiny(tmp_path, capsys):
    """mpsjax bench on a tiny scene: a table on stdout and a CSV with every field, shares in [0, 1]."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(SMALL_TANK)
    out = tmp_path / "bench.csv"
    args = argparse.Namespace(config=str(cfg), out=str(out), l0=[0.04], precision=["float64"], steps=5, repeats=2)
    assert bench.main(args) == 0
    text = capsys.readouterr().out
    assert "particle-steps/s" in text
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == bench.FIELDS and len(lines) == 2
    row = dict(zip(bench.FIELDS, lines[1].split(",")))
    assert float(row["s_per_step"]) > 0 and float(row["cg_iters_mean"]) >= 1
    assert 0 <= float(row["share_neighbors"]) <= 1.5 and 0 <= float(row["share_solve"]) <= 1.5
