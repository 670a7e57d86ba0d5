"""Figures from run outputs: probe time histories (a panel per case) and particle snapshots
coloured by pressure with the tank (and baffle) outline at the snapshot's time.

Matplotlib with the non-interactive Agg backend: figures are written to files, nothing is shown.
Everything here reads files and uses NumPy only (no JAX), so plots can be made on a machine
without the solver's accelerator stack:

* :func:`plot_run` — a run folder (``mpsjax run``: series.csv, summary.json, config.toml,
  optionally snapshots.pvd + snapshots/*.vtp) -> plot_series.png, plot_snapshots.png;
* :func:`plot_sweep` — a sweep folder (sweep.csv, config.toml, members/NNN/ run folders)
  -> plot_sweep.png;
* :func:`plot_dir` — either, by whether the folder holds sweep.csv.
"""
from __future__ import annotations

import csv
import json
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import io, motion  # noqa: E402
from .config import Config  # noqa: E402
from .config import load as load_config  # noqa: E402

__all__ = ["plot_run", "plot_sweep", "plot_dir", "read_sweep_csv", "motion_title", "outlines", "time_histories", "snapshot_panels",
           "phase_label", "optimizer_history"]


def _pose(points: np.ndarray, t: float, cfg: Config) -> np.ndarray:
    """Inertial positions (M, 2), m, of tank-frame points (M, 2) [x, vertical] at time t (s):
    :func:`mpsjax.motion.pose` (roll about motion.center, then sway along x) in the (x, vertical)
    plane."""
    if cfg.motion.kind == "none":
        return points
    mp = motion.params_of(cfg)
    mp = mp._replace(center=mp.center[[0, -1]])
    return motion.pose(np.asarray(points, float), np.float64(t), mp)


def outlines(cfg: Config, t: float) -> list[np.ndarray]:
    """Closed polylines (M, 2), m, inertial [x, vertical], of the tank's inner faces and of every
    baffle plate at time t (s)."""
    L, H = cfg.tank.length, cfg.tank.height
    polys = [np.array([[0, 0], [L, 0], [L, H], [0, H], [0, 0]], float)]
    for b in cfg.baffles:
        z0, z1 = b.height - b.thickness / 2, b.height + b.thickness / 2
        x0, x1 = b.x_start, b.x_start + b.length
        polys.append(np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1], [x0, z0]], float))
    return [_pose(p, t, cfg) for p in polys]


def time_histories(cases: list[tuple[str, dict]], probes: list[str], path: str, title: str = "",
                   filter_note: str = "") -> None:
    """One panel per case, each probe's pressure (kPa) against time (s).

    cases: [(panel title, series dict {column: list})] as read by :func:`mpsjax.io.read_series`."""
    n = len(cases)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.3 * n + 0.6), sharex=True, squeeze=False)
    for ax, (name, s) in zip(axes[:, 0], cases):
        t = np.asarray(s["time"])
        for p in probes:
            ax.plot(t, np.asarray(s[p]) / 1e3, lw=0.8, label=p)
        ax.set_ylabel("p (kPa)")
        ax.set_title(name, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=len(probes))
    axes[-1, 0].set_xlabel("t (s)")
    if title or filter_note:
        fig.suptitle(title + (f"\n{filter_note}" if filter_note else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def snapshot_panels(panels: list[list[dict]], path: str, vmax: float | None = None,
                    title: str = "") -> None:
    """A grid of particle snapshots: panels[row][col] = {"title", "points" (N, 2) [x, vertical] m,
    "pressure" (N,) Pa, "kind" (N,), "outlines" [(M, 2)]}. Fluid is coloured by pressure (kPa),
    wall particles grey; dummies are not drawn.  One colour scale for all panels (0 to vmax, Pa;
    default the largest 99th percentile of the panels' fluid pressures); title: a figure title."""
    rows, cols = len(panels), max(len(r) for r in panels)
    if vmax is None:
        vals = [np.percentile(d["pressure"][d["kind"] == 0], 99.0) for r in panels for d in r if (d["kind"] == 0).any()]
        vmax = max(vals) if vals else 1.0
    if not np.isfinite(vmax) or vmax <= 0:
        vmax = 1.0  # still water at zero pressure, or no fluid: any scale
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols + 1.0, 2.5 * rows + 0.3), squeeze=False,
                             layout="constrained")
    sc = None
    for i, r in enumerate(panels):
        for j in range(cols):
            ax = axes[i, j]
            ax.set_aspect("equal")
            ax.axis("off")
            if j >= len(r):
                continue
            d = r[j]
            x, z = d["points"][:, 0], d["points"][:, 1]
            wall, fl = d["kind"] == 1, d["kind"] == 0
            ax.scatter(x[wall], z[wall], s=0.4, c="0.75", linewidths=0)
            sc = ax.scatter(x[fl], z[fl], s=0.8, c=d["pressure"][fl] / 1e3, cmap="viridis", vmin=0, vmax=vmax / 1e3, linewidths=0)
            for poly in d.get("outlines", []):
                ax.plot(poly[:, 0], poly[:, 1], "k-", lw=0.7)
            ax.set_title(d["title"], fontsize=7)
    if sc is not None:
        fig.colorbar(sc, ax=axes.ravel().tolist(), shrink=0.6, label="p (kPa), fluid; walls grey")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=140)
    plt.close(fig)


