"""The one host driver: :func:`run_batch` runs a batch of members of one config's scene from the
relaxed start to ``run.end_time``, in vmapped, sharded chunks (``lax.scan`` of the step).  A run
is a batch of one (:func:`run`), a sweep a batch of many (:mod:`mpsjax.sweep`), forward-mode
gradients a batch with tangents (:mod:`mpsjax.gradients`), an optimiser step a batch of starts.

The driver (:class:`BatchRun`) is a short loop over named parts: :meth:`BatchRun.resume`,
:meth:`BatchRun.chunk` (one chunk of every live member, a :class:`ChunkOutcome`),
:func:`mpsjax.problem.regrow` (a neighbour overflow in any member re-allocates and redoes the
chunk), :meth:`BatchRun.record` (series rows and failures, :mod:`mpsjax.result`) and
:meth:`BatchRun.freeze` (a member that fails a check keeps its last good chunk boundary, is
reported with its message and its ``failure.vtp``; the others go on).  What to record is passed
as a value (:class:`mpsjax.records.SaveAt`); snapshots, checkpoints and progress are observers
(:mod:`mpsjax.observers`); the summaries are assembled by :func:`mpsjax.outputs.member_summary`.

:func:`rollout` is the same run as one pure function, ``rollout(problem, params) -> Rollout``
(per-step observables), for ``jax.grad`` of an objective of your own; it shares the phases
(:func:`phases`) with the driver.
"""
from __future__ import annotations

import math
import os
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import batch as batch_mod, checkpoint as ckpt, devices as dev, neighbors, observers, outputs, records
from . import result as result_mod, scene as scene_mod
from .compilation import CompileClock
from .config import Config, ConfigError
from .memory import check_memory
from .problem import Problem, build, init_state, make_chunk, params_of, regrow, settle_params
from .records import SaveAt
from .schedule import Schedule
from .step import Params, State, Static


def note(text: str) -> None:
    """A line on stderr, prefixed ``mpsjax:``."""
    sys.stderr.write(f"mpsjax: {text}\n")
    sys.stderr.flush()


def phases(cfg: Config, params: Params, sched: Schedule) -> list[tuple[str, Params, int]]:
    """The run's phases in order, (name, params, steps): the relaxed start ('settle', damped
    params, sched.settle steps; absent without one), then the run ('run', sched.n_total)."""
    out = [("settle", settle_params(cfg, params), sched.settle)] if sched.settle else []
    return out + [("run", params, sched.n_total)]


def at_time_zero(state: State) -> State:
    """The state after the relaxed start, its clock set to t = 0 and step 0 (any member axes)."""
    return state._replace(t=jnp.zeros_like(state.t), step=jnp.zeros_like(state.step))


class BatchResult(NamedTuple):
    """What :func:`run_batch` returns (M members, S = n_total steps, P probes, T tangents).

    summaries: one summary dict per member (as its summary.json); series: per member
    {column: (R,) array} (:func:`mpsjax.records.columns`); steps: {name: (M, S, ...)} per-step
    arrays of ``saveat.steps`` (0 beyond a member's good steps); tangents: {'probes': (T, M, S, P),
    'wall_force': (T, M, S, 2)} or None; state: the final State, batched (M, ...); static: the
    final Static (its neighbour spec as regrown); status: per member 'ok' / 'unstable'."""

    summaries: list
    series: list
    steps: dict
    tangents: dict | None
    state: State
    static: Static
    status: list


class ChunkOutcome(NamedTuple):
    """One chunk of every member: state (the members' states after it, on the devices), d_fl
    (their tangents, or None), obs (host Observables (Mp, L, ...)), tans (host tangents of
    (probes, wall_force), (T, Mp, L, ...), or None), seconds (running, compilation excluded),
    demand (host :class:`mpsjax.neighbors.Demand` (Mp, L) of the live members, 0 elsewhere)."""

    state: State
    d_fl: tuple | None
    obs: object
    tans: tuple | None
    seconds: float
    demand: neighbors.Demand


