"""mpsjax.outputs: a member's output folder (series.csv, summary.json with its documented keys,
config.toml that reloads to the run's Config), a folder that holds a run refused unless
overwritten (then without stale snapshots), and the summary's warnings.  The still-water run read
here is tests/runs.py's, shared with test_hydrostatic.py."""
import csv
import json
import os

import numpy as np
import pytest

from mpsjax import config, outputs, simulate
from mpsjax.records import Record
from mpsjax.schedule import Schedule
from runs import CONFIGS, HYDROSTATIC_GAUGE, hydrostatic_2d as _hydrostatic_2d, small_cfg


@pytest.fixture(scope="module")
def hydrostatic_2d(tmp_path_factory):
    """(exit code, folder) of configs/hydrostatic.toml as bundled, with a mid-tank water-level gauge."""
    return _hydrostatic_2d(tmp_path_factory)


def test_outputs_and_summary_keys(hydrostatic_2d):
    """series.csv has time, one column per probe, front_x, max_speed (largest of the interval), cg_iters and n_surface (fluid free-surface particles; means); summary.json the documented keys;
    config.toml is the resolved config and reloads to the same Config."""
    code, out = hydrostatic_2d
    assert code == 0
    with open(out / "series.csv") as fh:
        header = next(csv.reader(fh))
    assert header == ["time", "P1", "P2", "front_x", "G_mid", "wall_force_left", "wall_force_right", "max_speed",
                      "cg_iters", "n_surface", "volume", "dt"]
    s = json.load(open(out / "summary.json"))
    for k in ("status", "peaks", "peaks_raw", "escaped_particles", "particles", "steps", "wall_time_s",
              "compile_time_s", "particle_steps_per_s", "step_time_s", "cg_iterations", "worst_cfl", "worst_residual",
              "time_step"):
        assert k in s, k
    assert set(s["peaks"]) == {"P1", "P2"} and s["particles"]["fluid"] == 92 * 31
    assert s["cg_iterations"]["max"] < 1000 and s["worst_residual"] <= 1e-6  # the bundled config's float32 cg_tol
    tq = s["step_time_s"]
    assert tq["chunks"] >= 1 and 0 < tq["q25"] <= tq["median"] <= tq["q75"]
    c = config.load(str(out / "config.toml"))
    assert c == config.load(os.path.join(CONFIGS, "hydrostatic.toml"), HYDROSTATIC_GAUGE)


def test_folder_refused_then_overwritten_without_stale_snapshots(tmp_path):
    """A second run into a folder that holds one is refused (ConfigError naming --out); with
    overwrite the old snapshots go, so none sits beside the new config."""
    out = str(tmp_path / "r")
    s = simulate.run(small_cfg(run__snapshot_times=[0.05, 0.1]), out)
    assert len(s["snapshots"]) == 2 and os.path.exists(os.path.join(out, "snapshots.pvd"))
    with pytest.raises(config.ConfigError, match="--out"):
        simulate.run(small_cfg(), out)
    s2 = simulate.run(small_cfg(), out, overwrite=True)
    assert s2["snapshots"] == [] and not os.path.exists(os.path.join(out, "snapshots"))
    assert "provenance" in json.load(open(os.path.join(out, "summary.json")))


def test_claim_refuses_a_file(tmp_path):
    """--out naming a file (not a folder) is a ConfigError naming --out, even with overwrite; a
    folder that does not exist yet, or an empty one, is claimed as it is."""
    f = tmp_path / "a.txt"
    f.write_text("mine")
    for kw in ({}, {"overwrite": True}):
        with pytest.raises(config.ConfigError, match="--out.*is a file"):
            outputs.claim(str(f), **kw)
    assert f.read_text() == "mine"
    outputs.claim(str(tmp_path / "new"))
    (tmp_path / "empty").mkdir()
    outputs.claim(str(tmp_path / "empty"))
    assert not (tmp_path / "new").exists() and os.listdir(tmp_path / "empty") == []


def test_member_summary_counts_and_empty_peak_window():
    """member_summary: particle counts by kind, the step-time quartiles of the full chunks, and a
    warning naming run.peak_after (peaks null) when the record holds no output interval after it
    (here a record with no rows)."""
    from mpsjax import scene as scene_mod

    cfg = small_cfg()
    sched = Schedule.of(cfg)
    kinds = np.array([scene_mod.FLUID] * 3 + [scene_mod.WALL] * 2 + [scene_mod.DUMMY] + [scene_mod.INACTIVE] * 4)
    timing = outputs.Timing(wall_s=2.0, compile_s=1.0, run_s=0.5, settle_s=0.1, ck_s=0.0, setup={"scene_s": 0.0, "init_s": 0.0},
                            chunk_times=[1.0, 2.0, 3.0, 4.0, 5.0], chunk=sched.chunk)
    s = outputs.member_summary(cfg, Record(cfg, sched.n_total), "ok", "", kinds, timing, sched, snapshots=[], solver={},
                               failure_snapshot=None, checkpoints=None, resumed_from_step=None,
                               batch={"members": 1, "devices": 1, "member": 0, "label": 0}, provenance={})
    assert s["particles"] == {"fluid": 3, "wall": 2, "dummy": 1, "inactive": 4}
    assert s["message"] == "finished" and s["settle"]["steps"] == sched.settle == 30
    assert s["step_time_s"]["median"] == 3.0 and s["step_time_s"]["q25"] == 2.0 and s["step_time_s"]["chunks"] == 5
    assert s["peaks"] == {"P1": None} and "run.peak_after" in s["warnings"][0]