def phase_label(t: float, omega: float) -> str:
    """'t = 8.64 s (omega t = 270 deg)' for a snapshot title."""
    ph = math.degrees(omega * t) % 360.0
    return f"t = {t:.2f} s (ωt = {ph:.0f}°)"


def optimizer_history(res: dict, path: str) -> None:
    """Two panels against iteration, one line per start: the parameter (open squares where the
    significance rule held or shrank the next step) and the objective.  res: the dict of
    :func:`mpsjax.optimize.optimize`."""
    hist = res["history"]
    starts = sorted({h["start"] for h in hist})
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.5, 5.5), sharex=True)
    for s in starts:
        rows = [h for h in hist if h["start"] == s]
        it = [h["iteration"] for h in rows]
        a1.plot(it, [h["param"] for h in rows], "o-", ms=3, label=f"start {s}")
        a2.plot(it, [h["objective"] for h in rows], "o-", ms=3)
        bad = [h for h in rows if h["status"] != "ok"]
        if bad:
            a1.plot([h["iteration"] for h in bad], [h["param"] for h in bad], "x", color="red")
        held = [h for h in rows if str(h.get("action", "")).startswith(("held", "shrunk"))]
        if held:  # the significance rule held or shrank the step after these evaluations
            a1.plot([h["iteration"] for h in held], [h["param"] for h in held], "s", mfc="none", ms=7, color="0.3",
                    label="step held or shrunk (|z| < min_z)" if s == starts[0] else None)
    lo, hi = res["bounds"]
    for v in (lo, hi):
        a1.axhline(v, color="gray", lw=0.6, ls="--")
    a1.set_ylabel(res["key"])
    a2.set_ylabel(f"{res['objective']}")
    a2.set_xlabel("iteration")
    a1.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# Plots of output folders: a run (plot_run), a sweep (plot_sweep), either (plot_dir)
# --------------------------------------------------------------------------------------------

RUN_FILES = ("series.csv", "config.toml")  # required in a run folder (summary.json is optional)
MAX_SNAPSHOTS = 4


def motion_title(cfg: Config) -> str:
    """One line describing the config's tank motion, e.g. 'roll 8° at ω = 4 rad/s (period
    1.57 s), impulsive start'."""
    m = cfg.motion
    if m.kind == "none":
        return "tank at rest (no motion)"
    parts = []
    if m.kind in ("roll", "roll_sway"):
        parts.append(f"roll {m.roll_amplitude:g}°" + (f" (phase {m.roll_phase:g}°)" if m.roll_phase else ""))
    if m.kind in ("sway", "roll_sway"):
        parts.append(f"sway {m.sway_amplitude:g} m" + (f" (phase {m.sway_phase:g}°)" if m.sway_phase else ""))
    txt = " + ".join(parts) + f" at ω = {m.frequency:g} rad/s"
    if m.frequency > 0:
        txt += f" (period {2 * math.pi / m.frequency:.3g} s)"
    txt += f", ramp {m.ramp_time:g} s" if m.ramp_time > 0 else ", impulsive start"
    if m.duration > 0:
        txt += f", stops at {m.duration:g} s"
    return txt


