"""Streaming statistics of one member of a run: series rows, peaks, noise, solver health, and the
per-step arrays an objective needs.  The driver (:mod:`mpsjax.simulate`) feeds each chunk's
good steps to :meth:`Record.add`; nothing here depends on how many members run at once, so a
run's series and a sweep member's series have the same columns and the same numbers.

Series columns (:func:`columns`), each row the mean of the per-step values over one output
interval (``run.output_interval``, a box filter), ``time`` the interval's midpoint:
``time`` s, one column per probe Pa, ``front_x`` m, one column per gauge m,
``wall_force_left`` / ``wall_force_right`` (pressure force on the faces x = 0 and x = L,
outward positive; N per m of width in 2-D, N in 3-D), ``max_speed`` m/s (the interval's largest),
``cg_iters``, ``n_surface`` and ``volume`` (interval means; volume m^3, or m^2 per metre of width
in 2-D, :func:`mpsjax.probes.fluid_volume`; cg_iters summed over a step's substeps), ``dt`` s (the
interval's mean substep: solver.dt, or less where solver.dt_control = 'cfl' split steps).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .config import Config
from .schedule import Schedule


class SaveAt(NamedTuple):
    """What a run records, passed to the driver as a value (compare diffrax's ``SaveAt``).

    series: stream the output-interval rows to each member's series.csv (they are kept in memory
    either way); snapshots: write the particle snapshots that run.snapshot_* asks for;
    checkpoints: write checkpoints (for resume); steps: names of :class:`mpsjax.step.Observables`
    fields kept per step in memory, (S, ...) per member (e.g. ``("probes", "wall_force")`` for an
    objective)."""

    series: bool = True
    snapshots: bool = True
    checkpoints: bool = True
    steps: tuple = ()


def columns(cfg: Config) -> list[str]:
    """The series.csv header of a config (see the module docstring for units)."""
    return ["time", *[p.name for p in cfg.probes], "front_x", *[g.name for g in cfg.gauges],
            "wall_force_left", "wall_force_right", "max_speed", "cg_iters", "n_surface", "volume", "dt"]


class Record:
    """The running record of one member: rows (list of series rows), peaks, statistics, kept
    per-step arrays.  ``n_total``: steps of the run (the size of kept arrays)."""

    ARRAYS = ("raw_peak", "noise_sq", "series_peak", "wf_sum")

    def __init__(self, cfg: Config, n_total: int, keep_steps=()):
        self.cfg, self.n_total = cfg, n_total
        self.dt, self.m, self.peak_after = cfg.solver.dt, Schedule.of(cfg).interval, cfg.run.peak_after
        P = len(cfg.probes)
        self.stats = dict(cg_sum=0, cg_max=0, rebuilds=0, cfl=0.0, res=0.0, escaped=0, steps=0, speed=0.0, noise_n=0, rows=0,
                          vol_first=None, vol_last=None, vol_dev=0.0, sub_sum=0, sub_max=1, split=0,
                          raw_peak=np.full(P, -np.inf), noise_sq=np.zeros(P), series_peak=np.full(P, -np.inf),
                          wf_sum=np.zeros(2))
        self.rows: list[list[float]] = []
        self.keep = tuple(keep_steps)
        self.kept: dict[str, np.ndarray] = {}

    def add(self, obs, step0: int, n_ok: int, n_valid: int, failed: bool) -> list[list[float]]:
        """Record steps step0 + 1 .. step0 + n_ok of a chunk (host Observables of this member,
        (L, ...) each; the first n_ok steps are good).  A finished chunk (not failed) makes rows of
        its n_valid steps, a last partial interval included; a failed one only whole intervals of
        its good steps.  Returns the new rows."""
        s, m, dt = self.stats, self.m, self.dt
        n_rows = n_ok // m if failed else math.ceil(n_valid / m)
        sub = np.asarray(obs.substeps)
        rows = []
        for k in range(n_rows):
            sl = slice(k * m, min((k + 1) * m, n_ok))
            t_mid = (step0 + (sl.start + sl.stop) / 2) * dt
            pr = obs.probes[sl].mean(axis=0)
            if pr.size and t_mid >= self.peak_after:
                s["series_peak"] = np.maximum(s["series_peak"], pr)
                s["noise_sq"] = s["noise_sq"] + ((obs.probes[sl] - pr) ** 2).sum(axis=0)
                s["noise_n"] += sl.stop - sl.start
            rows.append([t_mid, *pr, obs.front_x[sl].mean(), *obs.gauges[sl].mean(axis=0),
                         *obs.wall_force[sl].mean(axis=0), obs.max_speed[sl].max(), obs.cg_iters[sl].mean(),
                         obs.n_surface[sl].mean(), obs.volume[sl].mean(),
                         dt * (sl.stop - sl.start) / max(int(sub[sl].sum()), 1)])
        if n_ok:
            good = slice(0, n_ok)
            s["cg_sum"] += int(obs.cg_iters[good].sum())
            s["cg_max"] = max(s["cg_max"], int(obs.cg_iters[good].max()))
            s["rebuilds"] += int(np.sum(obs.rebuilt[good])) if hasattr(obs, "rebuilt") else 0
            s["sub_sum"] += int(sub[good].sum())
            s["sub_max"] = max(s["sub_max"], int(sub[good].max()))
            s["split"] += int(np.sum(sub[good] > 1))
            s["cfl"] = max(s["cfl"], float(obs.cfl[good].max()))
            s["res"] = max(s["res"], float(obs.cg_residual[good].max()))
            s["escaped"] = max(s["escaped"], int(obs.escaped[good].max()))
            s["speed"] = float(obs.max_speed[n_ok - 1])
            s["wf_sum"] = s["wf_sum"] + obs.wall_force[good].sum(axis=0)
            vol = np.asarray(obs.volume[good], np.float64)
            if s["vol_first"] is None:
                s["vol_first"] = float(vol[0])
            s["vol_last"] = float(vol[-1])
            if s["vol_first"] > 0:
                s["vol_dev"] = max(s["vol_dev"], float(np.abs(vol / s["vol_first"] - 1.0).max()))
            late = (step0 + 1 + np.arange(n_ok)) * dt >= self.peak_after
            if obs.probes.shape[1] and late.any():
                s["raw_peak"] = np.maximum(s["raw_peak"], obs.probes[good][late].max(axis=0))
            for name in self.keep:
                a = np.asarray(getattr(obs, name))
                if name not in self.kept:
                    self.kept[name] = np.zeros((self.n_total,) + a.shape[1:], a.dtype)
                self.kept[name][step0: step0 + n_ok] = a[:n_ok]
        s["steps"] += n_ok
        s["rows"] += len(rows)
        self.rows.extend(rows)
        return rows

    def steps_array(self, name: str, like_shape=()) -> np.ndarray:
        """The kept per-step array of observable ``name``, (n_total, ...), zeros beyond the good steps."""
        if name not in self.kept:
            return np.zeros((self.n_total,) + tuple(like_shape))
        return self.kept[name]

    # ------------------------------------------------------------------ summaries
    def summary(self) -> dict:
        """Peaks, noise and solver statistics in summary.json's fields (None where nothing was
        recorded: a peak window with no output interval in it)."""
        s, names = self.stats, [p.name for p in self.cfg.probes]
        steps = s["steps"]
        fin = lambda a: [float(x) if np.isfinite(x) else None for x in a]
        return {
            "peaks": dict(zip(names, fin(s["series_peak"]))),
            "peaks_raw": dict(zip(names, fin(s["raw_peak"]))),
            "peak_filter": f"mean over each output interval of {self.m} steps ({self.m * self.dt:g} s); raw = per-step maximum",
            "peak_after_s": self.peak_after,
            "probe_noise_rms": {n: float(np.sqrt(v / max(s["noise_n"], 1))) for n, v in zip(names, s["noise_sq"])},
            "probe_noise_note": "rms of the per-step probe values about their output-interval mean (step-to-step noise), Pa",
            "wall_force_mean": {"left": float(s["wf_sum"][0] / steps) if steps else None,
                                "right": float(s["wf_sum"][1] / steps) if steps else None},
            "escaped_particles": s["escaped"],
            "steps": steps,
            "simulated_time": steps * self.dt,
            "series_rows": s["rows"],
            "cg_iterations": {"mean": s["cg_sum"] / steps if steps else 0.0, "max": s["cg_max"]},
            "neighbor_rebuilds": {"count": s["rebuilds"], "per_step": s["rebuilds"] / steps if steps else 0.0},
            "worst_cfl": s["cfl"],
            "worst_residual": s["res"],
            "final_max_speed": s["speed"],
            "volume": self._volume(),
            "time_step": self._time_step(),
        }

    def _time_step(self) -> dict:
        """summary.json's time_step: the control, the step of the records (solver.dt), the mean and
        smallest substep, the substeps in all and the fraction of steps that were split."""
        s, c = self.stats, self.cfg.solver
        steps, subs = s["steps"], s["sub_sum"]
        return {"control": c.dt_control, "step": self.dt, "mean_substep": self.dt * steps / subs if subs else None,
                "min_substep": self.dt / s["sub_max"], "substeps": subs,
                "split_fraction": s["split"] / steps if steps else 0.0,
                "cfl_target": c.cfl_target if c.dt_control == "cfl" else None,
                "max_substeps": c.max_substeps if c.dt_control == "cfl" else 1}

    def _volume(self) -> dict:
        """summary.json's volume: first and last step's, drift (last / first - 1), largest |drift|."""
        s = self.stats
        v0, v1 = s["vol_first"], s["vol_last"]
        drift = v1 / v0 - 1.0 if v0 else None
        return {"first_step": v0, "last_step": v1, "drift": drift, "max_abs_drift": s["vol_dev"] if v0 else None,
                "unit": "m^2 per m of width" if self.cfg.dim == 2 else "m^3",
                "note": "l0^D sum over fluid particles of n0/n* (1 on the free surface), at each step's predicted "
                        "positions; drift relative to the first step after the relaxed start"}

    def series(self) -> dict:
        """The rows so far as {column: (R,) float64 array}."""
        cols = columns(self.cfg)
        a = np.asarray(self.rows, float).reshape(-1, len(cols))
        return {c: a[:, j] for j, c in enumerate(cols)}

    # ------------------------------------------------------------------ checkpoints
    def to_json(self) -> dict:
        """The statistics as JSON-able values (arrays as lists; +-inf survive as JSON Infinity)."""
        return {k: ([float(x) for x in v] if k in self.ARRAYS else v) for k, v in self.stats.items()}

    def load_json(self, d: dict, rows: list[list[float]]) -> None:
        """Restore statistics saved by :meth:`to_json` and the rows written up to then."""
        self.stats = {k: (np.asarray(v, np.float64) if k in self.ARRAYS else v) for k, v in d.items()}
        self.rows = [list(map(float, r)) for r in rows]

    def copy(self) -> "Record":
        new = Record(self.cfg, self.n_total, self.keep)
        new.stats = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.stats.items()}
        new.rows = list(self.rows)
        new.kept = self.kept  # shared: checkpoints never hold the kept arrays
        return new
