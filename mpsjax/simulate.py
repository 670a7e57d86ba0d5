"""The one host driver: :func:`run_batch` runs a batch of members of one config's scene from the
relaxed start to ``run.end_time``, in vmapped, sharded chunks (``lax.scan`` of the step).  A run
is a batch of one (:func:`run`), a sweep a batch of many (:mod:`mpsjax.sweep`), forward-mode
gradients a batch with tangents (:mod:`mpsjax.gradients`), an optimiser step a batch of starts.

The driver owns, for every caller:

* the relaxed start (``run.settle_time``: damped steps before t = 0) and neighbour regrowth (an
  overflow in any member re-allocates and redoes the chunk: :func:`mpsjax.problem.grow`);
* failures: a member that fails a check is frozen at its last good chunk boundary, reported with
  its message (:mod:`mpsjax.health`) and its ``failure.vtp``; the others go on;
* what to record, passed as a value (:class:`mpsjax.records.SaveAt`): a streaming series per
  member, snapshots, checkpoints, per-step arrays for an objective;
* checkpoints of the batched state with resume (:mod:`mpsjax.checkpoint`);
* progress (by the slowest member), the memory check, and sharding of the member axis over the
  devices (:mod:`mpsjax.devices`).

:func:`rollout` is the same run as one pure function, ``rollout(problem, params) -> Rollout``
(per-step observables), for ``jax.grad`` of an objective of your own.

The names of :mod:`mpsjax.problem` (``split``, ``params_of``, ``with_param``, ...) are re-exported
here for scripts written against earlier versions.
"""
from __future__ import annotations

import functools
import math
import os
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import PartitionSpec as P

from . import checkpoint as ckpt, devices as dev, health, neighbors, outputs, records, scene as scene_mod
from .config import Config, ConfigError, to_toml
from .problem import (  # noqa: F401  (re-exported)
    TRACED, Prepared, Problem, available_memory, build, check_memory, check_precision, compiled_chunk,
    enable_compilation_cache, get_param, grid_bounds, grow, init_state, make_chunk, memory_estimate, motion_params,
    params_of, prepare, settle_params, speed_bound, split, start_time, static_of, step_counts, traced_key, with_param)
from .records import SaveAt
from .step import Observables, Params, State, Static, failed, resolve


def note(text: str) -> None:
    """A line on stderr, prefixed ``mpsjax:``."""
    sys.stderr.write(f"mpsjax: {text}\n")
    sys.stderr.flush()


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
        if not self.enabled:
            return
        t = min(float(t), self.end)
        if postfix:
            self.bar.set_postfix_str(postfix, refresh=False)
        self.bar.update(round(t - self.t, 6))
        self.t = t

    def close(self) -> None:
        if self.enabled:
            self.bar.close()


def snapshot_steps(cfg: Config, n_total: int, m: int) -> list[int]:
    """Sorted step numbers (multiples of the output interval's m steps, in [0, n_total]) at which
    particle snapshots are written: run.snapshot_times, rounded to the nearest output-interval
    boundary, and every run.snapshot_interval."""
    dt = cfg.solver.dt
    ks = {int(round(t / (m * dt))) * m for t in cfg.run.snapshot_times}
    if cfg.run.snapshot_interval > 0:
        every = max(m, int(round(cfg.run.snapshot_interval / (m * dt))) * m)
        ks |= set(range(0, n_total + 1, every))
    return sorted(k for k in ks if 0 <= k <= n_total)


# ----------------------------------------------------------------------------- compiled functions
MEMBERS = "members"  # the name of the member axis of a batch
B, BT = P(dev.AXIS), P(None, dev.AXIS)  # members split over the mesh (tangents: their axis 1)


def _float_part(s: State):
    return (s.pos, s.vel, s.p, s.t)


def member_strategy(backend: str | None = None) -> str:
    """How a device steps the members it holds: 'vmap' (one batched computation: a GPU runs the
    members in parallel) or 'map' (``lax.map``: one member after another, each the unbatched
    step).  On a CPU, vmap gains nothing from parallel hardware and costs much (CG's batched
    loop runs to the slowest member, batched gathers): 2 members vmapped took 2.6 times one
    member (study Case 2, l0 = 0.01; experiments/bench_sweep.py), so CPUs map.  Parallelism on a
    CPU comes from splitting members over host devices (``--cpu-devices``)."""
    return "map" if (backend or jax.default_backend()) == "cpu" else "vmap"


