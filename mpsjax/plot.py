"""Figures from run outputs: probe time histories (a panel per case) and particle snapshots
coloured by pressure with the tank (and baffle) outline at the snapshot's time.

Matplotlib with the non-interactive Agg backend: figures are written to files, nothing is shown.
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .config import Config, motion_center  # noqa: E402


def _pose_np(points: np.ndarray, t: float, cfg: Config) -> np.ndarray:
    """Host (NumPy) tank pose of tank-frame points (M, 2) [x, vertical] at time t (s)."""
    m = cfg.motion
    if m.kind == "none":
        return points
    import jax.numpy as jnp

    from . import motion, simulate

    mp = simulate.motion_params(cfg)
    c = motion_center(cfg)
    mp2 = mp._replace(center=jnp.asarray([c[0], c[-1]]))
    return np.asarray(motion.pose(jnp.asarray(points, jnp.float64), jnp.asarray(t, jnp.float64), mp2))


def outlines(cfg: Config, t: float) -> list[np.ndarray]:
    """Closed polylines (M, 2), m, inertial [x, vertical], of the tank's inner faces and of every
    baffle plate at time t (s)."""
    L, H = cfg.tank.length, cfg.tank.height
    polys = [np.array([[0, 0], [L, 0], [L, H], [0, H], [0, 0]], float)]
    for b in cfg.baffles:
        z0, z1 = b.height - b.thickness / 2, b.height + b.thickness / 2
        x0, x1 = b.x_start, b.x_start + b.length
        polys.append(np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1], [x0, z0]], float))
    return [_pose_np(p, t, cfg) for p in polys]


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


def snapshot_panels(panels: list[list[dict]], path: str, vmax: float | None = None) -> None:
    """A grid of particle snapshots: panels[row][col] = {"title", "points" (N, 2) [x, vertical] m,
    "pressure" (N,) Pa, "kind" (N,), "outlines" [(M, 2)]}. Fluid is coloured by pressure (kPa),
    wall particles grey; dummies are not drawn.  One colour scale for all panels."""
    rows, cols = len(panels), max(len(r) for r in panels)
    if vmax is None:
        vals = [np.percentile(d["pressure"][d["kind"] == 0], 99.0) for r in panels for d in r if (d["kind"] == 0).any()]
        vmax = max(vals) if vals else 1.0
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
    fig.savefig(path, dpi=140)
    plt.close(fig)


def phase_label(t: float, omega: float) -> str:
    """'t = 8.64 s (omega t = 270 deg)' for a snapshot title."""
    ph = math.degrees(omega * t) % 360.0
    return f"t = {t:.2f} s (ωt = {ph:.0f}°)"


def sweep_peaks(res: dict, probes: list[str], path: str) -> None:
    """Peak pressure (kPa) of each probe against the swept parameter; unstable members as red x
    at the peak they had reached.  res: the dict of :func:`mpsjax.sweep.sweep`."""
    v = np.asarray(res["values"])
    ok = np.array([m["status"] == "ok" for m in res["members"]])
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for p in probes:
        pk = np.array([m["peaks"][p] for m in res["members"]]) / 1e3
        line, = ax.plot(v[ok], pk[ok], "o-", ms=4, label=f"peak {p}")
        if (~ok).any():
            ax.plot(v[~ok], pk[~ok], "x", color="red", ms=7, label=f"{p}: unstable (peak so far)")
    ax.set_xlabel(res["key"])
    ax.set_ylabel("peak pressure (kPa)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def optimizer_history(res: dict, path: str) -> None:
    """Two panels against iteration, one line per start: the parameter and the objective.
    res: the dict of :func:`mpsjax.optimize.optimize`."""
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
