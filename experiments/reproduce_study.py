"""Reproduce the reference sloshing study (docs/scenes.md): the validation case and
Cases 1-4, an 8-degree roll about the tank's centre, with and without a horizontal baffle.

Writes, under --out (default experiments/results/study):
  <case>/                 each run's series.csv, summary.json, config.toml, snapshots (.vtp/.pvd)
  histories.png           P1 and P2 against time, a panel per case (5 ms box-filter means)
  snapshots.png           particles coloured by pressure with the tank outline, at four phases of
                          the last full excitation period (rows: cases)
  peaks.csv, peaks.md     peak P1 and P2 per case (t >= peak_after: the impulsive start left out),
                          change relative to Case 1, raw per-step peaks, start spike, pressure
                          noise, CG iterations, CFL, escaped particles, wall time

    python experiments/reproduce_study.py                    # l0 = 0.007, 10 s (hours on 2 cores)
    python experiments/reproduce_study.py --l0 0.01 --end-time 4 --cases case1 case4

A case whose output folder already holds a finished run of the same resolved config is not run
again (use --force); one stopped part-way (killed, or stopped by a failure threshold since raised,
solver.speed_max or solver.cfl_max) continues from its latest checkpoint.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

import _common

_common.setup()
from mpsjax import checkpoint, config, io, plot, problem, simulate  # noqa: E402

CASES = {
    "validation": "study_validation",
    "case1": "study_case1",
    "case2": "study_case2",
    "case3": "study_case3",
    "case4": "study_case4",
}
TITLES = {
    "validation": "Validation: ω = 2.0 rad/s, no baffle",
    "case1": "Case 1: ω = 4.0 rad/s, no baffle",
    "case2": "Case 2: ω = 4.0, baffle at 0.10 m",
    "case3": "Case 3: ω = 4.0, baffle at 0.20 m",
    "case4": "Case 4: ω = 4.0, baffle at 0.31 m (still-water level)",
}
PHASES_DEG = (0.0, 90.0, 180.0, 270.0)


def snapshot_times(omega: float, end_time: float) -> list[float]:
    """Times (s) of four phases (0, 90, 180, 270 deg of omega t) in the last full period."""
    period = 2 * math.pi / omega
    k = math.floor(end_time / period) - 1
    if k < 0:
        return [end_time * f for f in (0.25, 0.5, 0.75, 1.0)]
    return [(k + ph / 360.0) * period for ph in PHASES_DEG]


def case_config(name: str, args) -> config.Config:
    """The bundled config of a case with the command line's overrides."""
    over = {"l0": args.l0, "run.end_time": args.end_time, "dim": args.dim, "run.progress": args.progress}
    if args.precision:
        over["solver.precision"] = args.precision
        if args.precision == "float64":  # the package's tolerance (study_case1 ships float32 with 1e-5)
            over["solver.cg_tol"] = 1e-8
    dt = dict(kv.split("=") for kv in args.case_dt).get(name) if args.case_dt else None
    if dt or args.dt:
        over["solver.dt"] = float(dt) if dt else args.dt
    cfg = config.load(str(_common.CONFIGS / f"{CASES[name]}.toml"), over)
    return cfg.with_overrides({"run.snapshot_times": snapshot_times(cfg.motion.frequency, cfg.run.end_time)})


def _same_run(d: pathlib.Path, cfg: config.Config) -> bool:
    """Whether d holds a run of cfg, but for the failure thresholds (checkpoint.RESUME_MAY_CHANGE),
    which stop a run and do not change it."""
    try:
        checkpoint.check_config(str(d), cfg)
        return True
    except config.ConfigError:
        return False


