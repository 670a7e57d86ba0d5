"""Checkpoints and --resume (mpsjax.checkpoint): a run killed with SIGKILL and resumed writes the
same series as one never interrupted; resume cuts rows written after the checkpoint; an unstable
run leaves failure.vtp and a checkpoint at its last good chunk boundary; a run too big for memory
is refused before compiling.  All on the small tank of tests/scenes.py (l0 = 0.04)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from mpsjax import checkpoint, cli, config, io, memory, problem, simulate

from scenes import SMALL_TANK

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# a rolling small tank: 50 fluid particles, 600 steps in chunks of 50, a checkpoint every 100 steps
# (keep 4), a snapshot every 150 steps
ROLLING = SMALL_TANK + """
[motion]
kind = "roll"
roll_amplitude = 4.0
frequency = 5.0
[run]
end_time = 0.6
output_interval = 0.01
chunk_steps = 50
checkpoint_every = 0.1
checkpoint_keep = 4
snapshot_interval = 0.15
progress = false
[[probes]]
name = "P1"
position = [0.0, 0.06]
[[gauges]]
name = "G1"
x = 0.2
"""

# a coarse dam break (3 x 8 particles) with dt at the config's CFL bound, collision off and the CFL
# check relaxed: a fluid particle goes through the floor at step 6 (chunks of 2 steps)
BREAKING = SMALL_TANK.replace("fill_depth = 0.2", "fill_depth = 0.0") + """
[[blocks]]
lower = [0.0, 0.0]
upper = [0.16, 0.32]
[run]
end_time = 0.5
output_interval = 0.012
chunk_steps = 2
checkpoint_every = 1.0
progress = false
[[probes]]
name = "P1"
position = [0.4, 0.04]
"""
BREAKING_SET = {"solver.dt": 0.012, "solver.cfl_max": 10.0, "solver.collision": False}


def _env():
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.setdefault("MPSJAX_CACHE", os.path.join(ROOT, ".cache", "jax"))  # the tests' compilation cache
    return env


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The rolling tank run uninterrupted (in this process): (config file, output folder, summary)."""
    d = tmp_path_factory.mktemp("ckpt")
    f = d / "rolling.toml"
    f.write_text(ROLLING)
    out = d / "ref"
    s = simulate.run(config.load(str(f)), str(out), progress=False)
    assert s["status"] == "ok", s["message"]
    return f, out, s