def _case_line(cfg: Config) -> str:
    nb = len(cfg.baffles)
    return f"{cfg.dim}-D, l0 = {cfg.l0:g} m, {nb} baffle{'' if nb == 1 else 's'}"


def _need_dir(path: str, what: str) -> str:
    path = os.fspath(path)
    if not os.path.isdir(path):
        raise FileNotFoundError(f"{path}: no such folder (expected {what})")
    return path


def _read_series_checked(path: str) -> dict:
    """io.read_series with the path in every error, and a check that there are rows and a time."""
    try:
        s = io.read_series(path)
    except ValueError as e:
        raise ValueError(f"{path}: unreadable series CSV: {e}") from None
    if "time" not in s:
        raise ValueError(f"{path}: no 'time' column (columns: {', '.join(s)})")
    if not s["time"]:
        raise ValueError(f"{path}: no rows (only the header)")
    return {k: np.asarray(v, float) for k, v in s.items()}


def _read_json(path: str) -> dict:
    if not os.path.exists(path):
        return {}
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: unreadable JSON: {e}") from None


def _load_run(run_dir: str):
    """(config, series, summary) of a run folder; FileNotFoundError naming what is missing."""
    run_dir = _need_dir(run_dir, "a run folder with " + ", ".join(RUN_FILES))
    missing = [f for f in RUN_FILES if not os.path.isfile(os.path.join(run_dir, f))]
    if missing:
        raise FileNotFoundError(
            f"{run_dir}: not a run folder: missing {', '.join(missing)} (a run folder, as "
            f"`mpsjax run` writes it, holds series.csv, summary.json and config.toml)")
    cfg = load_config(os.path.join(run_dir, "config.toml"))
    series = _read_series_checked(os.path.join(run_dir, "series.csv"))
    summary = _read_json(os.path.join(run_dir, "summary.json"))
    return cfg, series, summary


def _series_figure(cfg: Config, s: dict, summary: dict, title: str, path: str) -> None:
    t = s["time"]
    probes = [p.name for p in cfg.probes]
    absent = [p for p in probes if p not in s]
    if absent:
        raise ValueError(f"series has no column for probe(s) {', '.join(absent)} of the config "
                         f"(columns: {', '.join(s)})")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5.6), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1]})
    peaks = summary.get("peaks") or {}
    for p in probes:
        pk = peaks.get(p)
        label = p + (f" (peak {pk / 1e3:.3g} kPa)" if isinstance(pk, (int, float)) else "")
        a1.plot(t, s[p] / 1e3, lw=0.8, label=label)
    if not probes:
        a1.text(0.5, 0.5, "no probes in the config", ha="center", va="center", transform=a1.transAxes)
    pa = cfg.run.peak_after
    if pa > 0 and t[0] < pa:
        for a in (a1, a2):
            a.axvspan(t[0], min(pa, t[-1]), color="0.9", lw=0)
        a1.text(0.002, 0.97, f"t < {pa:g} s: left out of the peaks", transform=a1.transAxes,
                fontsize=7, va="top", color="0.4")
    a1.set_ylabel("probe pressure (kPa)")
    if probes:
        a1.legend(loc="upper right", fontsize=8, ncol=min(len(probes), 4))
    if "max_speed" in s:
        a2.plot(t, s["max_speed"], color="k", lw=0.8)
    else:
        a2.text(0.5, 0.5, "no max_speed column", ha="center", va="center", transform=a2.transAxes)
    a2.set_ylabel("max speed (m/s)")
    a2.set_xlabel("time (s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _snapshot_panel(cfg: Config, t: float, file: str) -> dict:
    """One snapshot_panels entry from a .vtp: 2-D as written; 3-D the particles within l0 of
    mid-width, projected on the (x, vertical) plane."""
    pts, f = io.read_vtp(file)
    missing = [k for k in ("pressure", "kind") if k not in f]
    if missing:
        raise ValueError(f"{file}: no point field {', '.join(repr(k) for k in missing)} "
                         f"(fields: {', '.join(f)})")
    p, kind = np.asarray(f["pressure"], float), np.asarray(f["kind"]).astype(int)
    if cfg.dim == 3:
        keep = np.abs(pts[:, 1] - cfg.tank.width / 2) <= cfg.l0
        xz, p, kind = pts[keep][:, [0, 2]], p[keep], kind[keep]
    else:
        xz = pts[:, :2]
    m = cfg.motion
    title = phase_label(t, m.frequency) if m.kind != "none" and m.frequency > 0 else f"t = {t:.2f} s"
    return {"title": title, "points": xz, "pressure": p, "kind": kind, "outlines": outlines(cfg, t)}


def _pick(n: int, k: int) -> list[int]:
    """Up to k indices of 0..n-1, evenly spread, first and last included."""
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, min(n, k))}) if n else []


