"""What a run does on the host between chunks besides stepping, chosen by what the caller asks
to save (:class:`mpsjax.records.SaveAt`): particle snapshots, checkpoints (for resume) and the
progress bar.  The driver (:mod:`mpsjax.simulate`) calls each observer's hooks:

* ``stops(steps_done)``: the steps (M,) at which the next chunk must end for it (or None);
* ``after_chunk(run, failed_now)``: after a chunk's good steps are recorded (run steps only);
* ``close(run)``: once, at the end.

``run`` is the driver's :class:`mpsjax.simulate.BatchRun` (members' steps, statuses, folders)."""
from __future__ import annotations

import sys
import time

import jax
import numpy as np

from . import checkpoint as ckpt, devices as dev
from .config import to_toml


class Progress:
    """Simulated time, rate and ETA on stderr (tqdm: a bar on a terminal and in notebooks; off a
    terminal a line every 30 s at most, not one per chunk)."""

    def __init__(self, end_time: float, enabled: bool, desc: str = ""):
        self.enabled, self.end, self.t = enabled, float(end_time), 0.0
        if enabled:
            from tqdm.auto import tqdm

            tty = sys.stderr.isatty()
            self.bar = tqdm(total=round(self.end, 6), unit="s", desc=desc or "t", file=sys.stderr, dynamic_ncols=True,
                            mininterval=0.5 if tty else 30.0, maxinterval=30.0 if tty else 300.0,
                            bar_format="{desc} {n:.3f}/{total:.3f} s |{bar}| {elapsed}<{remaining}{postfix}")

    def update(self, t: float, postfix: str = "") -> None:
        """Move the bar to simulated time t, s (clipped to [0, end]; set, not added, so that rounding
        never carries the count past the total)."""
        if not self.enabled:
            return
        t = min(max(float(t), 0.0), self.end)
        if postfix:
            self.bar.set_postfix_str(postfix, refresh=False)
        self.bar.n = min(round(t, 6), self.bar.total)
        self.bar.update(0)
        self.t = t

    def stops(self, steps_done):
        return None

    def after_chunk(self, run, failed_now) -> None:
        ct = run.stats["chunk_times"]
        rate = f"{1 / ct[-1]:.1f} steps/s" if ct else ""
        M = run.M
        live = run.alive[:M]
        # where every member has stopped, the bar stays where the furthest one got, not at the end
        steps = run.slowest() if live.any() else int(run.steps_done[:M].max())
        self.update(steps * run.sched.dt, rate + (f", {int(live.sum())}/{M} running" if M > 1 else ""))

    def close(self, run=None) -> None:
        if self.enabled:
            self.bar.close()


class Snapshots:
    """Particle snapshots at ``steps`` (sorted run steps, :meth:`mpsjax.schedule.Schedule.snapshot_steps`):
    chunks end there, and each member that reached one writes it to its folder."""

    def __init__(self, steps):
        self.steps = list(steps)
        self.set = set(self.steps)

    def stops(self, steps_done):
        return np.array([next((k for k in self.steps if k > s), np.iinfo(np.int64).max) for s in steps_done])

    def at_start(self, run) -> None:
        """The snapshot at t = 0 (after the relaxed start), if asked for."""
        if 0 in self.set:
            self._write(run, [i for i in range(run.M) if run.status[i] == "ok"])

    def after_chunk(self, run, failed_now) -> None:
        due = [i for i in range(run.M) if run.moved[i] and run.steps_done[i] in self.set]
        if due:
            self._write(run, due)

    def _write(self, run, members) -> None:
        host = dev.get((run.state.pos, run.state.vel, run.state.p))  # on every process (a collective)
        for i in members:
            if run.folders[i] is not None:
                run.folders[i].snapshot(run.steps_done[i] * run.sched.dt, *(np.asarray(a)[i] for a in host), run.kinds[i])

    def close(self, run) -> None:
        pass


class Checkpoints:
    """Checkpoints of the batched state in ``out/checkpoints`` (:mod:`mpsjax.checkpoint`): every
    ``Schedule.checkpoint_every`` steps of the slowest member or run.checkpoint_wall seconds, when a
    member fails (its last good state), and at the end."""

    def __init__(self, out: str, cfg, keep: int, ck_step, steps_done, meta_before: dict):
        self.mgr = ckpt.Manager(out, keep)
        self.cfg, self.before = cfg, meta_before
        self.last = {"step": ck_step, "wall": time.perf_counter(), "done": steps_done.copy()}

    def stops(self, steps_done):
        return None

    def save(self, run) -> None:
        t_ = time.perf_counter()
        M = run.M
        k = int(run.steps_done[:M].max())
        mem = []
        for i in range(M):
            rec = run.boundary[i] if run.boundary[i] is not None else run.recs[i]
            mem.append({"steps_done": int(run.steps_done[i]), "status": run.status[i], "message": run.message[i],
                        "failure": run.failure_files[i], "stats": rec.to_json(),
                        "snapshots": run.folders[i].snapshot_list() if run.folders[i] is not None else []})
        s = run.stats
        self.mgr.save(k, jax.tree.map(np.asarray, dev.get(run.state)), {
            "format": ckpt.FORMAT, "step": k, "members": mem, "labels": run.labels, "spec": ckpt.spec_to_json(run.st.spec),
            "config": to_toml(self.cfg), "n_total": run.sched.n_total, "m": run.sched.interval, "chunk_len": run.sched.chunk,
            "timings": {"run_s": s["run_s"], "compile_s": run.compile_s(), "ck_s": s["ck_s"] + time.perf_counter() - t_,
                        "settle_s": s["settle_s"], "realloc": s["realloc"], "wall_s": run.wall_s()}})
        s["ck_s"] += time.perf_counter() - t_
        self.last.update(step=k, wall=time.perf_counter(), done=run.steps_done.copy())

    def _moved(self, run) -> bool:
        return self.last["step"] is None or bool((run.steps_done[:run.M] != self.last["done"][:run.M]).any())

    def after_chunk(self, run, failed_now) -> None:
        lo = run.slowest()
        every, wall = run.sched.checkpoint_every, self.cfg.run.checkpoint_wall
        if failed_now:
            if self._moved(run):
                self.save(run)
            for i in failed_now:
                run.message[i] += f"; checkpoint at step {self.last['step']} kept"
        elif lo < run.sched.n_total and (lo >= ((self.last["step"] or 0) // every + 1) * every or (
                wall > 0 and time.perf_counter() - self.last["wall"] >= wall)):
            self.save(run)

    def close(self, run) -> None:
        if self._moved(run):
            self.save(run)
        run.checkpoint_steps = self.mgr.steps()
        self.mgr.close()