@functools.lru_cache(maxsize=16)
def _batched(st: Static, length: int, n_tan: int, single: bool, mesh=None, strategy: str = "vmap"):
    """jit'ed functions over a member axis M: init, chunk, neighbour rebuild, initial tangent,
    kinds.  single (M = 1, no tangents): the chunk is the unbatched one, the member axis only
    squeezed and restored, so a run is bitwise today's unbatched run at its speed.  n_tan > 0:
    the chunk also pushes n_tan tangent directions of (state floats, params) through (jvp).
    mesh: with several devices the chunk runs under ``jax.shard_map``: each device steps its own
    members as its own computation, with no cross-device step (CG's loop and the neighbour
    rebuild test are per device), so that devices on one host run at once.  strategy: how each
    device steps its members (:func:`member_strategy`)."""
    chunk = make_chunk(st, length)
    # members rebuild their neighbour lists together (a batched lax.cond would run both branches)
    chunk_m = make_chunk(st, length, axis_name=MEMBERS)

    def init(params, consts, t0):
        return init_state(st, consts, params, t0)

    def rebuild(state, params, consts):
        kind = resolve(consts, params, st).kind
        return state._replace(nbr=neighbors.build(st.spec, state.pos, kind != scene_mod.INACTIVE))

    one_chunk = chunk_m if strategy == "vmap" else chunk

    def chunk_tan(state, params, consts, stop, d_fl, d_par):
        def fun(fl, par):
            s_in = state._replace(pos=fl[0], vel=fl[1], p=fl[2], t=fl[3])
            s_out, obs = one_chunk(s_in, par, consts, stop)
            return (_float_part(s_out), (obs.probes, obs.wall_force)), (s_out, obs)

        def one(dfl, dpar):
            _, tan, aux = jax.jvp(fun, (_float_part(state), params), (dfl, dpar), has_aux=True)
            return tan, aux

        # the primal (aux) does not depend on the direction: the first direction's is kept
        tans, aux = jax.vmap(one)(d_fl, d_par)
        s_out, obs = jax.tree.map(lambda a: a[0], aux)
        return s_out, obs, tans

    def init_tangent(params, d_par, consts, t0):
        # the initial positions depend on params (plates placed, pose at t = 0): their tangent
        return jax.vmap(lambda dp: jax.jvp(lambda q: init(q, consts, t0).pos, (params,), (dp,))[1])(d_par)

    if single:
        sq = lambda tree: jax.tree.map(lambda a: a[0], tree)
        ex = lambda tree: jax.tree.map(lambda a: a[None], tree)
        v_chunk = jax.jit(lambda s, p, c, n: ex(chunk(sq(s), sq(p), c, n[0])))
    else:
        if n_tan == 0:
            specs = (B, B, P(), B), B
            if strategy == "vmap":
                f = jax.vmap(chunk_m, in_axes=(0, 0, None, 0), axis_name=MEMBERS)
            else:
                def f(state, params, consts, stop):
                    return lax.map(lambda a: chunk(a[0], a[1], consts, a[2]), (state, params, stop))
        else:
            specs = (B, B, P(), B, BT, BT), (B, B, BT)
            if strategy == "vmap":
                f = jax.vmap(chunk_tan, in_axes=(0, 0, None, 0, 1, 1), out_axes=(0, 0, 1), axis_name=MEMBERS)
            else:
                def f(state, params, consts, stop, d_fl, d_par):
                    front = lambda t: jax.tree.map(lambda a: jnp.moveaxis(a, 1, 0), t)  # noqa: E731 (T, M) -> (M, T)
                    s_, o_, tans = lax.map(lambda a: chunk_tan(a[0], a[1], consts, a[2], a[3], a[4]),
                                           (state, params, stop, front(d_fl), front(d_par)))
                    return s_, o_, jax.tree.map(lambda a: jnp.moveaxis(a, 0, 1), tans)
        if mesh is not None and mesh.size > 1:
            f = jax.shard_map(f, mesh=mesh, in_specs=specs[0], out_specs=specs[1], check_vma=False)
        v_chunk = jax.jit(f)
    v_init = jax.jit(jax.vmap(init, in_axes=(0, None, None)))
    v_rebuild = jax.jit(jax.vmap(rebuild, in_axes=(0, 0, None)))
    v_init_tan = jax.jit(jax.vmap(init_tangent, in_axes=(0, 1, None, None), out_axes=1))
    v_kinds = jax.jit(jax.vmap(lambda params, consts: resolve(consts, params, st).kind, in_axes=(0, None)))
    return v_init, v_chunk, v_rebuild, v_init_tan, v_kinds