def plot_run(run_dir: str, out: str | None = None) -> list[str]:
    """Plots of a run folder (series.csv, config.toml, optionally summary.json and
    snapshots.pvd + snapshots/*.vtp), read from disk only.

    Writes ``plot_series.png`` (the probes' pressure histories, kPa, in one panel; the largest
    fluid speed, m/s, in a small panel below; titled with the motion) and, when the run has
    snapshots, ``plot_snapshots.png`` (up to 4 of them, evenly spread, first and last included:
    fluid coloured by pressure, walls grey, the tank and baffle outlines at each snapshot's
    time; 3-D runs show the slice within l0 of mid-width).  out: the folder to write them to
    (created if need be; default run_dir).  Returns the paths written.

    FileNotFoundError: run_dir is not a folder, or lacks series.csv or config.toml;
    ValueError: a file is unreadable (series without rows, a probe of the config without a
    column, a snapshot without pressure or kind), each naming the file.
    """
    cfg, s, summary = _load_run(run_dir)
    run_dir = os.fspath(run_dir)
    out = os.fspath(out) if out is not None else run_dir
    os.makedirs(out, exist_ok=True)
    name = os.path.basename(os.path.abspath(run_dir))
    title = f"{name}: {motion_title(cfg)}\n{_case_line(cfg)}"
    status = summary.get("status")
    if status:
        title += f"; status {status}"
        if status != "ok" and summary.get("message"):
            msg = str(summary["message"])
            title += ": " + (msg if len(msg) <= 90 else msg[:87] + "...")
    written = []
    path = os.path.join(out, "plot_series.png")
    try:
        _series_figure(cfg, s, summary, title, path)
    except ValueError as e:
        raise ValueError(f"{os.path.join(run_dir, 'series.csv')}: {e}") from None
    written.append(path)

    pvd = os.path.join(run_dir, io.SnapshotWriter.PVD_NAME)
    if os.path.isfile(pvd):
        entries = io.read_pvd(pvd)
        present = [(t, f) for t, f in entries if os.path.isfile(f)]
        if entries and not present:
            raise FileNotFoundError(f"{pvd} lists {len(entries)} snapshots but none is on disk "
                                    f"(first: {entries[0][1]})")
        if present:
            panels = [_snapshot_panel(cfg, t, f) for t, f in (present[i] for i in _pick(len(present), MAX_SNAPSHOTS))]
            grid = [panels] if len(panels) <= 2 else [panels[:2], panels[2:]]
            path = os.path.join(out, "plot_snapshots.png")
            where = "; 3-D: the particles within l0 of mid-width" if cfg.dim == 3 else ""
            snapshot_panels(grid, path, title=f"{name}: {motion_title(cfg)}{where}")
            written.append(path)
    return written


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def read_sweep_csv(path: str) -> dict:
    """sweep.csv -> {"key": the swept parameter, "probes": [names of the peak_<probe> columns],
    "values": (M,) parameter values, "status": [str], "peaks": {probe: (M,) Pa, NaN where
    empty}, "rows": [dict column -> text]}.  ValueError (naming the file) if it is not one."""
    with open(path, encoding="utf-8", newline="") as fh:
        rows = [r for r in csv.reader(fh) if r]
    if not rows or len(rows[0]) < 2 or "status" not in rows[0][1:3]:
        raise ValueError(f"{path}: not a sweep table (expected a header '<parameter>,status,"
                         f"peak_<probe>,...', got {','.join(rows[0][:3]) if rows else 'an empty file'})")
    header, body = rows[0], rows[1:]
    if not body:
        raise ValueError(f"{path}: no members (only the header)")
    key = header[0]
    probes = [c[len("peak_"):] for c in header if c.startswith("peak_")]
    recs = [dict(zip(header, r)) for r in body]
    values = np.array([_float(r.get(key)) for r in recs])
    if not np.isfinite(values).all():
        bad = [r.get(key) for r, v in zip(recs, values) if not np.isfinite(v)]
        raise ValueError(f"{path}: parameter column {key!r} has non-numbers {bad[:3]}")
    seeds = np.array([int(r["seed"]) for r in recs]) if header[1] == "seed" else None
    return {"key": key, "probes": probes, "values": values, "seeds": seeds, "status": [r.get("status", "") for r in recs],
            "peaks": {p: np.array([_float(r.get(f"peak_{p}")) for r in recs]) for p in probes}, "rows": recs}


