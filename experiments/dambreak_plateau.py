"""Why the Lobovsky plateau error grows as l0 shrinks: the probe's footprint, or the flow?

    python experiments/dambreak_plateau.py [--l0 0.02 0.01 0.007] [--set KEY=VALUE ...] [--tag NAME]
                                           [--out experiments/results/dambreak_plateau.csv]

Runs configs/dambreak_lobovsky.toml (as experiments/dambreak_lobovsky.py does: dt scaled with l0
from 5e-4 s at 0.01 m, 2 ms rows) at each l0 with a particle snapshot every 4 ms through the
plateau window, t* = t sqrt(g/H) in [4, 5.5) (analysis.PLATEAU_WINDOW: t = 0.699-0.959 s, 66
snapshots), and reads from the same snapshots:

- the wall pressure at the paper's sensors 1 (3 mm) and 3 (30 mm), p* = p / (rho g H), averaged
  over the snapshots, under several probe footprints: the default (a W-weighted mean of the fluid
  pressure within 2.1 l0 of a point 1 l0 from the wall: the footprint shrinks with l0), the same
  footprint fixed in metres at l0 = 0.02's size (2 cm from the wall, radius 4.2 cm) and at
  l0 = 0.01's (1 cm, 2.1 cm), and the pressure of the wall particle nearest the sensor (the wall's
  first layer), each with its % from the measured plateau (tests/data, "peak event 5");
- the water held against the wall: the equivalent depth (fluid area within w of the wall over w)
  for w = 3, 6, 10 and 20 cm, its mean upward speed within 3 cm, and the highest fluid particle
  within 3 cm of the wall (the run-up jet's top).

If the footprint were the cause, the fixed-metre footprints would read the same at every l0; if
the flow is, they move with the equivalent depth.  One row per l0, cached beside its run folder
under --work (--fresh reruns); the CSV and its Markdown twin hold every cached row of the chosen
l0 and tag.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

import _common

_common.setup()
from mpsjax import analysis, config, io, simulate  # noqa: E402
from mpsjax.kernels import weight_np  # noqa: E402

H = 0.3
SENSORS = {"P1": (0.003, "lobovsky2014_H300_pressure_P1_y3mm.csv"), "P3": (0.03, "lobovsky2014_H300_pressure_P3_y30mm.csv")}
SNAP_DT = 0.004
STRIPS = (0.03, 0.06, 0.1, 0.2)


def measured_plateaus() -> dict:
    """{sensor: the measured plateau p*} (analysis.impact_metrics of the stored series)."""
    out = {}
    for name, (_, f) in SENSORS.items():
        d = np.loadtxt(_common.DATA / f, delimiter=",", comments="#", skiprows=4)
        out[name] = analysis.impact_metrics(d[:, 0], d[:, 1])["plateau"]
    return out


def probe(x, y, p, sel, wall_x: float, ys: float, offset: float, radius: float) -> float:
    """W-weighted mean pressure, Pa, of the particles in sel within radius (m) of the point offset
    (m) from the wall at x = wall_x and height ys (m); 0 where none is within reach."""
    d = np.hypot(x - (wall_x - offset), y - ys)
    w = weight_np(d, radius) * sel
    return float((w * p).sum() / w.sum()) if w.sum() > 0 else 0.0


def snapshot_fields(cfg, path: str) -> dict:
    """The readings of one snapshot (see the module docstring); pressures in Pa, lengths in m."""
    pts, fd = io.read_vtp(path)
    x, y = pts[:, 0], pts[:, 1]
    p, kind, v = fd["pressure"].astype(float), fd["kind"], fd["velocity"]
    fluid, wall = kind == 0, kind == 1
    l0, wall_x = cfg.l0, cfg.tank.length
    first = wall & (x > wall_x - 1e-9) & (x < wall_x + l0)  # the wall's first particle layer
    r = {}
    for name, (ys, _) in SENSORS.items():
        r[f"{name}_default"] = probe(x, y, p, fluid, wall_x, ys, cfg.probe.offset * l0, cfg.probe.radius * l0)
        r[f"{name}_2cm"] = probe(x, y, p, fluid, wall_x, ys, 0.02, 0.042)
        r[f"{name}_1cm"] = probe(x, y, p, fluid, wall_x, ys, 0.01, 0.021)
        k = np.flatnonzero(first)
        r[f"{name}_wall"] = float(p[k[np.argmin(np.abs(y[k] - ys))]]) if k.size else float("nan")
    for w in STRIPS:
        r[f"depth_{w:g}"] = float((fluid & (x > wall_x - w)).sum() * l0 ** cfg.dim / w)
    near = fluid & (x > wall_x - 0.03)
    r["up_speed_0.03"] = float(v[near, 1].mean()) if near.any() else 0.0
    r["jet_top"] = float(y[near].max() + l0 / 2) if near.any() else 0.0
    return r


def measure(cfg, out: str, s: dict, plateaus: dict) -> dict:
    """The row of one run: snapshot means, p* and % from the measured plateau."""
    snaps = [snapshot_fields(cfg, f) for _, f in io.read_pvd(str(pathlib.Path(out, "snapshots.pvd")))]
    if not snaps:
        raise SystemExit(f"{out}: no snapshots in the plateau window (status {s['status']})")
    mean = {k: float(np.mean([r[k] for r in snaps])) for k in snaps[0]}
    rho_g_h = cfg.fluid.density * cfg.fluid.gravity * H
    row = {"status": s["status"], "snapshots": len(snaps)}
    for k, val in mean.items():
        sensor = k.split("_")[0]
        if sensor in SENSORS:
            row[f"{k}_p*"] = round(val / rho_g_h, 4)
            row[f"{k}_err_%"] = round(100 * (val / rho_g_h / plateaus[sensor] - 1), 1)
        else:
            row[k] = round(val, 4)
    row["wall_s"] = round(s["wall_time_s"], 1)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=[0.02, 0.01, 0.007], sets=True, work="/tmp/mpsjax_dambreak_plateau", fresh=True,
                            out=_common.RESULTS / "dambreak_plateau.csv")
    ap.add_argument("--tag", default="default", help="a name for the overrides' rows")
    a = ap.parse_args(argv)
    overrides = dict(config.parse_override(s) for s in a.set or [])
    plateaus = measured_plateaus()
    g = 9.81
    t0, t1 = (w / math.sqrt(g / H) for w in analysis.PLATEAU_WINDOW)
    snaps = [round(t, 4) for t in np.arange(round(t0, 3), t1, SNAP_DT)]
    rows = []
    for l0 in a.l0:
        ov = {"l0": l0, "solver.dt": 5e-4 * l0 / 0.01, "run.progress": False, "run.snapshot_times": snaps, **overrides}
        ov["run.output_interval"] = max(1, round(0.002 / ov["solver.dt"])) * ov["solver.dt"]
        cfg = config.load(str(_common.CONFIGS / "dambreak_lobovsky.toml"), ov)
        out = f"{a.work}/{a.tag}_l0_{l0:g}"
        head = {"tag": a.tag, "l0": l0}
        row = _common.run_row(pathlib.Path(out, "plateau.json"), head,
                              lambda: simulate.run(cfg, out, progress=False, overwrite=True),
                              lambda s: measure(cfg, out, s, plateaus), fresh=a.fresh)
        rows.append(row)
        print(row, flush=True)
    title = (f"The Lobovsky plateau (t* {analysis.PLATEAU_WINDOW[0]}-{analysis.PLATEAU_WINDOW[1]}, "
             f"measured p* {plateaus['P1']:.4f} / {plateaus['P3']:.4f} at sensors 1 / 3) from {len(snaps)} snapshots "
             f"4 ms apart, under fixed-metre probe footprints, with the water held against the wall.  Command: "
             f"python experiments/dambreak_plateau.py --l0 {' '.join(f'{v:g}' for v in a.l0)}"
             + "".join(f" --set {s}" for s in a.set or []) + (f" --tag {a.tag}" if a.tag != "default" else ""))
    _common.write_table(rows, pathlib.Path(a.out), title=title, echo=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
