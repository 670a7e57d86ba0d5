"""One member's output folder: ``config.toml``, ``series.csv`` (streamed, fsync'ed rows),
``snapshots.pvd`` + ``snapshots/*.vtp``, ``failure.vtp`` and ``summary.json`` (with provenance).
A run writes one such folder; a sweep one per member under ``OUT/members/NNN/``.  Column units
are in :mod:`mpsjax.records` and docs/outputs.md.

A folder that already holds outputs is refused unless the caller overwrites (the old outputs are
removed first, so no stale snapshot sits beside a new config) or resumes (the series is cut back
to the checkpoint's rows, snapshots after it are dropped from the index).
"""
from __future__ import annotations

import datetime
import os
import platform
import shutil
import sys
from typing import NamedTuple

import numpy as np

from . import io
from .config import Config, ConfigError, to_toml
from .records import columns

# what mpsjax writes into a run or sweep folder (removed by an overwrite; nothing else is touched)
OWNED = ("series.csv", "summary.json", "config.toml", "failure.vtp", io.SnapshotWriter.PVD_NAME,
         io.SnapshotWriter.SUBDIR, "checkpoints", "members", "sweep.csv", "plot_series.png", "plot_snapshots.png",
         "plot_sweep.png", "sweep.png", "series", "history.csv", "history.png")