# ----------------------------------------------------------------------------- the driver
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


def _take(tree, i):
    return jax.tree.map(lambda a: np.asarray(a)[i], tree)


_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")


class CompileClock:
    """Seconds JAX spends tracing, lowering and compiling (its ``jax.monitoring`` duration events;
    a persistent-cache hit counts its retrieval) while the context is open, so that a run's
    compile time is reported apart from its running time."""

    def __init__(self):
        self.total = 0.0

    def __call__(self, event: str, duration: float, **_):
        if event in _COMPILE_EVENTS:
            self.total += duration

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)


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
    labels: JSON-able per-member labels checked on resume (e.g. the swept values); progress:
    None = cfg.run.progress.  Raises ConfigError before compiling when the memory estimate does
    not fit.  Returns a :class:`BatchResult`."""
    with CompileClock() as clock:
        return _run_batch(cfg, params_b, out, clock, **kw)


def _run_batch(cfg: Config, params_b: Params, out: str | None, clock: CompileClock, *, member_dirs=None, member_cfgs=None,
               saveat: SaveAt = SaveAt(), tangents=None, resume: bool = False, progress: bool | None = None,
               devices=None, problem: Problem | None = None, labels=None, desc: str = "",
               tangent_restart: int = 0) -> BatchResult:
    wall0 = time.perf_counter()
    dt = cfg.solver.dt
    n_total, settle, m, L = step_counts(cfg)
    M = int(jax.tree.leaves(params_b)[0].shape[0])
    labels = list(labels) if labels is not None else list(range(M))
    writer = dev.is_writer()
    if member_dirs is None:
        member_dirs = [out] if (out is not None and M == 1) else [None] * M
    member_cfgs = list(member_cfgs) if member_cfgs is not None else [cfg] * M
    use_ck = saveat.checkpoints and out is not None and cfg.run.checkpoint_keep > 0 and jax.process_count() == 1

    meta, ck_step = None, None
    if resume and out is not None:
        ck_step = ckpt.latest(out)
        if ck_step is None:
            note(f"--resume: no checkpoint in {ckpt.directory(out)}; starting from scratch")
        else:
            meta = ckpt.read_meta(out, ck_step)
            ckpt.check_config(out, cfg, meta)
            if (meta["n_total"], meta["m"], meta["chunk_len"]) != (n_total, m, L):
                raise ConfigError("--resume", out, f"checkpoint {ck_step} was written with {meta['n_total']} steps, "
                                                   f"m = {meta['m']}, chunk {meta['chunk_len']}: not this config's")
            if meta["labels"] != labels:
                raise ConfigError("--resume", out, f"checkpoint {ck_step} holds members {meta['labels']}, "
                                                   f"not {labels}: resume with the same values")
            changed = ckpt.changed_thresholds(out, cfg)
            if changed:  # a failure threshold stops a run, it does not change it
                note(f"--resume: {', '.join(changed)} as given now; the run up to the checkpoint is unchanged")
    spec = ckpt.spec_from_json(meta["spec"]) if meta else None
    setup = {"scene_s": 0.0, "init_s": 0.0}
    if problem is None or (spec is not None and problem.static.spec != spec):
        t_ = time.perf_counter()
        problem = build(cfg, spec=spec)  # the host scene (numpy) and the neighbour sizing
        setup["scene_s"] = time.perf_counter() - t_
    st, consts = problem.static, problem.consts

    # devices: a batch of one on one device; more members over up to M devices, padded to a multiple
    devs = list(devices) if devices is not None else jax.devices()
    devs = devs[: max(1, min(len(devs), M))]
    mesh = dev.mesh(devs)
    n_dev = mesh.size
    n, d = consts.rest.shape
    est = memory_estimate(n, st.spec.capacity, d, np.dtype(consts.rest.dtype).itemsize, st.spec)
    per_dev = math.ceil(M / n_dev) * max(1, 1 + (int(jax.tree.leaves(tangents)[0].shape[0]) if tangents is not None else 0))
    avail, source = available_memory(cfg.run.memory_limit)
    if avail is not None and est * per_dev > avail:
        key, val = ("run.memory_limit", cfg.run.memory_limit) if cfg.run.memory_limit > 0 else ("l0", cfg.l0)
        raise ConfigError(key, val, f"{n} particles x neighbour capacity {st.spec.capacity} ({d}-D, {cfg.solver.precision}), "
                                    f"{per_dev} state(s) per device, need an estimated {est * per_dev} bytes "
                                    f"({est * per_dev / 1e9:.3g} GB) but {avail} bytes ({avail / 1e9:.3g} GB) are available "
                                    f"({source}); use a coarser l0, a smaller scene, fewer members per batch, float32, "
                                    "or set run.memory_limit")
    params_h, n_pad = dev.pad(jax.tree.map(np.asarray, params_b), n_dev)
    Mp = M + n_pad
    sh_b, rep = dev.batch_sharding(mesh), dev.replicated(mesh)
    params_b = dev.put(params_h, sh_b)
    n_tan = 0
    if tangents is not None:
        n_tan = int(jax.tree.leaves(tangents)[0].shape[0])
        tan_h, _ = dev.pad(jax.tree.map(np.asarray, tangents), n_dev, axis=1)
        tangents = dev.put(tan_h, dev.NamedSharding(mesh, dev.P(None, dev.AXIS)))
    consts = dev.put(jax.tree.map(np.asarray, consts), rep)
    single = Mp == 1 and n_tan == 0

    compile_before = meta["timings"]["compile_s"] if meta is not None else 0.0
    t_, c_ = time.perf_counter(), clock.total
    strategy = member_strategy(devs[0].platform if devs else None)
    v_init, v_chunk, v_rebuild, v_init_tan, v_kinds = _batched(st, L, n_tan, single, mesh, strategy)
    t0 = jnp.asarray(-settle * dt, consts.rest.dtype)
    kinds = np.asarray(dev.get(v_kinds(params_b, consts)))  # (Mp, N): the plates placed per member
    if meta is not None:
        like = jax.eval_shape(v_init, params_b, consts, t0)
        state = dev.put(jax.tree.map(np.asarray, ckpt.restore(out, ck_step, like)), sh_b)
    else:
        state = v_init(params_b, consts, t0)
    d_fl = None
    if n_tan:
        zeros = jax.tree.map(lambda x: jnp.zeros((n_tan,) + x.shape, x.dtype), _float_part(state))
        d_fl = (v_init_tan(params_b, tangents, consts, t0),) + tuple(zeros[1:])
    jax.block_until_ready(state)
    setup["init_s"] = time.perf_counter() - t_ - (clock.total - c_)  # the plates placed, the first neighbour list (jit)

    # per-member records and folders
    recs = [records.Record(cfg, n_total, saveat.steps) for _ in range(M)]
    status, message = ["ok"] * Mp, [""] * Mp
    steps_done = np.zeros(Mp, np.int64)
    alive = np.arange(Mp) < M  # padding members are never recorded
    failure_files = [None] * M
    boundary: list = [None] * M  # a failed member's record at its last good boundary (for checkpoints)
    stats = dict(realloc=0, run_s=0.0, ck_s=0.0, settle_s=0.0, wall_before=0.0, chunk_times=[])
    folders = [None] * M
    snap_steps = snapshot_steps(cfg, n_total, m) if saveat.snapshots else []
    if meta is not None:
        for i, mm in enumerate(meta["members"]):
            steps_done[i] = mm["steps_done"]
            status[i], message[i] = mm["status"], mm["message"]
            failure_files[i] = mm.get("failure")
        for k in ("run_s", "ck_s", "settle_s", "realloc"):
            stats[k] = meta["timings"][k]
        stats["wall_before"] = meta["timings"]["wall_s"]
        # members that failed in the run are tried again from their last good state (a changed
        # failure threshold may let them through); one that failed in the relaxed start is not
        retry = [i for i in range(M) if status[i] != "ok" and steps_done[i] < n_total
                 and not message[i].startswith("during the relaxed start")]
        if retry:
            note(f"--resume: retrying {len(retry)} member(s) that had stopped ({message[retry[0]]})")
        for i in retry:
            status[i], message[i] = "ok", ""
    if writer:
        for i in range(M):
            if member_dirs[i] is None:
                continue
            if meta is None:
                folders[i] = outputs.MemberFolder(member_dirs[i], member_cfgs[i], series=saveat.series, snapshots=bool(snap_steps))
            else:
                mm = meta["members"][i]
                folders[i] = outputs.MemberFolder(member_dirs[i], member_cfgs[i], series=saveat.series, snapshots=bool(snap_steps),
                                                  resume_rows=mm["stats"]["rows"], resume_time=(mm["steps_done"] + 0.5) * dt)
    if meta is not None:
        for i, mm in enumerate(meta["members"]):
            rows = []
            if folders[i] is not None and saveat.series:
                ser = outputs.io.read_series(os.path.join(member_dirs[i], "series.csv"))
                cols = records.columns(cfg)
                rows = [list(r) for r in zip(*(ser[c] for c in cols))] if ser.get("time") else []
            recs[i].load_json(mm["stats"], rows)
        note(f"resuming from checkpoint step {ck_step} (members at t = "
             f"{', '.join(f'{s * dt:.4f}' for s in steps_done[:min(M, 4)])}{' ...' if M > 4 else ''} s)")

    mgr = ckpt.Manager(out, cfg.run.checkpoint_keep) if use_ck and writer else None
    ck_every = max(1, int(round(cfg.run.checkpoint_every / dt)) if cfg.run.checkpoint_every > 0 else 100 * m)
    last_ck = {"step": ck_step, "wall": time.perf_counter(), "done": steps_done.copy()}
    tan_out = {"probes": np.zeros((n_tan, M, n_total, len(cfg.probes))), "wall_force": np.zeros((n_tan, M, n_total, 2))} if n_tan else None

    def save_checkpoint():
        if mgr is None:
            return
        t_ = time.perf_counter()
        k = int(steps_done[:M].max())
        mem = []
        for i in range(M):
            rec = boundary[i] if boundary[i] is not None else recs[i]
            mem.append({"steps_done": int(steps_done[i]), "status": status[i], "message": message[i],
                        "failure": failure_files[i], "stats": rec.to_json(),
                        "snapshots": folders[i].snapshot_list() if folders[i] is not None else []})
        mgr.save(k, jax.tree.map(np.asarray, dev.get(state)), {
            "format": ckpt.FORMAT, "step": k, "members": mem, "labels": labels, "spec": ckpt.spec_to_json(st.spec),
            "config": to_toml(cfg), "n_total": n_total, "m": m, "chunk_len": L,
            "timings": {"run_s": stats["run_s"], "compile_s": compile_before + clock.total, "ck_s": stats["ck_s"] + time.perf_counter() - t_,
                        "settle_s": stats["settle_s"], "realloc": stats["realloc"],
                        "wall_s": stats["wall_before"] + time.perf_counter() - wall0}})
        stats["ck_s"] += time.perf_counter() - t_
        last_ck.update(step=k, wall=time.perf_counter(), done=steps_done.copy())

    bar = Progress(cfg.run.end_time, writer and (cfg.run.progress if progress is None else progress), desc)

    fluid_b = dev.put(kinds == scene_mod.FLUID, sh_b) if (n_tan and tangent_restart) else None

    def restart_tangents():
        """The fluid particles' tangents set to zero (a window of the windowed estimator starts
        from the primal state there); the walls' and plates' tangents, which the parameters
        set directly, are kept."""
        nonlocal d_fl
        z = lambda d: jnp.where(fluid_b.reshape((1,) + fluid_b.shape + (1,) * (d.ndim - 3)), jnp.zeros((), d.dtype), d)  # noqa: E731
        d_fl = (z(d_fl[0]), z(d_fl[1]), z(d_fl[2]), d_fl[3])

    def advance(params, phase_end, in_run):
        """Chunks until every live member reaches phase_end steps (of the relaxed start, or of the run)."""
        nonlocal state, d_fl, st, v_init, v_chunk, v_rebuild, v_init_tan
        while (alive & (steps_done < phase_end)).any():
            target = np.array([next((k for k in snap_steps if k > s), phase_end) if in_run else phase_end
                               for s in steps_done])
            if in_run and fluid_b is not None:  # chunks end on the restart boundaries
                target = np.minimum(target, (steps_done // tangent_restart + 1) * tangent_restart)
                if (steps_done[alive] % tangent_restart == 0).all() and steps_done[alive].min() > 0:
                    restart_tangents()
            target = np.minimum(target, phase_end)
            stops = dev.put(np.where(alive, target, steps_done).astype(np.int32), sh_b)
            t_, c_ = time.perf_counter(), clock.total
            if n_tan:
                new, obs, tans = v_chunk(state, params, consts, stops, d_fl, tangents)
            else:
                (new, obs), tans = v_chunk(state, params, consts, stops), None
            obs = dev.get(obs)
            t_ = time.perf_counter() - t_ - (clock.total - c_)  # compiling (a first call, a regrowth) is not running
            over = np.asarray(obs.overflow).any(axis=1) & alive
            if over.any():  # re-allocate with more room for all members and redo the chunk
                live = alive[:, None]
                st = grow(st, np.where(live, obs.nbr_max, 0), np.where(live, obs.cell_max, 0), np.where(live, obs.short_max, 0),
                          np.where(live, obs.far_max, 0), np.where(live, obs.lap_max, 0))
                v_init, v_chunk, v_rebuild, v_init_tan, _ = _batched(st, L, n_tan, single, mesh, strategy)
                state = v_rebuild(state, params, consts)
                stats["realloc"] += 1
                note(f"neighbour list overflow: re-allocated (capacity {st.spec.capacity}, cell capacity {st.spec.cell_capacity})")
                continue
            stats["run_s" if in_run else "settle_s"] += t_
            n_valid = np.where(alive, np.minimum(L, target - steps_done), 0)
            if in_run and n_valid.max() == L:
                stats["chunk_times"].append(t_ / L)
            tans_h = dev.get(tans[1]) if n_tan else None
            keep = np.ones(Mp, bool)
            failed_now = []
            live = [i for i in range(M) if alive[i] and n_valid[i] > 0]
            o_m = {i: Observables(*(np.asarray(a)[i] for a in obs)) for i in live}
            k_m = {i: health.check(o_m[i], int(n_valid[i])) for i in live}
            # the chunk-start state of every member, once, when one failed (a collective: every process)
            host0 = dev.get((state.pos, state.vel, state.p)) if any(k is not None for k in k_m.values()) else None
            for i in live:
                o_i, k = o_m[i], k_m[i]
                n_ok = int(n_valid[i]) if k is None else k
                s0 = int(steps_done[i])
                if in_run:
                    if k is not None:
                        boundary[i] = recs[i].copy()
                    rows = recs[i].add(o_i, s0, n_ok, int(n_valid[i]), k is not None)
                    if folders[i] is not None:
                        folders[i].rows(rows)
                    if n_tan and n_ok:
                        for j, name in enumerate(("probes", "wall_force")):
                            tan_out[name][:, i, s0: s0 + n_ok] = np.asarray(tans_h[j])[:, i, :n_ok]
                if k is None:
                    continue
                o_k = health.step_obs(o_i, k)
                kind = health.first_failure(o_k)
                step_no = s0 + k + 1
                t_fail = step_no * dt if in_run else (step_no - settle) * dt
                t_good = s0 * dt if in_run else (s0 - settle) * dt
                msg = health.message(kind, step_no, t_fail, o_k, st)
                if not in_run:
                    msg = "during the relaxed start (run.settle_time), " + msg
                bad = int(o_k["bad_index"])
                if folders[i] is not None:
                    pos, vel, p = _take(host0, i)
                    path = folders[i].failure(t_good, pos, vel, p, kinds[i], bad, scene_mod.INACTIVE)
                    failure_files[i] = os.path.basename(path)
                    msg += (f"; the last good state (step {s0}, t = {t_good:.4f} s, the start of the failing chunk) is in "
                            f"{path}" + (f", particle {bad} flagged" if bad >= 0 else ""))
                status[i], message[i] = "unstable", msg
                alive[i], keep[i] = False, False
                failed_now.append(i)
            steps_done[:] = np.where(keep, steps_done + n_valid, steps_done)
            if keep.all():
                state = new
                if n_tan:
                    d_fl = tans[0]
            else:  # failed members keep their state at the chunk's start
                sel = dev.put(keep, sh_b)
                state = jax.tree.map(lambda a, b: jnp.where(sel.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, state)
                if n_tan:
                    d_fl = jax.tree.map(lambda a, b: jnp.where(sel.reshape((1, -1) + (1,) * (a.ndim - 2)), a, b), tans[0], d_fl)
            if not in_run:
                continue
            if snap_steps:
                due = [i for i in range(M) if keep[i] and n_valid[i] > 0 and steps_done[i] in snap_steps]
                if due:  # fetched on every process (a collective), written by the writer
                    host = dev.get((state.pos, state.vel, state.p))
                    for i in due:
                        if folders[i] is not None:
                            folders[i].snapshot(steps_done[i] * dt, *_take(host, i), kinds[i])
            lo = int(steps_done[:M][alive[:M]].min()) if alive[:M].any() else n_total
            if failed_now and mgr is not None:
                if last_ck["step"] is None or (steps_done[:M] != last_ck["done"][:M]).any():
                    save_checkpoint()
                for i in failed_now:
                    message[i] += f"; checkpoint at step {last_ck['step']} kept"
            elif lo < n_total and (lo >= ((last_ck["step"] or 0) // ck_every + 1) * ck_every or (
                    cfg.run.checkpoint_wall > 0 and time.perf_counter() - last_ck["wall"] >= cfg.run.checkpoint_wall)):
                save_checkpoint()
            n_run = int(alive[:M].sum())
            rate = f"{1 / stats['chunk_times'][-1]:.1f} steps/s" if stats["chunk_times"] else ""
            bar.update(lo * dt, rate + (f", {n_run}/{M} running" if M > 1 else ""))

    if meta is None and settle:  # the relaxed start: damped steps, then t = 0 for every member
        advance(settle_params(cfg, params_b), settle, False)
        state = state._replace(t=jnp.zeros_like(state.t), step=jnp.zeros_like(state.step))
        if n_tan:
            d_fl = (d_fl[0], d_fl[1], d_fl[2], jnp.zeros_like(d_fl[3]))
        steps_done[:] = 0
    if fluid_b is not None and meta is None:
        restart_tangents()  # the first window starts at t = 0: the relaxed start is not differentiated
    if meta is None and 0 in snap_steps:
        host = dev.get((state.pos, state.vel, state.p))
        for i in range(M):
            if status[i] == "ok" and folders[i] is not None:
                folders[i].snapshot(0.0, *_take(host, i), kinds[i])
    alive[:] = (np.arange(Mp) < M) & np.array([s == "ok" for s in status])
    advance(params_b, n_total, True)
    if (steps_done[:M] != last_ck["done"][:M]).any() or last_ck["step"] is None:
        save_checkpoint()
    bar.close()
    ck_steps = mgr.steps() if mgr is not None else []
    if mgr is not None:
        mgr.close()

    # summaries
    compile_s = compile_before + clock.total
    wall = stats["wall_before"] + time.perf_counter() - wall0
    ct = stats["chunk_times"]
    summaries, series = [], []
    prov = outputs.provenance() if writer else {}
    for i in range(M):
        s = {"status": status[i], "message": message[i] or "finished"}
        s.update(recs[i].summary())
        counts = {name: int((kinds[i] == k).sum()) for name, k in
                  (("fluid", scene_mod.FLUID), ("wall", scene_mod.WALL), ("dummy", scene_mod.DUMMY), ("inactive", scene_mod.INACTIVE))}
        n_active = counts["fluid"] + counts["wall"] + counts["dummy"]
        s.update({
            "particles": counts,
            "snapshots": [f for _, f in folders[i].snapshot_list()] if folders[i] is not None else [],
            "wall_time_s": wall, "compile_time_s": compile_s,
            "settle": {"time_s": cfg.run.settle_time, "steps": settle, "wall_time_s": stats["settle_s"]},
            "setup_time_s": {**setup, "note": "scene_s: the host scene and neighbour sizing; init_s: the initial "
                                              "state (plates placed, first neighbour list), jitted; compilation excluded"},
            "run_time_s": stats["run_s"],
            "particle_steps_per_s": n_active * s["steps"] / stats["run_s"] if stats["run_s"] > 0 else 0.0,
            "step_time_s": {"median": float(np.median(ct)) if ct else None,
                            "q25": float(np.percentile(ct, 25)) if ct else None,
                            "q75": float(np.percentile(ct, 75)) if ct else None, "chunks": len(ct),
                            "note": f"wall seconds per step of each full {L}-step chunk run in this session"
                                    + (f", for all {M} members at once" if M > 1 else "")},
            "neighbor_reallocations": stats["realloc"], "neighbor_capacity": st.spec.capacity,
            "precision": cfg.solver.precision, "cg_preconditioner": st.cg_preconditioner, "memory_estimate_bytes": est, "memory_available_bytes": avail,
            "failure_snapshot": failure_files[i],
            "checkpoints": {"dir": ckpt.SUBDIR, "steps": ck_steps, "time_s": stats["ck_s"]} if mgr is not None else None,
            "resumed_from_step": ck_step if meta is not None else None,
            "batch": {"members": M, "devices": n_dev, "member": i, "label": labels[i]},
            "provenance": prov,
        })
        empty = [k for k, v in s["peaks"].items() if v is None]
        if empty and status[i] == "ok":
            s["warnings"] = [f"no output interval at t >= run.peak_after = {cfg.run.peak_after:g} s: peaks of "
                             f"{', '.join(empty)} are null"]
        summaries.append(s)
        series.append(recs[i].series())
        if folders[i] is not None:
            folders[i].close()
            folders[i].summary(s)
    steps = {name: np.stack([r.steps_array(name) for r in recs]) for name in saveat.steps} if saveat.steps else {}
    final = jax.tree.map(lambda a: np.asarray(a)[:M], dev.get(state))
    return BatchResult(summaries, series, steps, tan_out, final, st, status[:M])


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
    cg_iters (S,); failed: () bool, any step (relaxed start included) failed a check;
    first_failed: () int, the first failing run step (1-based) or -1; overflow: () bool, a
    neighbour list overflowed (the result is not to be trusted: :func:`mpsjax.problem.grow` the
    static and call again); nbr_max, cell_max, short_max, far_max, lap_max: () int, the sizes to grow to."""

    probes: jnp.ndarray
    wall_force: jnp.ndarray
    front_x: jnp.ndarray
    gauges: jnp.ndarray
    max_speed: jnp.ndarray
    cg_iters: jnp.ndarray
    failed: jnp.ndarray
    first_failed: jnp.ndarray
    overflow: jnp.ndarray
    nbr_max: jnp.ndarray
    cell_max: jnp.ndarray
    short_max: jnp.ndarray
    far_max: jnp.ndarray
    lap_max: jnp.ndarray