def _member_series(sweep_dir: str, i: int) -> str | None:
    for rel in (os.path.join("members", f"{i:03d}", "series.csv"), os.path.join("series", f"{i:03d}.csv")):
        f = os.path.join(sweep_dir, rel)
        if os.path.isfile(f):
            return f
    return None


def _sweep_peaks(a1, sw: dict, ok, order) -> None:
    """The top panel of plot_sweep: each probe's peak (kPa) against the swept value (sw: as
    io.read_sweep_csv; ok (M,) bool; order (M,) the members by value)."""
    key, v, probes = sw["key"], sw["values"], sw["probes"]
    for p in probes:
        pk = sw["peaks"][p] / 1e3
        sel = order[ok[order] & np.isfinite(pk[order])]
        if sw.get("seeds") is None:
            line, = a1.plot(v[sel], pk[sel], "o-", ms=4, label=f"peak {p}")
        else:  # realisations: each member a dot, the line through the means over seeds
            u = np.unique(v[sel])
            line, = a1.plot(u, [pk[sel][v[sel] == x].mean() for x in u], "-", label=f"peak {p}, mean over seeds")
            a1.plot(v[sel], pk[sel], "o", ms=3, color=line.get_color(), alpha=0.6)
        bad = ~ok & np.isfinite(pk)
        if bad.any():
            a1.plot(v[bad], pk[bad], "x", color=line.get_color(), ms=9, mew=1.8,
                    label=f"{p}: failed member (peak before failing)")
    any_peak = np.zeros(len(v), bool)
    for p in probes:
        any_peak |= np.isfinite(sw["peaks"][p])
    for j, x in enumerate(v[~ok & ~any_peak]):  # failed before any peak was recorded
        a1.axvline(x, color="red", ls=":", lw=1, label="failed member (no peak)" if j == 0 else None)
    if not probes:
        a1.text(0.5, 0.5, "no peak_<probe> columns", ha="center", va="center", transform=a1.transAxes)
    a1.set_xlabel(key)
    a1.set_ylabel("peak pressure (kPa)")
    a1.grid(alpha=0.3)
    if a1.get_legend_handles_labels()[0]:
        a1.legend(fontsize=8)