def claim(path: str, *, overwrite: bool = False, resume: bool = False) -> None:
    """Make ``path`` ready for new outputs (it is created later, by what writes there): ConfigError
    naming --out when it is not empty and neither ``overwrite`` nor ``resume`` is given; with
    ``overwrite``, remove what mpsjax wrote there (only the files of :data:`OWNED`: a user's own
    files stay)."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError("--out", path, "is a file, not a folder")
    entries = sorted(os.listdir(path)) if os.path.isdir(path) else []
    present = [n for n in OWNED if n in entries]
    if entries and not (overwrite or resume):
        what = f"already holds a run ({', '.join(present[:4])}{', ...' if len(present) > 4 else ''})" if present else \
            f"is not empty ({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''})"
        raise ConfigError("--out", path, f"{what}: give --overwrite to replace what mpsjax wrote there, or --resume to "
                                         "continue its run")
    if overwrite and not resume:
        for n in present:
            p = os.path.join(path, n)
            shutil.rmtree(p) if os.path.isdir(p) else os.remove(p)


def provenance() -> dict:
    """Versions, device, command line and date of this process (summary.json's ``provenance``)."""
    from . import __version__

    out = {"mpsjax": __version__, "python": platform.python_version(), "platform": platform.platform(),
           "command": " ".join(sys.argv), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    try:
        import jax
        import jaxlib

        devs = jax.devices()
        out.update({"jax": jax.__version__, "jaxlib": jaxlib.__version__, "backend": jax.default_backend(),
                    "device": devs[0].device_kind, "devices": len(devs), "processes": jax.process_count()})
    except Exception as e:  # provenance never stops a run
        out["jax"] = f"unknown ({e})"
    return out


class Timing(NamedTuple):
    """A batch's clocks, s: wall_s (the whole call, resumed parts included), compile_s, run_s
    (running the run's chunks), settle_s (the relaxed start's), ck_s (checkpoints), setup
    ({'scene_s', 'init_s'}), chunk_times (wall s per step of each full chunk), chunk (steps)."""

    wall_s: float
    compile_s: float
    run_s: float
    settle_s: float
    ck_s: float
    setup: dict
    chunk_times: list
    chunk: int


def member_summary(cfg: Config, rec, status: str, message: str, kinds, timing: Timing, sched, *, snapshots, solver: dict,
                   failure_snapshot, checkpoints, resumed_from_step, batch: dict, provenance: dict) -> dict:
    """One member's summary.json (docs/outputs.md): status and message, the record's statistics
    (:meth:`mpsjax.records.Record.summary`), particle counts from kinds (N,), timings, the solver's
    numbers (``solver``: neighbour reallocations and capacity, precision, preconditioner, memory),
    files, and the member's place in the batch."""
    from . import scene as scene_mod

    s = {"status": status, "message": message or "finished"}
    s.update(rec.summary())
    counts = {name: int((kinds == k).sum()) for name, k in
              (("fluid", scene_mod.FLUID), ("wall", scene_mod.WALL), ("dummy", scene_mod.DUMMY), ("inactive", scene_mod.INACTIVE))}
    n_active = counts["fluid"] + counts["wall"] + counts["dummy"]
    ct, M = timing.chunk_times, batch["members"]
    s.update({
        "particles": counts, "snapshots": snapshots, "wall_time_s": timing.wall_s, "compile_time_s": timing.compile_s,
        "settle": {"time_s": cfg.run.settle_time, "steps": sched.settle, "wall_time_s": timing.settle_s},
        "setup_time_s": {**timing.setup, "note": "scene_s: the host scene and neighbour sizing; init_s: the initial "
                                                 "state (plates placed, first neighbour list), jitted; compilation excluded"},
        "run_time_s": timing.run_s,
        "particle_steps_per_s": n_active * s["steps"] / timing.run_s if timing.run_s > 0 else 0.0,
        "step_time_s": {"median": float(np.median(ct)) if ct else None,
                        "q25": float(np.percentile(ct, 25)) if ct else None,
                        "q75": float(np.percentile(ct, 75)) if ct else None, "chunks": len(ct),
                        "note": f"wall seconds per step of each full {timing.chunk}-step chunk run in this session"
                                + (f", for all {M} members at once" if M > 1 else "")},
        **solver, "failure_snapshot": failure_snapshot, "checkpoints": checkpoints,
        "resumed_from_step": resumed_from_step, "batch": batch, "provenance": provenance,
    })
    empty = [k for k, v in s["peaks"].items() if v is None]
    if empty and status == "ok":
        s["warnings"] = [f"no output interval at t >= run.peak_after = {cfg.run.peak_after:g} s: peaks of "
                         f"{', '.join(empty)} are null"]
    return s


class MemberFolder:
    """The outputs of one member in ``path``.

    cfg: the member's config (written as config.toml); series: stream rows to series.csv;
    snapshots: keep a snapshot index; resume_rows: None for a fresh folder, else the number of
    series rows the checkpoint holds (the file is cut back to them); resume_step / dt: the
    checkpoint's step (snapshots at or after it are dropped from the index)."""

    def __init__(self, path: str, cfg: Config, *, series: bool = True, snapshots: bool = False,
                 resume_rows: int | None = None, resume_time: float = 0.0):
        from . import checkpoint as ckpt

        self.path, self.cfg = path, cfg
        os.makedirs(path, exist_ok=True)
        self.failure_path = os.path.join(path, "failure.vtp")
        io.write_text_atomic(os.path.join(path, "config.toml"), to_toml(cfg))
        cols = columns(cfg)
        sp = os.path.join(path, "series.csv")
        if resume_rows is None:
            self.writer = io.SeriesWriter(sp, cols) if series else None
            self.snaps = io.SnapshotWriter(path, cfg.dim) if snapshots else None
            if os.path.exists(self.failure_path):
                os.remove(self.failure_path)
        else:
            self.writer = ckpt.resume_series(sp, cols, resume_rows) if series else None
            self.snaps = io.SnapshotWriter.resume(path, cfg.dim, before=resume_time) if snapshots else None

    def rows(self, rows) -> None:
        if self.writer is not None and rows:
            self.writer.rows(rows)

    def snapshot(self, t: float, pos, vel, p, kind) -> None:
        """A particle snapshot at time t s (positions (N, D) m, velocities m/s, pressure Pa, kinds)."""
        if self.snaps is not None:
            self.snaps.write(t, pos, vel, p, kind)

    def snapshot_list(self) -> list:
        """[[time, path relative to the folder]] of the indexed snapshots."""
        return [[t, os.path.relpath(f, self.path)] for t, f in self.snaps.files] if self.snaps is not None else []

    def failure(self, t: float, pos, vel, p, kind, bad_index: int, inactive: int) -> str:
        """failure.vtp: the last good state (active particles) with velocity, pressure, kind,
        ``flagged`` (int8, 1 at the failing step's first offending particle) and ``index`` (the
        particle's index in the simulation's arrays).  Returns its path."""
        pos, vel, p, kind = (np.asarray(a) for a in (pos, vel, p, kind))
        flagged = np.zeros(kind.shape[0], np.int8)
        if 0 <= bad_index < kind.shape[0]:
            flagged[bad_index] = 1
        keep = kind != inactive
        io.write_vtp(self.failure_path, pos[keep], {"velocity": vel[keep], "pressure": p[keep],
                                                    "kind": kind[keep].astype(np.int8), "flagged": flagged[keep],
                                                    "index": np.nonzero(keep)[0].astype(np.int32)}, time=t)
        return self.failure_path

    def summary(self, summary: dict) -> None:
        """summary.json, written atomically."""
        io.write_json_atomic(os.path.join(self.path, "summary.json"), summary)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
