"""Plots of output folders (mpsjax.plot.plot_run / plot_sweep / plot_dir) from fake folders
written with NumPy: no simulation is run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import mpsjax
from mpsjax import io, plot

CONFIG = """\
dim = {dim}
l0 = 0.02

[tank]
length = 0.92
width = 0.46
height = 0.62
fill_depth = 0.31

[motion]
kind = "roll"
roll_amplitude = 8.0
frequency = 4.0

[run]
end_time = 2.0
peak_after = 0.1

[[baffles]]
x_start = 0.0
length = 0.3
thickness = 0.02
height = {height}

[[probes]]
name = "P1"
position = [0.0, 0.06]

[[probes]]
name = "P2"
position = [0.0, 0.25]

[[gauges]]
name = "G1"
x = 0.46
"""

COLUMNS = ["time", "P1", "P2", "front_x", "G1", "max_speed", "cg_iters", "n_surface"]


def _particles(dim, rng):
    """A fluid block and a wall frame on a 0.02 m lattice: (pos, kind), 2-D (x, z) or 3-D."""
    l0 = 0.02
    xs, zs = np.arange(l0 / 2, 0.92, l0), np.arange(l0 / 2, 0.31, l0)
    ys = np.arange(l0 / 2, 0.46, l0) if dim == 3 else [None]
    fl = [(x, z) for x in xs for z in zs]
    wx = np.arange(-1.5 * l0, 0.92 + 2 * l0, l0)
    wz = np.arange(-1.5 * l0, 0.62 + 2 * l0, l0)
    wl = [(x, z) for x in wx for z in wz if not (0 < x < 0.92 and 0 < z < 0.62)]
    xz = np.array(fl + wl)
    kind = np.r_[np.zeros(len(fl), int), np.where(np.abs(xz[len(fl):, 1] + 1.5 * l0) < 1e-9, 2, 1)]
    if dim == 2:
        return xz + rng.normal(0, 1e-4, xz.shape), kind
    pos = np.concatenate([np.c_[xz[:, 0], np.full(len(xz), y), xz[:, 1]] for y in ys])
    return pos, np.tile(kind, len(ys))


def make_run(path, dim=2, height=0.1, snapshots=True, status="ok", seed=0, rows=400):
    """A fake run folder: series.csv, summary.json, config.toml (and snapshots)."""
    os.makedirs(path, exist_ok=True)
    rng = np.random.default_rng(seed)
    with open(os.path.join(path, "config.toml"), "w") as fh:
        fh.write(CONFIG.format(dim=dim, height=height))
    t = (np.arange(rows) + 0.5) * 0.005
    p1 = 1e3 * (3.0 + (1 + 5 * height) * np.sin(4 * t)) + rng.normal(0, 50, rows)
    p2 = 1e3 * (1.0 + 0.5 * np.sin(4 * t)) + rng.normal(0, 50, rows)
    w = io.SeriesWriter(os.path.join(path, "series.csv"), COLUMNS)
    w.rows(np.c_[t, p1, p2, 0.92 + 0 * t, 0.31 + 0.02 * np.sin(4 * t), 0.3 * np.abs(np.sin(4 * t)),
                 30 + 0 * t, 100 + 0 * t])
    w.close()
    io.write_json_atomic(os.path.join(path, "summary.json"),
                         {"status": status, "message": "" if status == "ok" else "CG failed, at step 9",
                          "peaks": {"P1": float(p1.max()), "P2": float(p2.max())}})
    if snapshots:
        sw = io.SnapshotWriter(path, dim)
        for ts in (0.0, 0.5, 1.0, 1.5, 2.0):
            pos, kind = _particles(dim, rng)
            z = pos[:, -1]
            p = np.where(kind == 0, 1000 * 9.81 * np.clip(0.31 - z, 0, None), 0.0)
            sw.write(ts, pos, rng.normal(0, 0.1, pos.shape), p, kind)
    return str(path)


def make_sweep(path, values=(0.06, 0.1, 0.14, 0.18, 0.22), failed=(3, 4)):
    """A fake sweep folder: sweep.csv (member 3 failed with a peak so far, member 4 before any
    peak), config.toml and members/NNN/ run folders."""
    os.makedirs(path, exist_ok=True)
    key = "baffles.0.height"
    cols = [key, "status", "peak_P1", "peak_P2", "raw_peak_P1", "raw_peak_P2", "cg_mean", "message"]
    lines = [",".join(cols)]
    for i, v in enumerate(values):
        d = make_run(os.path.join(path, "members", f"{i:03d}"), height=v, snapshots=False, seed=i,
                     status="unstable" if i in failed else "ok", rows=200 if i in failed else 400)
        s = io.read_series(os.path.join(d, "series.csv"))
        pk1, pk2 = max(s["P1"]), max(s["P2"])
        if i == 4:
            pk1 = pk2 = float("nan")
        st = "unstable" if i in failed else "ok"
        msg = '"CG did not converge, step 12 (t = 0.006 s)"' if st != "ok" else '""'
        lines.append(",".join([repr(v), st, repr(pk1), repr(pk2), repr(1.2 * pk1), repr(1.2 * pk2), "31.5", msg]))
    with open(os.path.join(path, "sweep.csv"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(os.path.join(path, "config.toml"), "w") as fh:
        fh.write(CONFIG.format(dim=2, height=0.1))
    return str(path)


def _png_ok(p):
    assert os.path.isfile(p), p
    with open(p, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.path.getsize(p) > 5000, (p, os.path.getsize(p))


@pytest.mark.parametrize("dim", [2, 3])
def test_plot_run_series_and_snapshots(tmp_path, dim):
    d = make_run(tmp_path / "run", dim=dim)
    paths = plot.plot_run(d)
    assert paths == [os.path.join(d, "plot_series.png"), os.path.join(d, "plot_snapshots.png")]
    for p in paths:
        _png_ok(p)


def test_plot_run_without_snapshots_and_out(tmp_path):
    d = make_run(tmp_path / "run", snapshots=False, status="unstable")
    os.remove(os.path.join(d, "summary.json"))  # optional: a run cut short may have none
    out = str(tmp_path / "figs" / "a")
    paths = plot.plot_run(d, out=out)
    assert paths == [os.path.join(out, "plot_series.png")]
    _png_ok(paths[0])
    assert not os.path.exists(os.path.join(d, "plot_series.png"))


def test_plot_run_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        plot.plot_run(str(tmp_path / "nope"))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=r"not a run folder: missing series\.csv, config\.toml"):
        plot.plot_run(str(empty))
    with pytest.raises(FileNotFoundError, match="empty"):  # names the folder
        plot.plot_dir(str(empty))
    d = make_run(tmp_path / "run", snapshots=False)
    os.remove(os.path.join(d, "config.toml"))
    with pytest.raises(FileNotFoundError, match=r"missing config\.toml"):
        plot.plot_run(d)
    d = make_run(tmp_path / "hdr", snapshots=False)
    with open(os.path.join(d, "series.csv"), "w") as fh:
        fh.write(",".join(COLUMNS) + "\n")
    with pytest.raises(ValueError, match=r"series\.csv: no rows"):
        plot.plot_run(d)
    d = make_run(tmp_path / "noprobe", snapshots=False)
    with open(os.path.join(d, "series.csv"), "w") as fh:
        fh.write("time,P1,max_speed\n0.0,1.0,0.0\n0.1,2.0,0.0\n")
    with pytest.raises(ValueError, match="P2"):
        plot.plot_run(d)
    d = make_run(tmp_path / "lost", snapshots=True)
    for f in os.listdir(os.path.join(d, "snapshots")):
        os.remove(os.path.join(d, "snapshots", f))
    with pytest.raises(FileNotFoundError, match="none is on disk"):
        plot.plot_run(d)


def test_plot_sweep_and_dispatch(tmp_path):
    d = make_sweep(tmp_path / "sweep")
    paths = plot.plot_sweep(d)
    assert paths == [os.path.join(d, "plot_sweep.png")]
    _png_ok(paths[0])
    os.remove(paths[0])
    assert plot.plot_dir(d) == paths  # sweep.csv present: a sweep
    _png_ok(paths[0])
    run = os.path.join(d, "members", "001")
    assert plot.plot_dir(run) == [os.path.join(run, "plot_series.png")]  # a run


def test_read_sweep_csv(tmp_path):
    d = make_sweep(tmp_path / "sweep")
    sw = plot.read_sweep_csv(os.path.join(d, "sweep.csv"))
    assert sw["key"] == "baffles.0.height" and sw["probes"] == ["P1", "P2"]
    np.testing.assert_array_equal(sw["values"], [0.06, 0.1, 0.14, 0.18, 0.22])
    assert sw["status"] == ["ok", "ok", "ok", "unstable", "unstable"]
    assert np.isnan(sw["peaks"]["P1"][4]) and np.isfinite(sw["peaks"]["P1"][:4]).all()
    assert sw["rows"][3]["message"] == "CG did not converge, step 12 (t = 0.006 s)"  # quoted comma


def test_plot_sweep_errors(tmp_path):
    d = make_run(tmp_path / "run", snapshots=False)
    with pytest.raises(FileNotFoundError, match=r"not a sweep folder: missing sweep\.csv"):
        plot.plot_sweep(d)
    with pytest.raises(FileNotFoundError, match="no such folder"):
        plot.plot_sweep(str(tmp_path / "nope"))
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "sweep.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ValueError, match="not a sweep table"):
        plot.plot_sweep(str(bad))
    (bad / "sweep.csv").write_text("baffles.0.height,status,peak_P1\n")
    with pytest.raises(ValueError, match="no members"):
        plot.plot_dir(str(bad))


def test_plot_sweep_missing_member_series(tmp_path):
    d = make_sweep(tmp_path / "sweep")
    import shutil
    shutil.rmtree(os.path.join(d, "members"))
    paths = plot.plot_sweep(d)  # the peaks panel alone, the history panel says why it is empty
    _png_ok(paths[0])


def test_plotting_imports_no_jax(tmp_path):
    # mpsjax/__init__.py may import jax; load mpsjax.plot without running it, then plot
    run, sweep = make_run(tmp_path / "run"), make_sweep(tmp_path / "sweep")
    pkg = os.path.dirname(mpsjax.__file__)
    code = ("import sys, types\n"
            "m = types.ModuleType('mpsjax'); m.__path__ = [sys.argv[1]]; sys.modules['mpsjax'] = m\n"
            "import mpsjax.plot as p\n"
            "assert 'jax' not in sys.modules, 'import'\n"
            "print(len(p.plot_dir(sys.argv[2])), len(p.plot_dir(sys.argv[3])))\n"
            "assert 'jax' not in sys.modules, 'plotting'\n")
    r = subprocess.run([sys.executable, "-c", code, pkg, run, sweep], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["2", "1"]


def test_plot_pose_matches_motion_in_jax():
    # the outlines plot draws (mpsjax.motion's pose on its NumPy path, no JAX) agree with
    # mpsjax.motion evaluated with jax.numpy, as the solver moves the tank (problem.motion_params)
    import jax
    import jax.numpy as jnp

    from mpsjax import config, motion, problem
    over = {"motion.kind": "roll_sway", "motion.sway_amplitude": 0.05, "motion.roll_phase": 30.0,
            "motion.sway_phase": -45.0, "motion.ramp_time": 0.5, "motion.duration": 3.0}
    cfg = config.loads(CONFIG.format(dim=2, height=0.1)).with_overrides({**over, "motion.center": [0.3, 0.2]})
    cfg3 = config.loads(CONFIG.format(dim=3, height=0.1)).with_overrides({**over, "motion.center": [0.3, 0.1, 0.2]})
    pts = np.array([[0.0, 0.0], [0.92, 0.0], [0.92, 0.62], [0.1, 0.3]])
    pts3 = np.c_[pts[:, 0], np.full(len(pts), 0.17), pts[:, 1]]  # the same points at some width y
    mp, mp3 = problem.motion_params(cfg), problem.motion_params(cfg3)
    for a, b in zip(motion.params_of(cfg), mp):  # NumPy and jnp parameters of the config agree
        assert isinstance(a, np.ndarray) and isinstance(b, jax.Array)
        np.testing.assert_array_equal(a, np.asarray(b))
    for t in (-0.1, 0.0, 0.2, 0.7, 1.9, 2.8, 3.5):
        got = plot._pose(pts, t, cfg)
        assert isinstance(got, np.ndarray) and not isinstance(got, jax.Array)  # drawn without JAX
        want = np.asarray(motion.pose(jnp.asarray(pts), jnp.asarray(t, jnp.float64), mp))
        np.testing.assert_allclose(got, want, atol=1e-12)
        tank = plot.outlines(cfg, t)[0]
        np.testing.assert_allclose(tank[:3], want[:3], atol=1e-12)  # the drawn tank corners
        # 3-D: the (x, vertical) plane of the solver's pose about the 3-D centre
        want3 = np.asarray(motion.pose(jnp.asarray(pts3), jnp.asarray(t, jnp.float64), mp3))
        np.testing.assert_allclose(plot._pose(pts, t, cfg3), want3[:, [0, 2]], atol=1e-12)
    assert abs(float(motion.angles(jnp.asarray(1.9), mp)[0])) > 0.1  # the check is not of a tank at rest
    still = config.loads(CONFIG.format(dim=2, height=0.1)).with_overrides({"motion.kind": "none"})
    np.testing.assert_array_equal(plot._pose(pts, 1.0, still), pts)
    assert plot.motion_title(cfg).startswith("roll 8° (phase 30°) + sway 0.05 m (phase -45°) at ω = 4 rad/s")
    assert len(plot.outlines(cfg, 1.0)) == 2  # the tank and the baffle