def test_reference_checkpoints(reference):
    """Checkpoints fall on chunk boundaries (every 100 steps), the last at the end; only
    checkpoint_keep = 4 are kept; each holds the state, the spec and the host loop's metadata."""
    f, out, s = reference
    assert s["checkpoints"]["steps"] == [300, 400, 500, 600]
    assert checkpoint.latest(str(out)) == 600
    meta = checkpoint.read_meta(str(out), 500)
    mem = meta["members"][0]
    assert meta["step"] == 500 and mem["steps_done"] == 500 and mem["stats"]["rows"] == 50
    assert meta["spec"]["capacity"] == s["neighbor_capacity"] and meta["labels"] == [0]
    assert [os.path.basename(p) for _, p in mem["snapshots"]] == [f"snapshot_{i:05d}.vtp" for i in range(4)]
    cfg = config.load(str(f))
    st, params, consts, _ = problem.split(cfg, spec=checkpoint.spec_from_json(meta["spec"]))
    one = jax.eval_shape(lambda c, p: problem.init_state(st, c, p), consts, params)
    like = jax.tree.map(lambda a: jax.ShapeDtypeStruct((1,) + a.shape, a.dtype), one)  # a batch of one member
    state = checkpoint.restore(str(out), 500, like)
    assert int(state.step[0]) == 500 and abs(float(state.t[0]) - 0.5) < 1e-9
    assert state.nbr.idx.shape == (1, consts.kind.shape[0], s["neighbor_capacity"])
    assert s["memory_estimate_bytes"] > 0


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_sigkill_then_resume_matches_uninterrupted(reference, tmp_path):
    """`mpsjax run` in a subprocess, SIGKILLed once two checkpoints exist, then `--resume`d: series.csv
    is the uninterrupted run's, character for character (float64 repr), and the peaks are equal."""
    f, ref_out, ref = reference
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "mpsjax.cli", "run", str(f), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while (checkpoint.latest(str(out)) or 0) < 200 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert not (out / "summary.json").exists()  # it really stopped mid-run
    killed_at = checkpoint.latest(str(out))
    assert 200 <= killed_at < 600
    r = subprocess.run(cmd + ["--resume"], env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "resuming from checkpoint step" in r.stderr
    assert (out / "series.csv").read_text() == (ref_out / "series.csv").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["resumed_from_step"] == killed_at
    for k in ("peaks", "peaks_raw", "probe_noise_rms", "steps", "cg_iterations", "worst_cfl", "final_max_speed"):
        assert s[k] == ref[k], k
    assert (out / "snapshots.pvd").read_text() == (ref_out / "snapshots.pvd").read_text()
    assert (out / "snapshots" / "snapshot_00004.vtp").read_bytes() == (ref_out / "snapshots" / "snapshot_00004.vtp").read_bytes()


def test_resume_cuts_rows_after_the_checkpoint(reference, tmp_path, capsys):
    """A folder killed after writing rows past its latest checkpoint (and with a half-written row and a
    temporary / unfinalized checkpoint folder lying about): --resume drops those rows and rewrites them,
    no row lost or repeated; a --resume whose config differs is exit code 2 naming the key, except
    for a failure threshold (solver.speed_max here): it goes into config.toml and the run continues."""
    f, ref_out, ref = reference
    out = tmp_path / "cut"
    shutil.copytree(ref_out, out)
    for step in (500, 600):  # as if killed between the rows of steps 400..600 and their checkpoints
        shutil.rmtree(out / "checkpoints" / str(step))
    os.makedirs(out / "checkpoints" / "600.orbax-checkpoint-tmp-1234" / "state")  # a save cut short
    os.makedirs(out / "checkpoints" / "650")  # a step folder without orbax's commit file
    with open(out / "series.csv", "a") as fh:
        fh.write("0.605,1,2,3,4,5,6\n0.615,1,2")
    os.remove(out / "summary.json")
    assert checkpoint.latest(str(out)) == 400

    code = cli.main(["run", str(f), "--out", str(out), "--resume", "--set", "solver.gamma=0.02"])
    err = capsys.readouterr().err
    assert code == 2 and "solver.gamma" in err and "0.01" in err, err
    assert (out / "series.csv").read_text().endswith("0.615,1,2")  # nothing touched

    shutil.rmtree(out / "checkpoints" / "650")
    s = simulate.run(config.load(str(f), {"solver.speed_max": 5.0}), str(out), progress=False, resume=True)
    assert "as given now" in capsys.readouterr().err
    assert config.load(str(out / "config.toml")).solver.speed_max == 5.0
    assert s["resumed_from_step"] == 400 and s["status"] == "ok"
    assert (out / "series.csv").read_text() == (ref_out / "series.csv").read_text()
    assert s["peaks"] == ref["peaks"] and s["checkpoints"]["steps"] == [300, 400, 500, 600]
    assert not any("tmp" in n for n in os.listdir(out / "checkpoints"))


def test_unstable_run_failure_snapshot_and_checkpoint(tmp_path, capsys):
    """A run that goes unstable (a particle through the floor) exits 3 naming the failure, writes
    failure.vtp (the last good chunk boundary, the offending particle flagged), keeps the rows before
    it, and leaves a checkpoint at that boundary that agrees with them.  --resume with no checkpoint
    in DIR says it starts from scratch."""
    f = tmp_path / "breaking.toml"
    f.write_text(BREAKING)
    out = tmp_path / "out"
    args = ["run", str(f), "--out", str(out), "--no-progress", "--resume"]
    for k, v in BREAKING_SET.items():
        args += ["--set", f"{k}={str(v).lower()}"]
    code = cli.main(args)
    err = capsys.readouterr().err
    assert code == 3, err
    assert "no checkpoint" in err and "starting from scratch" in err
    assert "unstable at step" in err and ("beyond a wall face" in err or "NaN" in err) and "failure.vtp" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "unstable" and s["failure_snapshot"] == "failure.vtp"
    failing = int(s["message"].split("unstable at step ")[1].split()[0])  # 1-based; measured: 6
    boundary = 2 * ((failing - 1) // 2)  # start of its 2-step chunk
    assert boundary >= 2, s["message"]
    bad = int(s["message"].split(" flagged")[0].rsplit("particle ", 1)[1])
    assert "first: particle" not in s["message"] or f"first: particle {bad} " in s["message"]
    pts, fields = io.read_vtp(str(out / "failure.vtp"))
    assert set(fields) >= {"velocity", "pressure", "kind", "flagged"}
    assert fields["flagged"].dtype == np.int8 and fields["flagged"].sum() == 1
    assert fields["index"][fields["flagged"] == 1].tolist() == [bad]
    assert io.read_vtp_field_data(str(out / "failure.vtp"))["TimeValue"][0] == pytest.approx(boundary * 0.012)
    assert np.isfinite(pts).all()  # the last good state
    # no periodic checkpoint came due (every 1 s): the one there was taken at the failure
    assert checkpoint.latest(str(out)) == boundary and s["checkpoints"]["steps"] == [boundary]
    meta = checkpoint.read_meta(str(out), boundary)
    n_rows = meta["members"][0]["stats"]["rows"]
    rows = io.read_series(str(out / "series.csv"))
    assert n_rows == boundary and len(rows["time"]) >= n_rows  # one row per step (m = 1)
    assert meta["members"][0]["status"] == "unstable" and meta["members"][0]["steps_done"] == boundary
    assert np.all(np.isfinite(np.array(rows["P1"]))) and rows["time"][n_rows - 1] < boundary * 0.012


def test_memory_refusal_before_compiling(tmp_path, capsys):
    """run.memory_limit below the estimate: exit code 2 within seconds (nothing compiled, nothing
    written), the message naming particles, neighbour capacity, estimated and available bytes."""
    f = tmp_path / "c.toml"
    f.write_text(SMALL_TANK)
    t0 = time.perf_counter()
    code = cli.main(["run", str(f), "--out", str(tmp_path / "out"), "--set", "run.memory_limit=1e-5"])
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert took < 3.0, took
    assert len(err.splitlines()) == 1 and "run.memory_limit" in err
    assert "particles" in err and "neighbour capacity" in err and "10000 bytes" in err and "estimated" in err
    assert not (tmp_path / "out").exists()
    est = memory.memory_estimate(10_000, 60, 3, 8)
    assert 20 * 10_000 * 60 * 8 < est < 40 * 10_000 * 60 * 8 * 3
