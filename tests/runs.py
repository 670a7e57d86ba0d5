"""Runs and configs shared by several test files (beside tests/scenes.py's scenes): the driver's
small tank, and the bundled still-water run, made once per pytest session even when two test
files on two xdist workers read it."""
import fcntl
import json
import os

from mpsjax import cli, config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")


def small_cfg(**extra):
    """tests/scenes.py's SMALL_TANK with one probe, 0.03 s relaxed start, 0.12 s run, 0.01 s rows
    (extra overrides: dotted keys as kwargs with '__' for '.')."""
    from scenes import SMALL_TANK

    ov = {"run.end_time": 0.12, "run.settle_time": 0.03, "run.output_interval": 0.01, "run.progress": False,
          "probes": [{"name": "P1", "position": [0.0, 0.05]}]}
    ov.update({k.replace("__", "."): v for k, v in extra.items()})
    return config.loads(SMALL_TANK, ov)


def once(tmp_path_factory, name: str, make):
    """(make(folder)'s JSON-able result, folder): made by the first caller of this pytest session
    (every xdist worker shares the session's base folder; the others wait on a lock and read)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder, done = root / name, root / f"{name}.json"
    with open(root / f"{name}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            if not done.exists():
                done.write_text(json.dumps(make(folder)))
            return json.loads(done.read_text()), folder
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


HYDROSTATIC_GAUGE = {"gauges.0.name": "G_mid", "gauges.0.x": 0.46}


def hydrostatic_2d(tmp_path_factory):
    """configs/hydrostatic.toml as bundled (l0 = 0.01, 0.2 s relaxed start, then 1 s), through the
    CLI, with a water-level gauge at mid-tank added on the command line: (exit code, folder).
    Read by tests/test_hydrostatic.py and tests/test_outputs.py."""

    def make(out):
        return cli.main(["run", os.path.join(CONFIGS, "hydrostatic.toml"), "--out", str(out), "--no-progress",
                         "--set", 'gauges.0.name="G_mid"', "--set", "gauges.0.x=0.46"])

    return once(tmp_path_factory, "hydrostatic_2d", make)
