"""Vectorised sweeps (mpsjax.sweep), callers of the one driver (mpsjax.simulate.run_batch).

Reference: independent runs.  A vmapped sweep over N baffle heights must equal N separate
``simulate.run`` calls (float64: every probe series within 1e-6 relative, the same columns), and
the same sweep sharded over two (virtual CPU) devices must equal the unsharded one."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mpsjax import cli, io, simulate, sweep, traced
from mpsjax.config import ConfigError

from scenes import design_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEIGHTS = [0.09, 0.15, 0.21]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    cfg = design_config()
    out = tmp_path_factory.mktemp("sweep")
    return cfg, sweep.sweep(cfg, "baffles.0.height", HEIGHTS, str(out)), out


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_sweep_equals_separate_runs(swept, tmp_path):
    """Each member's probe series equals a separate run of the config at that height."""
    cfg, res, out = swept
    assert [m["status"] for m in res["members"]] == ["ok"] * 3
    for i, h in enumerate(HEIGHTS):
        d = tmp_path / f"run{i}"
        s = simulate.run(cfg.with_overrides({"baffles.0.height": h}), str(d), progress=False)
        ser = io.read_series(str(d / "series.csv"))
        assert list(ser) == list(res["series"][i])  # a run's and a member's series: the same columns
        member = io.read_series(str(out / "members" / f"{i:03d}" / "series.csv"))
        for p in ["P1", "P2", "wall_force_left"]:
            a, b = np.asarray(ser[p]), res["series"][i][p]
            assert a.shape == b.shape
            np.testing.assert_array_equal(np.asarray(member[p]), b)
            assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))
            if p in s["peaks"]:
                assert res["members"][i]["peaks"][p] == pytest.approx(s["peaks"][p], rel=1e-6)
        np.testing.assert_allclose(ser["time"], res["series"][i]["time"], rtol=1e-12)
    # the heights matter: the sweep is not one run repeated
    p1 = [m["peaks"]["P1"] for m in res["members"]]
    assert max(p1) - min(p1) > 10.0


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_sweep_outputs(swept):
    cfg, res, out = swept
    lines = open(out / "sweep.csv").read().splitlines()
    assert lines[0].startswith("baffles.0.height,status,peak_P1,peak_P2")
    assert len(lines) == 4 and all(",ok," in ln for ln in lines[1:])
    assert sorted(os.listdir(out / "members")) == ["000", "001", "002"]
    for i in range(3):
        m = json.load(open(out / "members" / f"{i:03d}" / "summary.json"))
        assert m["status"] == "ok" and m["batch"]["label"] == HEIGHTS[i] and "provenance" in m
        assert (out / "members" / f"{i:03d}" / "config.toml").read_text().count(f"height = {HEIGHTS[i]!r}") == 1
    s = json.load(open(out / "summary.json"))
    assert s["values"] == HEIGHTS and len(s["members"]) == 3 and s["failed"] == 0


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_unstable_member_is_reported_and_others_finish():
    """A member rolled hard and fast goes unstable; the gentle one finishes, as alone."""
    cfg = design_config(motion__frequency=25.0, solver__cfl_max=0.5, run__settle_time=0.02, run__end_time=0.12)
    res = sweep.sweep(cfg, "motion.roll_amplitude", [1.0, 30.0])
    st = [m["status"] for m in res["members"]]
    assert st == ["ok", "unstable"], [m["message"] for m in res["members"]]
    assert "unstable at step" in res["members"][1]["message"]


def test_bad_sweeps_are_refused():
    cfg = design_config()
    with pytest.raises(ConfigError, match="--param"):
        traced.member_configs(cfg, "tank.length", [0.5])
    with pytest.raises(ConfigError, match="baffles.0.height"):
        traced.member_configs(cfg, "baffles.0.height", [0.15, 0.7])
    with pytest.raises(ConfigError, match="--values"):
        traced.parse_values("0.1:0.2")
    np.testing.assert_allclose(traced.parse_values("0.05:0.31:14"), np.linspace(0.05, 0.31, 14))
    assert cli.main(["sweep", os.path.join(ROOT, "configs", "study_case2.toml"), "--param", "l0",
                     "--values", "0.01,0.02", "--out", "/nonexistent"]) == 2