def run_case(name: str, cfg: config.Config, out: pathlib.Path, force: bool) -> dict:
    """Run one case unless a finished run of it is there already: the same config, and, where a
    failure threshold differs, one the finished run also met (its largest fluid speed and worst CFL).
    A case stopped part-way (killed, or stopped by a threshold since raised) continues from its
    latest checkpoint."""
    d = out / name
    summ = d / "summary.json"
    same = not force and (d / "config.toml").exists() and _same_run(d, cfg)
    if same and summ.exists():
        s = json.loads(summ.read_text())
        ser = io.read_series(str(summ.parent / "series.csv"))
        fastest = max(ser["max_speed"]) if ser.get("max_speed") else float("inf")
        met = fastest <= problem.speed_bound(cfg) and s["worst_cfl"] <= cfg.solver.cfl_max
        if s.get("status") == "ok" and met:
            print(f"{name}: kept the finished run in {d}", flush=True)
            return s
    resume = same and checkpoint.latest(str(d)) is not None
    print(f"{name}: {'resuming' if resume else 'running'} ({cfg.dim}-D, l0 = {cfg.l0}, {cfg.run.end_time} s)", flush=True)
    t0 = time.perf_counter()
    s = simulate.run(cfg, str(d), resume=resume, overwrite=not resume)
    print(f"{name}: {s['status']} in {time.perf_counter() - t0:.0f} s; peaks {s['peaks']}", flush=True)
    return s


def start_spike(series: dict, probe: str, before: float) -> float:
    """Largest series value (Pa) before t = before (the impulsive-start spike)."""
    t = np.asarray(series["time"])
    v = np.asarray(series[probe])[t < before]
    return float(v.max()) if v.size else float("nan")


def table(rows: list[dict], out: pathlib.Path) -> None:
    """peaks.csv and peaks.md."""
    cols = ["case", "dt", "omega", "baffle_z", "status", "simulated_s", "peak_P1", "dP1_vs_case1_pct", "peak_P2", "dP2_vs_case1_pct",
            "raw_peak_P1", "raw_peak_P2", "start_spike_P1", "noise_P1", "noise_P2", "cg_mean", "cg_max",
            "worst_cfl", "escaped", "wall_time_s"]
    pa, pct = "{:.0f}", "{:+.1f} %"
    _common.write_table(rows, [out / "peaks.csv", out / "peaks.md"], [
        ("case", "case"), ("run", lambda r: f"{r['status']}, {r['simulated_s']:.2f} s"), ("Δt (s)", ("dt", "g")),
        ("ω (rad/s)", ("omega", ".1f")), ("baffle z (m)", "baffle_z"), ("peak P1 (Pa)", ("peak_P1", pa)),
        ("vs Case 1", ("dP1_vs_case1_pct", pct)), ("peak P2 (Pa)", ("peak_P2", pa)), ("vs Case 1", ("dP2_vs_case1_pct", pct)),
        ("raw peak P1 / P2 (Pa)", lambda r: f"{_common.fmt(r['raw_peak_P1'], pa)} / {_common.fmt(r['raw_peak_P2'], pa)}"),
        ("start spike P1 (Pa)", ("start_spike_P1", pa)),
        ("noise P1 / P2 (Pa rms)", lambda r: f"{_common.fmt(r['noise_P1'], pa)} / {_common.fmt(r['noise_P2'], pa)}"),
        ("CG mean / max", lambda r: f"{r['cg_mean']:.0f} / {r['cg_max']}"), ("worst CFL", ("worst_cfl", ".3f")),
        ("escaped", "escaped"), ("wall (s)", ("wall_time_s", ".0f"))], csv_columns=cols)


