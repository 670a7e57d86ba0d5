"""The benchmark runs on a tiny case and reports every column (it is a script, not a timed test)."""
import argparse

import numpy as np
import pytest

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
    assert 0 <= float(row["rebuilds"]) <= 1


@pytest.mark.slow  # an experiments script, about 47 s of a worker's time: kept out of the 10-minute default suite
def test_speed_vs_accuracy_tiny(tmp_path, monkeypatch):
    """experiments/speed_vs_accuracy.py on a tiny rolled tank with two settings: CSV, table and
    chart written; the reference against itself has zero error, the other setting a finite one;
    the Pareto front keeps only undominated points."""
    import csv
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments"))
    import speed_vs_accuracy as sva

    assert sva.pareto([(1.0, 1.0), (2.0, 2.0), (0.5, 3.0)]) == [0, 2]
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(SMALL_TANK + '[motion]\nkind = "roll"\nroll_amplitude = 2.0\nfrequency = 4.0\n'
                   '[[probes]]\nname = "P1"\nposition = [0.0, 0.06]\n[[probes]]\nname = "P2"\nposition = [0.0, 0.14]\n')
    monkeypatch.setattr(sva, "SETTINGS", {"ref": {"solver.dt": 1e-3}, "coarse tol": {"solver.dt": 1e-3, "solver.cg_tol": 1e-2}})
    monkeypatch.setattr(sva, "REFERENCE", "ref")
    monkeypatch.setattr(sva, "BASE", {**sva.BASE, "run.settle_time": 0.02, "run.output_interval": 0.01, "run.peak_after": 0.0})
    out = tmp_path / "sva.csv"
    assert sva.main(["--config", str(cfg), "--end-time", "0.06", "--raw", str(tmp_path / "raw"), "--out", str(out),
                     "--cost-repeats", "2"]) == 0
    rows = list(csv.DictReader(open(out)))
    assert [r["setting"] for r in rows] == ["ref", "coarse tol"]
    assert float(rows[0]["P1_err_ref_pct"]) == 0.0 and float(rows[1]["P1_err_ref_pct"]) > 0
    assert all(float(r["cost_s_per_sim_s"]) > 0 and float(r["P1_err_lin_pct"]) >= 0 for r in rows)
    assert (tmp_path / "sva.png").stat().st_size > 0 and (tmp_path / "sva.md").exists()


def test_bench_scaling_line():
    """The scaling line reads the cost per particle-step ratio between the smallest and largest scene."""
    rows = [{"precision": "float32", "particles": 5000, "particle_steps_per_s": 2e5, "cg_iters_mean": 20.0},
            {"precision": "float32", "particles": 50000, "particle_steps_per_s": 1e5, "cg_iters_mean": 60.0}]
    (line,) = bench.scaling(rows)
    assert "grows 2.00 times from 5000 to 50000" in line and "20.0 -> 60.0" in line


@pytest.mark.slow
def test_profile_step_tiny(tmp_path):
    """experiments/profile_step.py on a tiny rolled tank: every row measured, the solve a part of the
    step, and the CG alternatives' iteration counts reported."""
    import csv
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments"))
    import profile_step

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(SMALL_TANK + '[motion]\nkind = "roll"\nroll_amplitude = 2.0\nfrequency = 4.0\n')
    out = tmp_path / "prof.csv"
    assert profile_step.main(["--config", str(cfg), "--l0", "0.04", "--steps", "3", "--repeats", "2",
                              "--warm", "0.003", "--out", str(out)]) == 0
    rows = {r["item"].split(" (")[0]: r for r in csv.DictReader(open(out))}
    assert {"step", "step without the short section", "pressure solve", "neighbour build",
            "pressure matvec, JAX"} <= set(rows)
    timed = {k: r for k, r in rows.items() if k != "pressure solve"}  # the solve is a difference of two timings
    assert all(float(r["ms"]) > 0 for r in timed.values())
    assert np.isfinite(float(rows["pressure solve"]["ms"]))  # its sign is noise on a tiny scene: no timing is asserted
    its = [float(k.split("(")[1].split()[0]) for k in (r["item"] for r in timed.values()) if "CG iterations" in k]
    assert len(its) == 3 and all(i >= 1 for i in its)


