"""Vectorised sweeps (mpsjax.sweep).

Reference: independent runs.  A vmapped sweep over N baffle heights must equal N separate
``simulate.run`` calls (float64: every probe series within 1e-6 relative), and the same sweep
sharded over two (virtual CPU) devices must equal the unsharded one."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mpsjax import cli, io, simulate, sweep
from mpsjax.config import ConfigError

from scenes import DESIGN_OVERRIDES, design_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEIGHTS = [0.09, 0.15, 0.21]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    cfg = design_config()
    out = tmp_path_factory.mktemp("sweep")
    return cfg, sweep.sweep(cfg, "baffles.0.height", HEIGHTS, str(out)), out


def test_sweep_equals_separate_runs(swept, tmp_path):
    """Each member's probe series equals a separate run of the config at that height."""
    cfg, res, out = swept
    assert [m["status"] for m in res["members"]] == ["ok"] * 3
    for i, h in enumerate(HEIGHTS):
        d = tmp_path / f"run{i}"
        s = simulate.run(cfg.with_overrides({"baffles.0.height": h}), str(d), progress=False)
        ser = io.read_series(str(d / "series.csv"))
        for j, p in enumerate(["P1", "P2"]):
            a, b = np.asarray(ser[p]), res["series"][i]["probes"][:, j]
            assert a.shape == b.shape
            assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))
            assert res["members"][i]["peaks"][p] == pytest.approx(s["peaks"][p], rel=1e-6)
        np.testing.assert_allclose(ser["time"], res["series"][i]["t"], rtol=1e-12)
    # the heights matter: the sweep is not one run repeated
    p1 = [m["peaks"]["P1"] for m in res["members"]]
    assert max(p1) - min(p1) > 10.0


def test_sweep_outputs(swept):
    cfg, res, out = swept
    lines = open(out / "sweep.csv").read().splitlines()
    assert lines[0].startswith("baffles.0.height,status,peak_P1,peak_P2")
    assert len(lines) == 4 and all(",ok," in ln for ln in lines[1:])
    assert (out / "sweep.png").stat().st_size > 1000
    assert len(os.listdir(out / "series")) == 3
    s = json.load(open(out / "summary.json"))
    assert s["values"] == HEIGHTS and len(s["members"]) == 3


def test_unstable_member_is_reported_and_others_finish():
    """A member rolled hard and fast goes unstable; the gentle one finishes, as alone."""
    cfg = design_config(motion__frequency=25.0, solver__cfl_max=0.5, run__settle_time=0.02, run__end_time=0.12)
    res = sweep.sweep(cfg, "motion.roll_amplitude", [1.0, 30.0], plot=False)
    st = [m["status"] for m in res["members"]]
    assert st == ["ok", "unstable"], [m["message"] for m in res["members"]]
    assert "unstable at step" in res["members"][1]["message"]


def test_bad_sweeps_are_refused():
    cfg = design_config()
    with pytest.raises(ConfigError, match="--param"):
        sweep.member_configs(cfg, "tank.length", [0.5])
    with pytest.raises(ConfigError, match="baffles.0.height"):
        sweep.member_configs(cfg, "baffles.0.height", [0.15, 0.7])
    with pytest.raises(ConfigError, match="--values"):
        sweep.parse_values("0.1:0.2")
    np.testing.assert_allclose(sweep.parse_values("0.05:0.31:14"), np.linspace(0.05, 0.31, 14))
    assert cli.main(["sweep", os.path.join(ROOT, "configs", "study_case2.toml"), "--param", "l0",
                     "--values", "0.01,0.02", "--out", "/nonexistent"]) == 2


SHARDED = r"""
import os, sys, json
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
sys.path.insert(0, {tests!r})
import jax
jax.config.update("jax_enable_x64", True)
from mpsjax import simulate, sweep
from scenes import design_config
simulate.enable_compilation_cache({cache!r})
cfg = design_config(**{{"run__end_time": 0.1}})
vals = [0.09, 0.15, 0.21]
two = sweep.sweep(cfg, "baffles.0.height", vals, plot=False)
one = sweep.sweep(cfg, "baffles.0.height", vals, devices=jax.devices()[:1], plot=False)
diff = max(float(abs(a["probes"] - b["probes"]).max()) for a, b in zip(two["series"], one["series"]))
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