def run_batch(cfg: Config, params_b: Params, out: str | None = None, **kw) -> BatchResult:
    """Run M members (params_b: Params with a leading axis M) of ``cfg``'s scene from the relaxed
    start to run.end_time, every member in one vmapped chunk per ``lax.scan``, the member axis
    sharded over ``devices`` (default all; a batch of one runs unbatched on the first).

    out: the folder that holds the checkpoints (``out/checkpoints``), or None (nothing on disk);
    member_dirs: each member's output folder (default ``[out]`` for one member, else none);
    member_cfgs: each member's config for its config.toml (default cfg); saveat: what to record;
    tangents: optional Params (T, M, ...) of tangent directions (forward mode: their pushforward
    gives d(probes), d(wall_force) per step); tangent_restart: with tangents, every this many steps
    of the run (and at t = 0) the fluid particles' tangents restart at zero (the windowed
    estimator, :mod:`mpsjax.estimators`; 0: never); resume: continue from ``out``'s latest checkpoint
    (its config and labels must match: ConfigError otherwise), retrying members that had failed;
    labels: JSON-able per-member labels checked on resume (e.g. the swept values); problem: the
    built :class:`mpsjax.problem.Problem` to run (default: built here); progress: None =
    cfg.run.progress.  Raises ConfigError before compiling when the memory estimate does not
    fit.  Returns a :class:`BatchResult`."""
    with CompileClock() as clock:
        run = BatchRun(cfg, params_b, out, clock, **kw)
        for name, params, steps in phases(cfg, run.params_b, run.sched):
            if name == "settle" and run.meta is None:
                run.advance(params, steps, in_run=False)
                run.end_relaxed_start()
            elif name == "run":
                run.begin_run()
                run.advance(params, steps, in_run=True)
        return run.finish()


def _check_resume(out: str, cfg: Config, sched: Schedule, labels) -> tuple[dict | None, int | None]:
    """(meta, step) of ``out``'s latest checkpoint, checked against this run (ConfigError naming
    --resume when its config, schedule or labels differ), or (None, None) when there is none."""
    ck_step = ckpt.latest(out)
    if ck_step is None:
        note(f"--resume: no checkpoint in {ckpt.directory(out)}; starting from scratch")
        return None, None
    meta = ckpt.read_meta(out, ck_step)
    ckpt.check_config(out, cfg, meta)
    if (meta["n_total"], meta["m"], meta["chunk_len"]) != (sched.n_total, sched.interval, sched.chunk):
        raise ConfigError("--resume", out, f"checkpoint {ck_step} was written with {meta['n_total']} steps, "
                                           f"m = {meta['m']}, chunk {meta['chunk_len']}: not this config's")
    if meta["labels"] != labels:
        raise ConfigError("--resume", out, f"checkpoint {ck_step} holds members {meta['labels']}, "
                                           f"not {labels}: resume with the same values")
    changed = ckpt.changed_thresholds(out, cfg)
    if changed:  # a failure threshold stops a run, it does not change it
        note(f"--resume: {', '.join(changed)} as given now; the run up to the checkpoint is unchanged")
    return meta, ck_step