def rollout(problem: Problem, params: Params, *, remat: str = "both") -> Rollout:
    """The whole run of ``problem`` with ``params`` (the relaxed start included) as one pure
    function of params: jit it, vmap it, differentiate it (``jax.grad`` of any function of the
    result; the pressure solve is differentiated implicitly).  remat: 'none', 'chunk', 'step' or
    'both' (default): ``jax.checkpoint`` on chunks and/or steps, so that reverse mode keeps one
    state per chunk boundary plus one per step of the chunk being re-run."""
    if remat not in ("none", "chunk", "step", "both"):
        raise ConfigError("--remat", remat, "must be one of ('none', 'chunk', 'step', 'both')")
    cfg, st, consts = problem.cfg, problem.static, problem.consts
    n_total, settle, _, L = step_counts(cfg)
    chunk = make_chunk(st, L, remat=remat in ("step", "both"))

    def phase(state, p, n_chunks, stop):
        def body(s, _):
            s, o = chunk(s, p, consts, jnp.int32(stop))
            return s, o

        if remat in ("chunk", "both"):
            body = jax.checkpoint(body)
        return lax.scan(body, state, None, length=n_chunks)

    flat = lambda a, k: a.reshape((a.shape[0] * a.shape[1],) + a.shape[2:])[:k]  # (chunks, L, ...) -> (S, ...)
    state = init_state(st, consts, params, -settle * cfg.solver.dt)
    bad_s = over_s = jnp.asarray(False)
    nmax = cmax = smax = fmax = lmax = jnp.int32(0)
    if settle:
        state, o = phase(state, settle_params(cfg, params), math.ceil(settle / L), settle)
        bad_s, over_s = jnp.any(flat(failed(o), settle)), jnp.any(o.overflow)
        nmax, cmax, smax, fmax, lmax = (jnp.max(o.nbr_max), jnp.max(o.cell_max), jnp.max(o.short_max), jnp.max(o.far_max),
                                        jnp.max(o.lap_max))
        state = state._replace(t=jnp.zeros_like(state.t), step=jnp.int32(0))
    state, o = phase(state, params, math.ceil(n_total / L), n_total)
    bad = flat(failed(o), n_total)
    return Rollout(flat(o.probes, n_total), flat(o.wall_force, n_total), flat(o.front_x, n_total), flat(o.gauges, n_total),
                   flat(o.max_speed, n_total), flat(o.cg_iters, n_total), bad_s | jnp.any(bad),
                   jnp.where(jnp.any(bad), jnp.argmax(bad) + 1, -1), over_s | jnp.any(flat(o.overflow, n_total)),
                   jnp.maximum(nmax, jnp.max(o.nbr_max)), jnp.maximum(cmax, jnp.max(o.cell_max)),
                   jnp.maximum(smax, jnp.max(o.short_max)), jnp.maximum(fmax, jnp.max(o.far_max)),
                   jnp.maximum(lmax, jnp.max(o.lap_max)))
