"""Sweep throughput on the cores of one machine: M members as M serial ``mpsjax run`` processes,
as one ``mpsjax sweep`` vmapped on one CPU device, and as one sweep split over host devices
(``--cpu-devices``), each in a fresh process, one after another, in the same run.

    python experiments/bench_sweep.py [--config study_case2] [--set l0=0.01 ...]
        [--param baffles.0.height] [--values 0.10,0.15,0.20,0.25] [--devices 1,2]
        [--out experiments/results/bench_sweep.md]

Every mode first runs once for one output interval (so the persistent compilation cache holds
its compiled chunk and start-up is what a warm user pays), then the measured run.  Reported per
mode: the wall time of the whole command, the CPU seconds its process used (user + system, from
``getrusage``), the seconds of stepping (the members' ``run_time_s`` + ``settle.wall_time_s``:
compilation and set-up excluded), member-runs per hour and the throughput against the serial
runs, CPU-seconds per particle-step (useful work per core: a mode that keeps both cores busy but
waiting shows it here), and the largest difference of the P1/P2 peaks from the serial runs (the
members are the same runs whichever way they are split: expected 0 up to rounding).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import _common


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _call(args: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of ``python -m mpsjax ARGS`` in a fresh process; raises on failure."""
    c0, t0 = _cpu_children(), time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "mpsjax", *args], capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - c0
    if p.returncode != 0:
        raise RuntimeError(f"mpsjax {' '.join(args)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return wall, cpu


def _member_stats(summary: dict) -> tuple[float, int, dict]:
    """(stepping seconds, particle-steps, peaks) of one member's summary.json."""
    steps = summary["steps"] + summary["settle"]["steps"]
    n = summary["particles"]["fluid"] + summary["particles"]["wall"] + summary["particles"]["dummy"]
    return summary["run_time_s"] + summary["settle"]["wall_time_s"], steps * n, summary["peaks"]


def run_modes(config: str, sets: list[str], param: str, values: list[float], devices: list[int], work: str) -> list[dict]:
    base = ["--no-progress"]
    sets_args = [a for s in sets for a in ("--set", s)]
    vals = ",".join(repr(v) for v in values)
    modes = [("serial runs", None)] + [(f"sweep, {d} CPU device{'s' if d > 1 else ''}", d) for d in devices]
    rows = []
    for label, ndev in modes:
        for warm in (True, False):
            extra = ["--set", "run.end_time=" + repr(_interval(config, sets)), "--set", "run.peak_after=0.0"] if warm else []
            tag = f"{'warm' if warm else 'meas'}_{ndev or 'serial'}"
            wall = cpu = 0.0
            summaries = []
            if ndev is None:
                for i, v in enumerate(values):
                    out = os.path.join(work, f"{tag}_{i}")
                    w, c = _call(["run", config, *sets_args, "--set", f"{param}={v!r}", *extra, "--out", out, *base])
                    wall, cpu = wall + w, cpu + c
                    summaries.append(json.load(open(os.path.join(out, "summary.json"))))
            else:
                out = os.path.join(work, tag)
                wall, cpu = _call(["sweep", config, *sets_args, *extra, "--param", param, "--values", vals,
                                   "--cpu-devices", str(ndev), "--no-plot", "--out", out, *base])
                summaries = json.load(open(os.path.join(out, "summary.json")))["members"]
            if warm:
                continue
            stats = [_member_stats(s) for s in summaries]
            rows.append({"mode": label, "devices": ndev, "wall_s": wall, "cpu_s": cpu,
                         # a sweep's members step together: their stepping time is the batch's, not a sum
                         "step_s": sum(s[0] for s in stats) if ndev is None else max(s[0] for s in stats),
                         "particle_steps": sum(s[1] for s in stats), "peaks": [s[2] for s in stats]})
    ser = rows[0]
    for r in rows:
        r["members_per_h"] = len(values) / r["wall_s"] * 3600
        r["throughput"] = ser["wall_s"] / r["wall_s"]
        r["stepping_throughput"] = ser["step_s"] / r["step_s"]
        r["cpu_us_per_particle_step"] = r["cpu_s"] / r["particle_steps"] * 1e6
        r["peak_diff_pa"] = max(abs(a[k] - b[k]) for pa, pb in zip(r["peaks"], ser["peaks"]) for a, b in [(pa, pb)]
                                for k in a if a[k] is not None and b[k] is not None)
    return rows


def _interval(config: str, sets: list[str]) -> float:
    from mpsjax import config as config_mod

    cfg = config_mod.load(config, dict(config_mod.parse_override(s) for s in sets))
    return cfg.run.output_interval


COLUMNS = {"mode": "mode", "wall s": ("wall_s", ".1f"), "CPU s": ("cpu_s", ".1f"), "stepping s": ("step_s", ".1f"),
           "member-runs/h": ("members_per_h", ".1f"), "throughput (wall)": ("throughput", ".2f"),
           "throughput (stepping)": ("stepping_throughput", ".2f"),
           "CPU µs per particle-step": ("cpu_us_per_particle_step", ".2f"),
           "largest peak difference, Pa": ("peak_diff_pa", ".3g")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="study_case2")
    ap.add_argument("--param", default="baffles.0.height")
    ap.add_argument("--values", default="0.10,0.15,0.20,0.25")
    ap.add_argument("--devices", default="1,2", help="CPU device counts of the sweep modes")
    _common.add_common_args(ap, out=_common.RESULTS / "bench_sweep.md", sets=True)
    a = ap.parse_args(argv)
    sets = a.set if a.set is not None else ["l0=0.01", "run.settle_time=0.1", "run.end_time=0.3"]
    values = [float(v) for v in a.values.split(",")]
    devices = [int(d) for d in a.devices.split(",")]
    with tempfile.TemporaryDirectory() as work:
        rows = run_modes(a.config, sets, a.param, values, devices, work)
    head = (f"{a.config} {' '.join(sets)}, {a.param} = {a.values} ({len(values)} members); {os.cpu_count()} CPUs; "
            f"{time.strftime('%Y-%m-%d')}. Serial: one `mpsjax run` per member, one after another; sweep: one "
            "`mpsjax sweep --cpu-devices N`. Warm compilation cache; each mode alone on the machine.")
    _common.write_table(rows, [a.out], COLUMNS, title=head)
    return 0


if __name__ == "__main__":
    sys.exit(main())