def snapshot_figure(names: list[str], cfgs: dict, out: pathlib.Path) -> None:
    """snapshots.png: a row per case, a column per phase."""
    panels = []
    for name in names:
        pvd = out / name / "snapshots.pvd"
        if not pvd.exists():
            continue
        row = []
        for t, f in io.read_pvd(str(pvd)):
            pts, fields = io.read_vtp(f)
            dim = cfgs[name].dim
            xz = pts[:, [0, 1]] if dim == 2 else pts[:, [0, 2]]
            kind = fields["kind"]
            if dim == 3:  # a slab at mid-width
                y = pts[:, 1]
                keep = np.abs(y - cfgs[name].tank.width / 2) < cfgs[name].l0
                xz, kind, pres = xz[keep], kind[keep], fields["pressure"][keep]
            else:
                pres = fields["pressure"]
            row.append({"title": f"{name}, {plot.phase_label(t, cfgs[name].motion.frequency)}", "points": xz,
                        "pressure": pres, "kind": kind, "outlines": plot.outlines(cfgs[name], t)})
        panels.append(row)
    if panels:
        plot.snapshot_panels(panels, str(out / "snapshots.png"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common.add_common_args(ap, l0=0.007, end_time=10.0, precision=None, out=_common.RESULTS / "study")
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3))
    ap.add_argument("--dt", type=float, default=None, help="time step, s (default: the configs' 5e-4)")
    ap.add_argument("--case-dt", nargs="+", default=None, metavar="CASE=DT",
                    help="time step of a case, overriding --dt (e.g. case3=5e-4)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--force", action="store_true", help="rerun cases that already finished")
    ap.add_argument("--progress", action="store_true", help="progress bar per case")
    args = ap.parse_args(argv)
    for kv in args.case_dt or []:
        name, _, val = kv.partition("=")
        try:
            ok = name in CASES and float(val) > 0
        except ValueError:
            ok = False
        if not ok:
            ap.error(f"--case-dt {kv!r}: expected CASE=DT with CASE one of {list(CASES)} and DT > 0 (s)")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfgs = {n: case_config(n, args) for n in args.cases}
    summaries, series = {}, {}
    t_all = time.perf_counter()
    for n in args.cases:
        summaries[n] = run_case(n, cfgs[n], out, args.force)
        series[n] = io.read_series(str(out / n / "series.csv"))
    base = summaries.get("case1")
    rows = []
    for n in args.cases:
        s, c = summaries[n], cfgs[n]
        rel = lambda p: (100 * (s["peaks"][p] / base["peaks"][p] - 1) if base and n != "case1" else None)
        rows.append({
            "case": n, "dt": c.solver.dt, "omega": c.motion.frequency, "baffle_z": c.baffles[0].height if c.baffles else None,
            "status": s["status"], "simulated_s": s["simulated_time"], "peak_P1": s["peaks"]["P1"], "dP1_vs_case1_pct": rel("P1"),
            "peak_P2": s["peaks"]["P2"], "dP2_vs_case1_pct": rel("P2"),
            "raw_peak_P1": s["peaks_raw"]["P1"], "raw_peak_P2": s["peaks_raw"]["P2"],
            "start_spike_P1": start_spike(series[n], "P1", c.run.peak_after),
            "noise_P1": s["probe_noise_rms"]["P1"], "noise_P2": s["probe_noise_rms"]["P2"],
            "cg_mean": s["cg_iterations"]["mean"], "cg_max": s["cg_iterations"]["max"],
            "worst_cfl": s["worst_cfl"], "escaped": s["escaped_particles"], "wall_time_s": s["wall_time_s"]})
    table(rows, out)
    dts = {n: cfgs[n].solver.dt for n in args.cases}
    dt_note = (f"Δt = {dts[args.cases[0]]:g} s" if len(set(dts.values())) == 1 else
               "Δt = " + ", ".join(f"{n} {dt:g}" for n, dt in dts.items()) + " s")
    note = f"{args.dim}-D, l0 = {args.l0} m, {dt_note}; 5 ms box-filter means"
    plot.time_histories([(TITLES[n], series[n]) for n in args.cases], ["P1", "P2"], str(out / "histories.png"),
                        title="Probe pressure on the left wall, 8° roll", filter_note=note)
    snapshot_figure(args.cases, cfgs, out)
    (out / "README.txt").write_text(f"made by: python experiments/reproduce_study.py {' '.join(argv or sys.argv[1:])}\n"
                                    f"{note}\ntotal wall time {time.perf_counter() - t_all:.0f} s\n")
    return 0 if all(s["status"] == "ok" for s in summaries.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