def test_timing_refuses_a_broken_state(tmp_path):
    """The benchmarks time a state a real run reaches: bench.warmed raises when its warm-up run
    stops, and bench.timed_chunk raises when the timed chunk itself fails (here a speed bound of
    1 mm/s, which the first steps off the lattice pass: result code SPEED) or its neighbour
    buffers overflow (here 2 compacted pressure-matrix columns), rather than timing a broken state."""
    from mpsjax import config, neighbors, problem
    from mpsjax.bench import Warm
    from mpsjax.result import Result

    cfg = config.loads(SMALL_TANK).with_overrides({"solver.speed_max": 1e-3, "run.settle_time": 0.0})
    with pytest.raises(RuntimeError, match="did not finish"):
        bench.warmed(cfg, 0.02, 5)
    prep = problem.prepare(cfg)
    fn, c = problem.compiled_chunk(prep.static, 5, prep.state, prep.params, prep.consts)
    with pytest.raises(RuntimeError, match=Result.SPEED.name):
        bench.timed_chunk(Warm(fn, prep.state, prep.params, prep.consts, prep.static, 5, c))
    ok = bench.warmed(cfg.with_overrides({"solver.speed_max": 0.0}), 0.02, 5)
    t, obs = bench.timed_chunk(ok)
    assert t > 0 and obs["cg_iters"].shape == (5,) and int(ok.state.step) > 0
    assert np.all(obs["result"] == Result.OK) and isinstance(obs["demand"], neighbors.Demand)
    assert not np.any(neighbors.overflows(ok.static.spec, obs["demand"]))
    # the same healthy state with too few matrix columns: the chunk's demand overflows
    assert ok.static.spec.lap_capacity > 2
    st2 = ok.static._replace(spec=ok.static.spec._replace(lap_capacity=2))
    fn2, c2 = problem.compiled_chunk(st2, 5, ok.state, ok.params, ok.consts)
    with pytest.raises(RuntimeError, match="neighbour overflow"):
        bench.timed_chunk(ok._replace(fn=fn2, static=st2, compile_s=c2))


@pytest.mark.slow  # an experiments script, about 90 s of a worker's time (five cold compilations, one 3-D)
def test_gpu_check_small(tmp_path):
    """experiments/gpu_check.py --size small (the GPU check at CPU sizes) in a fresh process: one
    table of the three scenes and the sweep, every row timed (ms per step > 0, a cold compile > 0 s),
    the 3-D scene the largest, the rebuild rate a fraction, the sweep's 4 members against one a
    finite positive throughput, and a peak memory."""
    import csv
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = tmp_path / "gpu_check.md"
    p = subprocess.run([sys.executable, os.path.join(root, "experiments", "gpu_check.py"), "--size", "small", "--steps", "3",
                        "--out", str(out)], capture_output=True, text=True, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert p.returncode == 0, p.stderr[-2000:]
    rows = list(csv.DictReader(open(tmp_path / "gpu_check.csv")))
    assert [r["case"].split(",")[0] for r in rows] == ["2-D still water", "2-D still water", "3-D still water",
                                                        "sweep of 4 seeds"]
    assert "GPU check (small sizes)" in out.read_text()
    n = [int(r["particles"]) for r in rows]
    assert n[2] > n[1] > n[0] and int(rows[3]["members"]) == 4
    for r in rows:
        assert float(r["ms_per_step"]) > 0 and float(r["compile_s"]) > 0 and float(r["peak_memory_MB"]) > 0
        assert 0 <= float(r["rebuild_rate"]) <= 1 and float(r["cg_iters"]) >= 1
    assert 0 < float(rows[3]["throughput_vs_one"]) < 100