SHARDED = r"""
import os, sys, json
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
sys.path.insert(0, {tests!r})
import jax
jax.config.update("jax_enable_x64", True)
from mpsjax import sweep
from mpsjax.compilation import enable_compilation_cache
from scenes import design_config
enable_compilation_cache({cache!r})
cfg = design_config(**{{"run__end_time": 0.1}})
vals = [0.09, 0.15, 0.21]
two = sweep.sweep(cfg, "baffles.0.height", vals)
one = sweep.sweep(cfg, "baffles.0.height", vals, devices=jax.devices()[:1])
diff = max(float(abs(a["P1"] - b["P1"]).max()) for a, b in zip(two["series"], one["series"]))
print(json.dumps({{"devices": two["devices"], "diff": diff, "status": [m["status"] for m in two["members"]]}}))
"""


@pytest.mark.slow
def test_sharded_sweep_equals_unsharded():
    """Two virtual CPU devices (a subprocess: the flag must precede jax's start): same series."""
    code = SHARDED.format(tests=os.path.join(ROOT, "tests"), cache=os.environ.get("MPSJAX_CACHE") or os.path.join(ROOT, ".cache", "jax"))
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(out["devices"]) == 2 and out["status"] == ["ok"] * 3
    assert out["diff"] < 1e-9


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_split_a_sweep_like_one(tmp_path):
    """jax.distributed for real: two local CPU processes (`mpsjax sweep --distributed`, one device
    each, loopback coordinator) split a 4-member sweep; process 0 writes it.  Reference: the same
    sweep in this one process — every member's series equal (float64, 1e-12 relative)."""
    from mpsjax import config

    vals = [0.09, 0.13, 0.17, 0.21]
    cfg = design_config(run__end_time=0.06)
    f = tmp_path / "case.toml"
    f.write_text(config.to_toml(cfg))
    out = tmp_path / "dist"
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{_free_port()}", JAX_NUM_PROCESSES="2", JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    env.setdefault("MPSJAX_CACHE", os.path.join(ROOT, ".cache", "jax"))
    cmd = [sys.executable, "-m", "mpsjax", "sweep", str(f), "--param", "baffles.0.height", "--values",
           ",".join(map(str, vals)), "--out", str(out), "--distributed", "--no-plot", "--no-progress"]
    procs = [subprocess.Popen(cmd, env=dict(env, JAX_PROCESS_ID=str(i)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(2)]
    try:
        outs = [p.communicate(timeout=600) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    assert "2 device(s)" in outs[0][1]
    one = sweep.sweep(cfg, "baffles.0.height", vals)
    for i in range(4):
        ser = io.read_series(str(out / "members" / f"{i:03d}" / "series.csv"))
        for p in ("P1", "P2", "wall_force_left"):
            np.testing.assert_allclose(ser[p], one["series"][i][p], rtol=1e-12, atol=1e-9)
    rows = open(out / "sweep.csv").read().splitlines()
    assert len(rows) == 5 and all(",ok," in r for r in rows[1:])


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_sweep_resumes_after_an_interruption(tmp_path, monkeypatch):
    """A sweep interrupted after its first checkpoint (here: the process dies in the second save)
    resumes with --resume: the members' series equal an uninterrupted sweep's row for row, and a
    resume with other values is refused, naming --resume."""
    from mpsjax import checkpoint

    vals = [0.09, 0.21]
    cfg = design_config(run__checkpoint_every=0.05, run__chunk_steps=50)
    ref = sweep.sweep(cfg, "baffles.0.height", vals, str(tmp_path / "ref"))
    out = tmp_path / "cut"
    real_save, calls = checkpoint.Manager.save, []

    def dying_save(self, step, state, meta):
        calls.append(step)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return real_save(self, step, state, meta)

    monkeypatch.setattr(checkpoint.Manager, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        sweep.sweep(cfg, "baffles.0.height", vals, str(out))
    monkeypatch.setattr(checkpoint.Manager, "save", real_save)
    assert not (out / "sweep.csv").exists()  # it died mid-sweep
    with pytest.raises(ConfigError, match="--resume"):
        sweep.sweep(cfg, "baffles.0.height", [0.09, 0.15], str(out), resume=True)
    res = sweep.sweep(cfg, "baffles.0.height", vals, str(out), resume=True)
    assert res["members"][0]["resumed_from_step"] == calls[0]
    for i in range(2):
        a = (out / "members" / f"{i:03d}" / "series.csv").read_text()
        assert a == (tmp_path / "ref" / "members" / f"{i:03d}" / "series.csv").read_text()
        assert res["members"][i]["peaks"] == ref["members"][i]["peaks"]


def test_sweep_cli_exits_3_when_a_member_fails(tmp_path, capsys):
    """The sweep of test_unstable_member_... through the CLI: exit code 3, the failed member named."""
    from mpsjax import config

    cfg = design_config(motion__frequency=25.0, solver__cfl_max=0.5, run__settle_time=0.02, run__end_time=0.12)
    f = tmp_path / "c.toml"
    f.write_text(config.to_toml(cfg))
    code = cli.main(["sweep", str(f), "--param", "motion.roll_amplitude", "--values", "1,30", "--out", str(tmp_path / "o"),
                     "--no-plot"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "motion.roll_amplitude = 30: " in err and "unstable at step" in err and "1 unstable" in err
    assert (tmp_path / "o" / "members" / "001" / "failure.vtp").exists()


def test_sweep_cli_members_failing_before_their_first_row(tmp_path, capsys):
    """The issue's `mpsjax sweep configs/study_case3.toml ... --set solver.dt=4e-3` in miniature:
    every member fails (CFL) in the relaxed start, before its first output row.  The sweep exits 3,
    prints each member's failure, and still writes sweep.csv, summary.json and plot_sweep.png
    (plot_sweep skips the members with no rows).  A tiny tank, a threshold no step can meet."""
    from mpsjax import config

    from scenes import SMALL_TANK

    cfg = config.loads(SMALL_TANK + '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n').with_overrides(
        {"run.end_time": 0.03, "run.progress": False})
    out = tmp_path / "sw"
    code = cli.main(["sweep", str(_write(tmp_path, cfg)), "--param", "fluid.density", "--values", "1000,1100",
                     "--set", "run.settle_time=0.01", "--set", "solver.cfl_max=1e-9", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "2 unstable" in err and "Traceback" not in err
    for v in ("1000", "1100"):
        assert f"fluid.density = {v}: during the relaxed start (run.settle_time), unstable at step" in err, err
    assert err.count("above solver.cfl_max") == 2, err
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 3 and all(",unstable," in r for r in rows[1:])
    summ = json.loads((out / "summary.json").read_text())
    assert summ["failed"] == 2 and [m["status"] for m in summ["members"]] == ["unstable"] * 2
    assert all(m["peaks"]["P1"] is None for m in summ["members"])
    for i in range(2):  # no output row: the series holds its header only
        assert (out / "members" / f"{i:03d}" / "series.csv").read_text().strip().count("\n") == 0
    assert (out / "plot_sweep.png").stat().st_size > 0


def test_sweep_over_values_and_seeds(tmp_path):
    """--seeds: every value with every seed, value-major; sweep.csv gains a seed column that the
    plot reads; each member equals a run of its value with its run.seed (the realisation)."""
    from mpsjax import config, plot

    from scenes import SMALL_TANK

    cfg = config.loads(SMALL_TANK + '[[probes]]\nname = "P1"\nposition = [0.0, 0.05]\n').with_overrides(
        {"run.end_time": 0.03, "run.progress": False})
    out = str(tmp_path / "sw")
    code = cli.main(["sweep", str(_write(tmp_path, cfg)), "--param", "fluid.density", "--values", "1000,1100",
                     "--seeds", "2", "--out", out, "--no-plot"])
    assert code == 0
    tab = plot.read_sweep_csv(os.path.join(out, "sweep.csv"))
    assert tab["values"].tolist() == [1000, 1000, 1100, 1100] and tab["seeds"].tolist() == [1, 2, 1, 2]
    assert plot.plot_sweep(out)
    ser = io.read_series(os.path.join(out, "members", "003", "series.csv"))
    ref = simulate.run(cfg.with_overrides({"fluid.density": 1100.0, "run.seed": 2}))["series"]
    np.testing.assert_allclose(ser["P1"], ref["P1"], rtol=1e-6)
    summ = json.load(open(os.path.join(out, "members", "001", "summary.json")))
    assert summ["status"] == "ok"
    with pytest.raises(ConfigError, match="--seeds"):
        sweep.sweep(cfg, "fluid.density", [1000.0], seeds=[1, 1])


def _write(tmp_path, cfg):
    from mpsjax.config import to_toml

    p = tmp_path / "cfg.toml"
    p.write_text(to_toml(cfg))
    return p