class BatchRun:
    """The host side of one :func:`run_batch` call: the members' device state and, per member,
    its record (:class:`mpsjax.records.Record`), status, message, steps done and folder."""

    def __init__(self, cfg: Config, params_b: Params, out: str | None, clock: CompileClock, *, member_dirs=None,
                 member_cfgs=None, saveat: SaveAt = SaveAt(), tangents=None, resume: bool = False,
                 progress: bool | None = None, devices=None, problem: Problem | None = None, labels=None,
                 desc: str = "", tangent_restart: int = 0):
        self.wall0, self.clock = time.perf_counter(), clock
        self.cfg, self.out, self.saveat, self.tangent_restart = cfg, out, saveat, tangent_restart
        self.sched = Schedule.of(cfg)
        self.M = M = int(jax.tree.leaves(params_b)[0].shape[0])
        self.labels = list(labels) if labels is not None else list(range(M))
        self.meta, self.ck_step = _check_resume(out, cfg, self.sched, self.labels) if resume and out is not None else (None, None)
        self.setup = {"scene_s": 0.0, "init_s": 0.0}
        spec = ckpt.spec_from_json(self.meta["spec"]) if self.meta else None
        if problem is None or (spec is not None and problem.static.spec != spec):
            t_ = time.perf_counter()
            problem = build(cfg, spec=spec)  # the host scene (numpy) and the neighbour sizing
            self.setup["scene_s"] = time.perf_counter() - t_
        self.st = problem.static
        self._place(params_b, problem.consts, tangents, devices)
        self._init_state()
        self._init_members(member_dirs, member_cfgs)
        self.observers = self._observers(progress, desc)

    # ------------------------------------------------------------------ set-up
    def _place(self, params_b, consts, tangents, devices) -> None:
        """Devices (a batch of one on one device; more members over up to M devices, padded to a
        multiple), the memory check, and the members' params, tangents and constants placed."""
        M = self.M
        devs = list(devices) if devices is not None else jax.devices()
        devs = devs[: max(1, min(len(devs), M))]
        self.mesh = dev.mesh(devs)
        self.n_dev = self.mesh.size
        self.n_tan = int(jax.tree.leaves(tangents)[0].shape[0]) if tangents is not None else 0
        n, d = consts.rest.shape
        self.est, self.avail = check_memory(self.cfg, self.st.spec, n, d, np.dtype(consts.rest.dtype).itemsize,
                                            states=math.ceil(M / self.n_dev) * (1 + self.n_tan))
        params_h, n_pad = dev.pad(jax.tree.map(np.asarray, params_b), self.n_dev)
        self.Mp = M + n_pad
        self.sh_b = dev.batch_sharding(self.mesh)
        self.params_b = dev.put(params_h, self.sh_b)
        self.tangents = None
        if tangents is not None:
            tan_h, _ = dev.pad(jax.tree.map(np.asarray, tangents), self.n_dev, axis=1)
            self.tangents = dev.put(tan_h, dev.NamedSharding(self.mesh, dev.P(None, dev.AXIS)))
        self.consts = dev.put(jax.tree.map(np.asarray, consts), dev.replicated(self.mesh))
        self.single = self.Mp == 1 and self.n_tan == 0
        self.strategy = batch_mod.member_strategy(devs[0].platform if devs else None)

    def _compiled(self) -> batch_mod.Compiled:
        return batch_mod.compiled(self.st, self.sched.chunk, self.n_tan, self.single, self.mesh, self.strategy)

    def _init_state(self) -> None:
        """The initial (or checkpointed) state and tangents, and the members' particle kinds."""
        t_, c_ = time.perf_counter(), self.clock.total
        fns = self._compiled()
        t0 = jnp.asarray(self.sched.t0, self.consts.rest.dtype)
        self.kinds = np.asarray(dev.get(fns.kinds(self.params_b, self.consts)))  # (Mp, N): the plates placed
        if self.meta is not None:
            like = jax.eval_shape(fns.init, self.params_b, self.consts, t0)
            self.state = dev.put(jax.tree.map(np.asarray, ckpt.restore(self.out, self.ck_step, like)), self.sh_b)
        else:
            self.state = fns.init(self.params_b, self.consts, t0)
        self.d_fl = None
        if self.n_tan:
            zeros = jax.tree.map(lambda x: jnp.zeros((self.n_tan,) + x.shape, x.dtype), batch_mod.float_part(self.state))
            self.d_fl = (fns.init_tangent(self.params_b, self.tangents, self.consts, t0),) + tuple(zeros[1:])
        jax.block_until_ready(self.state)
        self.setup["init_s"] = time.perf_counter() - t_ - (self.clock.total - c_)  # compilation excluded
        self.fluid_b = dev.put(self.kinds == scene_mod.FLUID, self.sh_b) if (self.n_tan and self.tangent_restart) else None

    def _init_members(self, member_dirs, member_cfgs) -> None:
        """Per-member records, statuses and folders, fresh or from the checkpoint."""
        M, Mp, cfg = self.M, self.Mp, self.cfg
        self.recs = [records.Record(cfg, self.sched.n_total, self.saveat.steps) for _ in range(M)]
        self.status, self.message = ["ok"] * Mp, [""] * Mp
        self.steps_done = np.zeros(Mp, np.int64)
        self.alive = np.arange(Mp) < M  # padding members are never recorded
        self.moved = np.zeros(Mp, bool)  # members whose last chunk advanced them
        self.failure_files, self.boundary = [None] * M, [None] * M
        self.stats = dict(realloc=0, run_s=0.0, ck_s=0.0, settle_s=0.0, wall_before=0.0, chunk_times=[])
        self.compile_before = self.meta["timings"]["compile_s"] if self.meta is not None else 0.0
        self.checkpoint_steps = []
        if member_dirs is None:
            member_dirs = [self.out] if (self.out is not None and M == 1) else [None] * M
        self.member_dirs = member_dirs
        member_cfgs = list(member_cfgs) if member_cfgs is not None else [cfg] * M
        self.snap_steps = self.sched.snapshot_steps(cfg) if self.saveat.snapshots else []
        if self.meta is not None:
            self.resume()
        self.folders = [None] * M
        if dev.is_writer():
            for i in range(M):
                if member_dirs[i] is not None:
                    self.folders[i] = self._folder(i, member_dirs[i], member_cfgs[i])
        if self.meta is not None:
            self._resume_records()

    def _folder(self, i: int, path: str, cfg: Config) -> outputs.MemberFolder:
        kw = dict(series=self.saveat.series, snapshots=bool(self.snap_steps))
        if self.meta is None:
            return outputs.MemberFolder(path, cfg, **kw)
        mm = self.meta["members"][i]
        return outputs.MemberFolder(path, cfg, resume_rows=mm["stats"]["rows"],
                                    resume_time=(mm["steps_done"] + 0.5) * self.sched.dt, **kw)

    def resume(self) -> None:
        """Members' steps, statuses and timings from the checkpoint; members that failed in the
        run are tried again from their last good state (a changed failure threshold may let them
        through); one that failed in the relaxed start is not."""
        meta, M = self.meta, self.M
        for i, mm in enumerate(meta["members"]):
            self.steps_done[i] = mm["steps_done"]
            self.status[i], self.message[i] = mm["status"], mm["message"]
            self.failure_files[i] = mm.get("failure")
        for k in ("run_s", "ck_s", "settle_s", "realloc"):
            self.stats[k] = meta["timings"][k]
        self.stats["wall_before"] = meta["timings"]["wall_s"]
        retry = [i for i in range(M) if self.status[i] != "ok" and self.steps_done[i] < self.sched.n_total
                 and not self.message[i].startswith("during the relaxed start")]
        if retry:
            note(f"--resume: retrying {len(retry)} member(s) that had stopped ({self.message[retry[0]]})")
        for i in retry:
            self.status[i], self.message[i] = "ok", ""

    def _resume_records(self) -> None:
        """Each member's record from the checkpoint and the series rows its folder kept."""
        for i, mm in enumerate(self.meta["members"]):
            rows = []
            if self.folders[i] is not None and self.saveat.series:
                ser = outputs.io.read_series(os.path.join(self.member_dirs[i], "series.csv"))
                cols = records.columns(self.cfg)
                rows = [list(r) for r in zip(*(ser[c] for c in cols))] if ser.get("time") else []
            self.recs[i].load_json(mm["stats"], rows)
        dt, M = self.sched.dt, self.M
        note(f"resuming from checkpoint step {self.ck_step} (members at t = "
             f"{', '.join(f'{s * dt:.4f}' for s in self.steps_done[:min(M, 4)])}{' ...' if M > 4 else ''} s)")

    def _observers(self, progress, desc) -> list:
        cfg, obs = self.cfg, []
        if self.snap_steps:
            obs.append(observers.Snapshots(self.snap_steps))
        if (self.saveat.checkpoints and self.out is not None and cfg.run.checkpoint_keep > 0 and jax.process_count() == 1
                and dev.is_writer()):
            obs.append(observers.Checkpoints(self.out, cfg, cfg.run.checkpoint_keep, self.ck_step, self.steps_done, {}))
        obs.append(observers.Progress(cfg.run.end_time, dev.is_writer() and (cfg.run.progress if progress is None
                                                                              else progress), desc))
        return obs

    # ------------------------------------------------------------------ the loop
    def slowest(self) -> int:
        """The steps done by the slowest live member (n_total when none is live)."""
        live = self.alive[:self.M]
        return int(self.steps_done[:self.M][live].min()) if live.any() else self.sched.n_total

    def compile_s(self) -> float:
        return self.compile_before + self.clock.total

    def wall_s(self) -> float:
        return self.stats["wall_before"] + time.perf_counter() - self.wall0

    def _targets(self, phase_end: int, in_run: bool) -> np.ndarray:
        """Where each member's next chunk ends: phase_end, or earlier for an observer (a snapshot)
        or a tangent-restart boundary."""
        target = np.full(self.Mp, phase_end, np.int64)
        if in_run:
            for o in self.observers:
                s = o.stops(self.steps_done)
                if s is not None:
                    target = np.minimum(target, s)
            if self.fluid_b is not None:  # chunks end on the restart boundaries
                r = self.tangent_restart
                target = np.minimum(target, (self.steps_done // r + 1) * r)
                live = self.steps_done[self.alive]
                if (live % r == 0).all() and live.min() > 0:
                    self.restart_tangents()
        return np.minimum(target, phase_end)

    def restart_tangents(self) -> None:
        """The fluid particles' tangents set to zero (a window of the windowed estimator starts
        from the primal state there); the walls' and plates' tangents, which the parameters
        set directly, are kept."""
        f = self.fluid_b
        z = lambda d: jnp.where(f.reshape((1,) + f.shape + (1,) * (d.ndim - 3)), jnp.zeros((), d.dtype), d)  # noqa: E731
        d = self.d_fl
        self.d_fl = (z(d[0]), z(d[1]), z(d[2]), d[3])

    def chunk(self, params: Params, target) -> ChunkOutcome:
        """One chunk of every member towards ``target`` (M,) steps (a member at its target steps
        nothing)."""
        stops = dev.put(np.where(self.alive, target, self.steps_done).astype(np.int32), self.sh_b)
        fns = self._compiled()
        t_, c_ = time.perf_counter(), self.clock.total
        if self.n_tan:
            new, obs, tans = fns.chunk(self.state, params, self.consts, stops, self.d_fl, self.tangents)
            d_fl = tans[0]
        else:
            (new, obs), tans, d_fl = fns.chunk(self.state, params, self.consts, stops), None, None
        obs = dev.get(obs)
        seconds = time.perf_counter() - t_ - (self.clock.total - c_)  # compiling (a first call, a regrowth) is not running
        live = self.alive[:, None]
        demand = neighbors.Demand(*(np.where(live, np.asarray(a), 0) for a in obs.demand))
        tans_h = dev.get(tans[1]) if self.n_tan else None
        return ChunkOutcome(new, d_fl, obs, tans_h, seconds, demand)

    def regrow(self, outcome: ChunkOutcome) -> bool:
        """True (after re-allocating the neighbour buffers for every member and rebuilding their
        lists) when a live member's demand overflowed in the chunk, which is then redone."""
        st = regrow(self.st, outcome.demand, outcome.obs.result)  # a member's steps after its failure do not count
        if st is None:
            return False
        self.st = st
        self.state = self._compiled().rebuild(self.state, self.params_b, self.consts)
        self.stats["realloc"] += 1
        note(f"neighbour list overflow: re-allocated (capacity {st.spec.capacity}, cell capacity {st.spec.cell_capacity})")
        return True

    def advance(self, params: Params, phase_end: int, in_run: bool) -> None:
        """Chunks until every live member reaches phase_end steps (of the relaxed start, or of the run)."""
        while (self.alive & (self.steps_done < phase_end)).any():
            target = self._targets(phase_end, in_run)
            outcome = self.chunk(params, target)
            if self.regrow(outcome):
                continue
            self.stats["run_s" if in_run else "settle_s"] += outcome.seconds
            n_valid = np.where(self.alive, np.minimum(self.sched.chunk, target - self.steps_done), 0)
            if in_run and n_valid.max() == self.sched.chunk:
                self.stats["chunk_times"].append(outcome.seconds / self.sched.chunk)
            failed_now = self.record(outcome, n_valid, in_run)
            self.freeze(outcome, n_valid, failed_now)
            if in_run:
                for o in self.observers:
                    o.after_chunk(self, failed_now)

    def record(self, outcome: ChunkOutcome, n_valid, in_run: bool) -> list[int]:
        """Record each live member's good steps of the chunk (run steps only) and find the members
        that failed in it.  Returns their indices."""
        live = [i for i in range(self.M) if self.alive[i] and n_valid[i] > 0]
        o_m = {i: jax.tree.map(lambda a: np.asarray(a)[i], outcome.obs) for i in live}
        k_m = {i: result_mod.first_failed(o_m[i].result, int(n_valid[i])) for i in live}
        # the chunk-start state of every member, once, when one failed (a collective: every process)
        host0 = dev.get((self.state.pos, self.state.vel, self.state.p)) if any(k is not None for k in k_m.values()) else None
        failed_now = []
        for i in live:
            k = k_m[i]
            n_ok = int(n_valid[i]) if k is None else k
            s0 = int(self.steps_done[i])
            if in_run:
                self._record_rows(i, o_m[i], s0, n_ok, int(n_valid[i]), k is not None, outcome.tans)
            if k is not None:
                self.fail(i, o_m[i], k, s0, host0, in_run)
                failed_now.append(i)
        return failed_now

    def _record_rows(self, i: int, o_i, s0: int, n_ok: int, n_valid: int, failed: bool, tans) -> None:
        if failed:
            self.boundary[i] = self.recs[i].copy()
        rows = self.recs[i].add(o_i, s0, n_ok, n_valid, failed)
        if self.folders[i] is not None:
            self.folders[i].rows(rows)
        if self.n_tan and n_ok:
            for j, name in enumerate(("probes", "wall_force")):
                self.tan_out[name][:, i, s0: s0 + n_ok] = np.asarray(tans[j])[:, i, :n_ok]

    def fail(self, i: int, o_i, k: int, s0: int, host0, in_run: bool) -> None:
        """Member i failed at step k of the chunk that began at its step s0: its message (what was
        measured, when) and its failure.vtp (the state at the chunk's start)."""
        o_k = result_mod.step_obs(o_i, k)
        kind = result_mod.Result(int(o_k["result"]))
        settle, dt = self.sched.settle, self.sched.dt
        step_no = s0 + k + 1
        t_fail = step_no * dt if in_run else (step_no - settle) * dt
        t_good = s0 * dt if in_run else (s0 - settle) * dt
        msg = result_mod.message(kind, step_no, t_fail, o_k, self.st)
        if not in_run:
            msg = "during the relaxed start (run.settle_time), " + msg
        bad = int(o_k["bad_index"])
        if self.folders[i] is not None:
            pos, vel, p = (np.asarray(a)[i] for a in host0)
            path = self.folders[i].failure(t_good, pos, vel, p, self.kinds[i], bad, scene_mod.INACTIVE)
            self.failure_files[i] = os.path.basename(path)
            msg += (f"; the last good state (step {s0}, t = {t_good:.4f} s, the start of the failing chunk) is in "
                    f"{path}" + (f", particle {bad} flagged" if bad >= 0 else ""))
        self.status[i], self.message[i] = "unstable", msg
        self.alive[i] = False

    def freeze(self, outcome: ChunkOutcome, n_valid, failed_now) -> None:
        """Take the chunk's state for the members that went on; failed members keep their state
        (and tangents) at the chunk's start."""
        keep = np.ones(self.Mp, bool)
        keep[failed_now] = False
        self.moved = keep & (n_valid > 0)
        self.steps_done[:] = np.where(keep, self.steps_done + n_valid, self.steps_done)
        if keep.all():
            self.state, self.d_fl = outcome.state, outcome.d_fl if self.n_tan else None
            return
        sel = dev.put(keep, self.sh_b)
        pick = lambda axis: (lambda a, b: jnp.where(sel.reshape((1,) * axis + (-1,) + (1,) * (a.ndim - 1 - axis)), a, b))  # noqa: E731
        self.state = jax.tree.map(pick(0), outcome.state, self.state)
        if self.n_tan:
            self.d_fl = jax.tree.map(pick(1), outcome.d_fl, self.d_fl)

    def end_relaxed_start(self) -> None:
        """t = 0 for every member after the relaxed start (its tangents of time too)."""
        self.state = at_time_zero(self.state)
        if self.n_tan:
            d = self.d_fl
            self.d_fl = (d[0], d[1], d[2], jnp.zeros_like(d[3]))
        self.steps_done[:] = 0

    def begin_run(self) -> None:
        """Before the run's first chunk: the first tangent window, the t = 0 snapshot, and the
        members still alive."""
        sched, M = self.sched, self.M
        self.tan_out = {"probes": np.zeros((self.n_tan, M, sched.n_total, len(self.cfg.probes))),
                        "wall_force": np.zeros((self.n_tan, M, sched.n_total, 2))} if self.n_tan else None
        if self.meta is None:
            if self.fluid_b is not None:
                self.restart_tangents()  # the first window starts at t = 0: the relaxed start is not differentiated
            for o in self.observers:
                if isinstance(o, observers.Snapshots):
                    o.at_start(self)
        self.alive[:] = (np.arange(self.Mp) < M) & np.array([s == "ok" for s in self.status])

    def finish(self) -> BatchResult:
        """Close the observers and assemble the result and each member's summary."""
        for o in self.observers:
            o.close(self)
        M, st = self.M, self.st
        timing = outputs.Timing(wall_s=self.wall_s(), compile_s=self.compile_s(), run_s=self.stats["run_s"],
                                settle_s=self.stats["settle_s"], ck_s=self.stats["ck_s"], setup=self.setup,
                                chunk_times=self.stats["chunk_times"], chunk=self.sched.chunk)
        has_ck = any(isinstance(o, observers.Checkpoints) for o in self.observers)
        prov = outputs.provenance() if dev.is_writer() else {}
        summaries, series = [], []
        for i in range(M):
            folder = self.folders[i]
            s = outputs.member_summary(
                self.cfg, self.recs[i], self.status[i], self.message[i], self.kinds[i], timing, self.sched,
                snapshots=[f for _, f in folder.snapshot_list()] if folder is not None else [],
                solver={"neighbor_reallocations": self.stats["realloc"], "neighbor_capacity": st.spec.capacity,
                        "precision": self.cfg.solver.precision, "cg_preconditioner": st.pressure.cg_preconditioner,
                        "memory_estimate_bytes": self.est, "memory_available_bytes": self.avail},
                failure_snapshot=self.failure_files[i],
                checkpoints={"dir": ckpt.SUBDIR, "steps": self.checkpoint_steps, "time_s": self.stats["ck_s"]} if has_ck else None,
                resumed_from_step=self.ck_step if self.meta is not None else None,
                batch={"members": M, "devices": self.n_dev, "member": i, "label": self.labels[i]}, provenance=prov)
            summaries.append(s)
            series.append(self.recs[i].series())
            if folder is not None:
                folder.close()
                folder.summary(s)
        steps = {name: np.stack([r.steps_array(name) for r in self.recs]) for name in self.saveat.steps} if self.saveat.steps else {}
        final = jax.tree.map(lambda a: np.asarray(a)[:M], dev.get(self.state))
        return BatchResult(summaries, series, steps, self.tan_out, final, st, self.status[:M])


def run(cfg: Config, out_dir: str | None = None, progress: bool | None = None, resume: bool = False,
        overwrite: bool = False, saveat: SaveAt = SaveAt()) -> dict:
    """Run a config to run.end_time: a batch of one of :func:`run_batch`.  With ``out_dir``,
    writes DIR/series.csv, DIR/summary.json, DIR/config.toml, snapshots and checkpoints
    (DIR/checkpoints); a folder that already holds a run is refused (ConfigError naming --out)
    unless ``overwrite`` (its old outputs are removed) or ``resume`` (continue from its latest
    checkpoint: DIR/config.toml must be ``cfg`` but for the failure thresholds; series.csv is cut
    back to the checkpoint's rows, snapshots after it are dropped).

    Returns the summary dict, with two more keys: ``series`` ({column: (R,) array}) and
    ``state`` (the final State, unbatched).  Stops early (status 'unstable') at the first failed
    step and keeps everything written up to the last complete output interval before it; the state
    at the start of the failing chunk goes to DIR/failure.vtp and to a checkpoint."""
    if out_dir is not None:
        outputs.claim(out_dir, overwrite=overwrite, resume=resume)  # an overwrite removes old checkpoints too
    params_b = jax.tree.map(lambda a: jnp.asarray(a)[None], params_of(cfg))
    res = run_batch(cfg, params_b, out_dir, saveat=saveat, resume=resume, progress=progress)
    out = dict(res.summaries[0])
    out["series"] = res.series[0]
    out["state"] = jax.tree.map(lambda a: a[0], res.state)
    return out


# ----------------------------------------------------------------------------- the pure rollout
class Rollout(NamedTuple):
    """Per-step observables of a whole run (S = n_total steps, steps 1..S at t = k dt):
    probes (S, P) Pa, wall_force (S, 2), front_x (S,) m, gauges (S, G) m, max_speed (S,) m/s,
    cg_iters (S,); result: () int32, the first failing step's :class:`mpsjax.result.Result`
    (relaxed start included; OK if none); first_failed: () int, the first failing run step
    (1-based) or -1; demand: () :class:`mpsjax.neighbors.Demand`, the largest over the run
    (:func:`mpsjax.neighbors.overflows` of it: the result is not to be trusted,
    :func:`mpsjax.problem.regrow` the static and call again)."""

    probes: jnp.ndarray
    wall_force: jnp.ndarray
    front_x: jnp.ndarray
    gauges: jnp.ndarray
    max_speed: jnp.ndarray
    cg_iters: jnp.ndarray
    result: jnp.ndarray
    first_failed: jnp.ndarray
    demand: neighbors.Demand


REMAT = ("none", "chunk", "step", "both")


def demand_until_failure(codes, demand: neighbors.Demand, code_before) -> neighbors.Demand:
    """The largest neighbour demand of a phase's steps (codes (S,) result codes, demand arrays
    (S, ...)) up to and including the run's first failed step: none of the phase's steps when
    code_before (the run's code before the phase) already failed.  problem.regrow's rule inside
    a jitted rollout: a blown-up state asks for hundreds of neighbours, and reverse mode would
    re-allocate and rerun the whole run for steps that are thrown away."""
    failed = codes != result_mod.Result.OK
    keep = (jnp.cumsum(failed) - failed == 0) & (code_before == result_mod.Result.OK)
    return neighbors.Demand(*(jnp.max(jnp.where(keep.reshape(keep.shape + (1,) * (a.ndim - 1)), a, 0)) for a in demand))


def rollout(problem: Problem, params: Params, *, remat: str = "both") -> Rollout:
    """The whole run of ``problem`` with ``params`` (the relaxed start included, :func:`phases`) as
    one pure function of params: jit it, vmap it, differentiate it (``jax.grad`` of any function
    of the result; the pressure solve is differentiated implicitly).  remat: 'none', 'chunk',
    'step' or 'both' (default): ``jax.checkpoint`` on chunks and/or steps, so that reverse mode
    keeps one state per chunk boundary plus one per step of the chunk being re-run."""
    if remat not in REMAT:
        raise ConfigError("--remat", remat, f"must be one of {REMAT}")
    cfg, st, consts = problem.cfg, problem.static, problem.consts
    sched = Schedule.of(cfg)
    chunk = make_chunk(st, sched.chunk, remat=remat in ("step", "both"), loop="scan")  # scan: reverse mode can differentiate it

    def phase(state, p, n_steps):
        def body(s, _):
            return chunk(s, p, consts, jnp.int32(n_steps))

        if remat in ("chunk", "both"):
            body = jax.checkpoint(body)
        state, o = lax.scan(body, state, None, length=sched.chunks(n_steps))
        flat = lambda a: a.reshape((a.shape[0] * a.shape[1],) + a.shape[2:])[:n_steps]  # noqa: E731 (chunks, L) -> (S,)
        return state, jax.tree.map(flat, o)

    state = init_state(st, consts, params, sched.t0)
    code = jnp.int32(result_mod.Result.OK)
    demand = None
    for name, p, n_steps in phases(cfg, params, sched):
        state, o = phase(state, p, n_steps)
        peak = demand_until_failure(o.result, o.demand, code)
        code = result_mod.update(code, result_mod.combine(o.result))
        demand = peak if demand is None else neighbors.Demand(*(jnp.maximum(a, b) for a, b in zip(demand, peak)))
        if name == "settle":
            state = at_time_zero(state)
    bad = o.result != result_mod.Result.OK
    return Rollout(o.probes, o.wall_force, o.front_x, o.gauges, o.max_speed, o.cg_iters, code,
                   jnp.where(jnp.any(bad), jnp.argmax(bad) + 1, -1), demand)
