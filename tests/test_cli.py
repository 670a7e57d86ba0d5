"""The command line (mpsjax.cli): every subcommand's bad arguments exit 2 with one line naming the
option and what is allowed, before JAX starts; --version, python -m mpsjax, bundled configs,
output folders that already hold a run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mpsjax import cli
from scenes import SMALL_TANK

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASE2 = os.path.join(ROOT, "configs", "study_case2.toml")


def _err(capsys, argv):
    code = cli.main(argv)
    return code, capsys.readouterr().err


@pytest.mark.parametrize("argv, names", [
    (["run", CASE2, "--out", "x", "--set", "solver.dt=-1"], "solver.dt"),
    (["run", CASE2, "--out", "x", "--set", "solver.dtt=1e-3"], "solver.dtt"),
    (["run", "no_such_config", "--out", "x"], "CONFIG"),
    (["run", CASE2, "--out", "x", "--set", "run.peak_after=2", "--set", "run.end_time=1"], "run.peak_after"),
    (["sweep", CASE2, "--param", "l0", "--values", "0.01,0.02", "--out", "x"], "--param"),
    (["sweep", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.2", "--out", "x"], "--values"),
    (["sweep", CASE2, "--param", "baffles.0.height", "--values", "0.1,0.9", "--out", "x"], "baffles.0.height"),
    (["sweep", CASE2, "--param", "baffles.3.height", "--values", "0.1", "--out", "x"], "baffles.3.height"),
    (["sweep", CASE2, "--param", "baffles.0.height", "--values", "0.1", "--batch", "0", "--out", "x"], "--batch"),
    (["grad", CASE2, "--param", "baffles.0.height", "--objective", "peak:P9"], "--objective"),
    (["grad", CASE2, "--param", "baffles.0.height", "--objective", "top:P1"], "--objective"),
    (["grad", CASE2, "--param", "baffles.0.height", "--fd", "-1"], "--fd"),
    (["grad", CASE2, "--param", "baffles.0.height", "--temperature", "0"], "--temperature"),
    (["grad", CASE2, "--param", "baffles.0.height", "--window", "1"], "--window"),
    (["grad", CASE2, "--param", "baffles.0.height", "--window", "5,99"], "--window"),
    (["grad", CASE2, "--param", "tank.length"], "--param"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.3,0.1"], "--bounds"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "a,b"], "--bounds"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--starts", "abc"], "--starts"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--starts", "0.01"], "--starts"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--starts", "0"], "--starts"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--iters", "0"], "--iters"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--lr", "-1"], "--lr"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.9"], "baffles.0.height"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "adjoint"], "--estimator"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "smoothed", "--sigma", "-0.01"], "--sigma"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "smoothed", "--pairs", "1"], "--pairs"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "smoothed", "--pairs", "3", "--seeds", "1,2"], "--seeds"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "smoothed", "--mode", "reverse"], "--mode"),
    (["grad", CASE2, "--param", "baffles.0.height", "--estimator", "windowed", "--window-s", "0"], "--window-s"),
    (["grad", CASE2, "--param", "baffles.0.height", "--sigma", "0.01"], "--sigma"),
    (["grad", CASE2, "--param", "baffles.0.height", "--seeds", "1,1"], "--seeds"),
    (["grad", CASE2, "--param", "baffles.0.height", "--objective", "cyclepeak:P1", "--set", "run.end_time=2"], "run.end_time"),
    (["grad", CASE2, "--param", "baffles.0.height", "--objective", "combined:P1+x*P2"], "--objective"),
    (["optimize", CASE2, "--param", "baffles.0.height", "--bounds", "0.05,0.3", "--estimator", "smoothed",
      "--sigma", "0"], "--sigma"),
    (["sweep", CASE2, "--param", "baffles.0.height", "--values", "0.1", "--seeds", "a", "--out", "x"], "--seeds"),
    (["bench", "--l0", "1.0"], "--l0"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.3:5", "--levels", "0.02,0.03", "--out", "x"], "--levels"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1,0.2,0.35", "--levels", "0.03", "--out", "x"], "--values"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.9:5", "--levels", "0.02", "--out", "x"], "baffles.0.height"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.3:5", "--levels", "0.03",
      "--level-set", "0.02:solver.dt=1e-3", "--out", "x"], "--level-set"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.3:5", "--levels", "0.03",
      "--level-set", "0.03:solver.dt=-1", "--out", "x"], "solver.dt"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.3:5", "--levels", "0.03", "--seeds", "1",
      "--out", "x"], "--seeds"),
    (["search", CASE2, "--param", "baffles.0.height", "--values", "0.1:0.3:5", "--levels", "0.02",
      "--objective", "peak:P9", "--out", "x"], "--objective"),
    (["plot", "/nonexistent/run"], "/nonexistent/run"),
])
def test_bad_arguments_exit_2_naming_the_option(capsys, argv, names):
    code, err = _err(capsys, argv)
    assert code == 2, err
    assert names in err and err.startswith("mpsjax: error:") and "Traceback" not in err


def test_argparse_errors_exit_2(capsys):
    assert cli.main(["run", CASE2]) == 2  # --out missing
    assert cli.main(["sweep", CASE2, "--out", "x", "--param", "baffles.0.height", "--values", "0.1", "--batch", "z"]) == 2
    assert cli.main(["run", CASE2, "--out", "x", "--resume", "--overwrite"]) == 2  # one or the other
    assert cli.main(["frobnicate"]) == 2


def test_version_and_python_m_without_jax():
    """--version and --help answer without importing JAX; python -m mpsjax is the CLI."""
    code = ("import sys; from mpsjax import cli\n"
            "try:\n    cli.main(['--version'])\nexcept SystemExit:\n    pass\n"
            "assert cli.main(['grad', sys.argv[1], '--param', 'l0']) == 2\n"
            "assert 'jax' not in sys.modules, 'jax imported'\nimport mpsjax; print(len(dir(mpsjax)))")
    r = subprocess.run([sys.executable, "-c", code, CASE2], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout.split()[-1]) > 10  # the public API is listed
    r = subprocess.run([sys.executable, "-m", "mpsjax", "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("mpsjax "), r.stderr


def test_bundled_configs_by_name(capsys):
    assert cli.main(["configs"]) == 0
    out = capsys.readouterr().out
    assert "hydrostatic" in out and "study_case2" in out
    from mpsjax import config

    assert config.load("study_case2") == config.load(CASE2)
    assert config.load("hydrostatic.toml").l0 == 0.01


def test_out_folder_that_holds_a_run_is_refused(tmp_path, capsys):
    (tmp_path / "series.csv").write_text("time\n")
    code, err = _err(capsys, ["run", CASE2, "--out", str(tmp_path), "--set", "run.end_time=0.5"])
    assert code == 2 and "--out" in err and "--overwrite" in err
    (tmp_path / "notes.txt").write_text("mine")
    from mpsjax import outputs

    outputs.claim(str(tmp_path), overwrite=True)  # removes what mpsjax wrote, nothing else
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]
    code, err = _err(capsys, ["run", CASE2, "--out", str(tmp_path), "--set", "run.end_time=0.5"])
    assert code == 2 and "is not empty" in err  # a folder of other files is refused too


def test_cpu_device_count():
    """One device per core, at most one per member; an explicit count wins."""
    assert cli.cpu_device_count(0, 4, cores=2) == 2
    assert cli.cpu_device_count(0, 1, cores=8) == 1
    assert cli.cpu_device_count(0, 3, cores=8) == 3
    assert cli.cpu_device_count(3, 1, cores=2) == 3


def test_sweep_on_two_cpu_devices_equals_one(tmp_path):
    """`mpsjax sweep --cpu-devices 2` (members split over two host devices, each running its own
    computation under shard_map) writes the same member series as `--cpu-devices 1` (vmapped on
    one device); reference: the one-device sweep, float64, 1e-9 Pa."""
    import csv
    import subprocess

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL_TANK + "\n[run]\nend_time = 0.04\nsettle_time = 0.0\noutput_interval = 0.01\n"
                   "[[probes]]\nname = \"P1\"\nposition = [0.0, 0.06]\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    series = {}
    for n in (1, 2):
        out = tmp_path / f"d{n}"
        r = subprocess.run([sys.executable, "-m", "mpsjax", "sweep", str(cfg), "--param", "fluid.viscosity",
                            "--values", "1e-6,2e-6,5e-6", "--cpu-devices", str(n), "--no-progress", "--no-plot",
                            "--out", str(out)], capture_output=True, text=True, env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        summ = json.loads((out / "summary.json").read_text())
        assert len(summ["devices"]) == n
        series[n] = [[float(row["P1"]) for row in csv.DictReader(open(out / "members" / f"{i:03d}" / "series.csv"))]
                     for i in range(3)]
    assert all(len(s) >= 4 for s in series[1])
    np.testing.assert_allclose(np.asarray(series[2]), np.asarray(series[1]), rtol=0, atol=1e-9)


def test_search_runs_continues_and_refuses_another_search(tmp_path, capsys, monkeypatch):
    """`mpsjax search`: two levels with the member runs replaced by a known landscape
    (test_search.py's: its minimum at 0.2 m); the answer on stdout and in answer.json, each level's
    line on stderr; the same command continues (nothing rerun), other settings are refused
    naming --out, --overwrite removes what a search wrote (and nothing else).  (A real search:
    test_search.py, slow; a real CLI search: docs/measurements.md.)"""
    import math as _m

    from mpsjax import search

    calls = []

    def fake_round(level, key, values, seeds, out, progress):
        calls.append(level.l0)
        return [(values, {x: tuple(seeds[x]) for x in values})]

    def fake_rows(d, objs, l0, round_):
        values, seeds = d
        rng = np.random.default_rng(len(values) + round_)
        return [{"l0": l0, "value": x, "seed": s, "round": round_, "status": "ok",
                 **{k: 3000.0 + 4.0e4 * (x - 0.2) ** 2 + 200.0 * _m.log(0.03 / l0) + rng.normal(0, 20.0) for k in objs}}
                for x in values for s in seeds[x]]

    monkeypatch.setattr(search, "_run_round", fake_round)
    monkeypatch.setattr(search, "member_rows", fake_rows)
    out = str(tmp_path / "s")
    argv = ["search", CASE2, "--param", "baffles.0.height", "--values", "0.05:0.30:16", "--levels", "0.03,0.02",
            "--level-set", "0.03:baffles.0.thickness=0.015", "--objective", "mean:P1", "--out", out]
    assert cli.main(argv) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out.strip().splitlines()[-1])
    assert res == json.load(open(os.path.join(out, "answer.json")))
    fine = res["levels"][1]["answers"]["mean:P1"]
    assert [lv["l0"] for lv in res["levels"]] == [0.03, 0.02] and abs(fine["best"] - 0.2) <= 0.0167 + 1e-6
    assert fine["below"] and fine["above"] and "l0 = 0.02, mean:P1: best" in cap.err
    assert sorted(os.listdir(os.path.join(out, "levels"))) == ["l0_0.02.csv", "l0_0.02.json", "l0_0.03.csv", "l0_0.03.json"]
    n = len(calls)
    assert cli.main(argv) == 0 and len(calls) == n  # continued: both levels read back
    capsys.readouterr()
    code, err = _err(capsys, argv + ["--seeds", "4"])
    assert code == 2 and "--out" in err and "seeds" in err and "--overwrite" in err
    (tmp_path / "s" / "notes.txt").write_text("mine")
    record = dict(json.load(open(os.path.join(out, "search.json"))), seeds=4)
    search.claim(out, record, overwrite=True)  # what --overwrite does before the search runs again
    assert sorted(os.listdir(out)) == ["notes.txt", "search.json"] and json.load(open(os.path.join(out, "search.json")))["seeds"] == 4