def _sweep_histories(fig, a2, sweep_dir: str, sw: dict, ok, order) -> None:
    """The bottom panel of plot_sweep: probe P1's history (kPa) of every member that has rows."""
    key, v, probes = sw["key"], sw["values"], sw["probes"]
    hp = "P1" if "P1" in probes or not probes else probes[0]
    cmap = plt.get_cmap("viridis")
    lo, hi = float(v.min()), float(v.max())
    norm = matplotlib.colors.Normalize(lo, hi if hi > lo else lo + 1.0)
    drawn = 0
    for i in order:
        f = _member_series(sweep_dir, int(i))
        if f is None:
            continue
        if not ok[i] and not io.read_series(f).get("time"):
            continue  # a member that failed before its first output interval has no history to draw
        s = _read_series_checked(f)
        if hp not in s:
            raise ValueError(f"{f}: no column {hp!r} (columns: {', '.join(s)})")
        a2.plot(s["time"], s[hp] / 1e3, color=cmap(norm(v[i])), lw=0.7, ls="-" if ok[i] else "--")
        drawn += 1
    if drawn:
        sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, ax=a2, label=key)
    else:
        a2.text(0.5, 0.5, "no member series found (members/NNN/series.csv)", ha="center",
                va="center", transform=a2.transAxes)
    a2.set_xlabel("time (s)")
    a2.set_ylabel(f"{hp} pressure (kPa)")
    a2.set_title(f"{hp} history of each member ({drawn} of {len(v)}; failed dashed; failed before the first output "
                 "interval: none)", fontsize=9, loc="left")
    a2.grid(alpha=0.3)



def plot_sweep(sweep_dir: str) -> list[str]:
    """Plot of a sweep folder (sweep.csv, config.toml, members/NNN/ run folders), from disk only.

    Writes ``sweep_dir/plot_sweep.png``: top, the peak of each probe (kPa) against the swept
    parameter, failed members (status != ok) as x at the peak they had reached (a dotted
    vertical line where they have none); bottom, every member's pressure history of probe P1
    (the first probe where there is no P1), from members/NNN/series.csv (or series/NNN.csv),
    coloured by the parameter value with a colorbar, failed members dashed.  Returns the paths
    written.  FileNotFoundError: not a folder or no sweep.csv; ValueError: sweep.csv unreadable.
    """
    sweep_dir = _need_dir(sweep_dir, "a sweep folder with sweep.csv")
    table = os.path.join(sweep_dir, "sweep.csv")
    if not os.path.isfile(table):
        raise FileNotFoundError(f"{sweep_dir}: not a sweep folder: missing sweep.csv")
    sw = read_sweep_csv(table)
    cfg_path = os.path.join(sweep_dir, "config.toml")
    cfg = load_config(cfg_path) if os.path.isfile(cfg_path) else None
    key, v = sw["key"], sw["values"]
    ok = np.array([st == "ok" for st in sw["status"]])
    order = np.argsort(v, kind="stable")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 8))
    _sweep_peaks(a1, sw, ok, order)
    _sweep_histories(fig, a2, sweep_dir, sw, ok, order)
    nfail = int((~ok).sum())
    title = f"{os.path.basename(os.path.abspath(sweep_dir))}: sweep of {key}, {len(v)} members, {nfail} failed"
    if cfg is not None:
        title += f"\n{motion_title(cfg)}; {_case_line(cfg)}"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = os.path.join(sweep_dir, "plot_sweep.png")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return [path]


def plot_dir(path: str) -> list[str]:
    """:func:`plot_sweep` if the folder holds sweep.csv, else :func:`plot_run`; the paths written."""
    path = _need_dir(path, "a run or sweep folder")
    if os.path.isfile(os.path.join(path, "sweep.csv")):
        return plot_sweep(path)
    return plot_run(path)


def main(argv: list[str] | None = None) -> int:
    """``python -m mpsjax.plot DIR [DIR ...]``: plot run or sweep folders, print the files written."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m mpsjax.plot", description=main.__doc__)
    ap.add_argument("dirs", nargs="+", metavar="DIR", help="run or sweep folder")
    args = ap.parse_args(argv)
    rc = 0
    for d in args.dirs:
        try:
            for f in plot_dir(d):
                print(f)
        except (OSError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            rc = 1
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
