"""Vectorised sweeps: many members (values of one traced parameter) in one compiled call.

``sweep(cfg, "baffles.0.height", values, out_dir)`` runs every member to ``run.end_time`` with
``jax.vmap`` over the member axis of the state and :class:`mpsjax.step.Params`; the constants
(scene arrays) are shared, so one compilation serves every value (:data:`mpsjax.simulate.TRACED`
lists the keys that may be swept; a static key is refused, naming it).

* **Batches** that fit memory: the step's working set per member (:func:`simulate.memory_estimate`)
  against the available memory decides how many members run at once (``batch`` overrides).
* **Devices**: the member axis is sharded over a 1-D mesh of every device JAX sees
  (``jax.sharding.NamedSharding(Mesh(devices, ("batch",)), P("batch"))``); the scene constants are
  replicated.  One CPU, one GPU or several run the same code.  On several hosts, start each
  process with ``jax.distributed.initialize()`` (``mpsjax sweep --distributed``): ``jax.devices()``
  then spans the hosts, inputs are placed with ``jax.make_array_from_callback`` and results
  gathered with ``multihost_utils.process_allgather``; every process writes nothing but process 0.
* **Per-member status**: a member that fails a check (NaN, escaped particle, CG or CFL failure)
  is frozen at its last good chunk boundary and reported ``unstable`` with its message; the others
  finish.  A neighbour-list overflow in any member re-allocates for all and redoes the chunk.

:func:`run_members` is the driver; :mod:`mpsjax.gradients` uses it, with tangents, for
forward-mode derivatives.  Outputs of :func:`sweep`: ``sweep.csv`` (parameter, status, peak and
raw peak of each probe, mean wall forces, CG and CFL statistics, message), ``series/NNN.csv`` (each
member's series: time, probes, front_x, wall forces), ``sweep.png`` (peak of each probe against
the parameter, failed members marked), ``summary.json`` and ``config.toml``.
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
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from . import io, neighbors, scene as scene_mod, simulate
from .config import Config, ConfigError, to_toml
from .step import Observables, State, Static, failed, resolve

# observables kept per step (tangents, when asked for, of the first two)
_KEPT = ("probes", "wall_force", "front_x", "cg_iters", "cfl", "cg_residual", "max_speed", "escaped")


def parse_values(spec: str, key: str = "--values") -> np.ndarray:
    """'a:b:n' -> n values evenly from a to b (inclusive); 'v1,v2,...' -> those values."""
    try:
        if ":" in spec:
            a, b, n = spec.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return np.linspace(float(a), float(b), n)
        vals = np.array([float(v) for v in spec.split(",") if v.strip()])
        if vals.size == 0:
            raise ValueError
        return vals
    except ValueError:
        raise ConfigError(key, spec, "must be 'start:stop:count' (count >= 1) or a comma-separated list of numbers") from None


def member_configs(cfg: Config, key: str, values) -> list[Config]:
    """The config of each member (validated: a value out of range is a ConfigError naming it)."""
    simulate.traced_key(cfg, key)
    return [cfg.with_overrides({key: float(v)}) for v in values]


def stack_params(cfg: Config, key: str, values, dtype=None):
    """Params with a leading member axis (M, ...): the config's, with ``key`` set to each value."""
    base = simulate.params_of(cfg)
    members = [simulate.with_param(base, cfg, key, v) for v in values]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *members)


class MemberRun(NamedTuple):
    """Per-member results of :func:`run_members`. M members, S = n_total steps, P probes.

    status: list of 'ok' / 'unstable'; message: list of str; steps: (M,) good steps recorded
    (a failed member's include those of its failing chunk before the failure);
    obs: {name: (M, S, ...)} per-step observables of :data:`_KEPT` (0 beyond a member's last
    good step); tangents: {'probes': (T, M, S, P), 'wall_force': (T, M, S, 2)} or None;
    spec: the final neighbour spec; compile_s, run_s: seconds; n_active: (M,) active particles."""

    status: list
    message: list
    steps: np.ndarray
    obs: dict
    tangents: dict | None
    spec: neighbors.NeighborSpec
    compile_s: float
    run_s: float
    n_active: np.ndarray


def _mesh(devices=None) -> Mesh:
    devs = list(devices) if devices is not None else jax.devices()
    return Mesh(np.array(devs), ("batch",))


def _put(x, sharding):
    """Place a host/device array with the sharding (multi-host safe)."""
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def _get(tree):
    """Fetch a (possibly multi-host sharded) pytree to host NumPy."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)


def _float_part(s: State):
    return (s.pos, s.vel, s.p, s.t)


@functools.lru_cache(maxsize=8)
def _batched_fns(st: Static, length: int, n_tan: int):
    """jit'ed vmapped (over members) init, chunk and neighbour rebuild; with n_tan > 0 the chunk
    also pushes n_tan tangent directions of (state floats, params) through (forward mode)."""
    chunk = simulate.make_chunk(st, length)

    def init(params, consts, t0):
        return simulate.init_state(st, consts, params, t0)

    def rebuild(state, params, consts):
        kind = resolve(consts, params, st).kind
        return state._replace(nbr=neighbors.build(st.spec, state.pos, kind != scene_mod.INACTIVE))

    def chunk_tan(state, params, consts, stop, d_fl, d_par):
        def fun(fl, par):
            s_in = state._replace(pos=fl[0], vel=fl[1], p=fl[2], t=fl[3])
            s_out, obs = chunk(s_in, par, consts, stop)
            return (_float_part(s_out), (obs.probes, obs.wall_force)), (s_out, obs)

        def one(dfl, dpar):
            _, tan, aux = jax.jvp(fun, (_float_part(state), params), (dfl, dpar), has_aux=True)
            return tan, aux

        # the primal (aux) does not depend on the direction; the solver's iteration count comes
        # out batched (the tangent solves share its loop), so the first direction's is kept
        tans, aux = jax.vmap(one)(d_fl, d_par)
        s_out, obs = jax.tree.map(lambda a: a[0], aux)
        return s_out, obs, tans

    def init_tangent(params, d_par, consts, t0):
        # the initial positions depend on params (plates placed, pose at t = 0): their tangent
        return jax.vmap(lambda dp: jax.jvp(lambda q: init(q, consts, t0).pos, (params,), (dp,))[1])(d_par)

    v_init_tan = jax.jit(jax.vmap(init_tangent, in_axes=(0, 1, None, None), out_axes=1))
    v_init = jax.jit(jax.vmap(init, in_axes=(0, None, None)))
    v_rebuild = jax.jit(jax.vmap(rebuild, in_axes=(0, 0, None)))
    if n_tan == 0:
        v_chunk = jax.jit(jax.vmap(chunk, in_axes=(0, 0, None, 0)))
    else:
        v_chunk = jax.jit(jax.vmap(chunk_tan, in_axes=(0, 0, None, 0, 1, 1), out_axes=(0, 0, 1)))
    v_kinds = jax.jit(jax.vmap(lambda params, consts: resolve(consts, params, st).kind, in_axes=(0, None)))
    return v_init, v_chunk, v_rebuild, v_init_tan, v_kinds


def run_members(cfg: Config, params_b, *, tangents=None, devices=None, progress: bool = False,
                st: Static | None = None, consts=None) -> MemberRun:
    """Run M members (params_b: Params with a leading axis M) of one config's scene from the
    relaxed start to run.end_time, all in one vmapped, sharded chunk per ``lax.scan``.

    tangents: optional Params with leading axes (T, M, ...): T tangent directions per member;
    their pushforward through every step gives d(probes), d(wall_force) per step (forward mode,
    no tape).  devices: the devices of the mesh (default all).  Returns a :class:`MemberRun`.
    """
    dt = cfg.solver.dt
    n_total, settle, _, length = simulate.step_counts(cfg)
    if st is None or consts is None:
        st, _, consts, _ = simulate.split(cfg)
    M = int(jax.tree.leaves(params_b)[0].shape[0])
    mesh = _mesh(devices)
    n_dev = mesh.devices.size
    pad = (-M) % n_dev
    take = lambda x: np.concatenate([np.asarray(x), np.repeat(np.asarray(x)[:1], pad, axis=0)]) if pad else np.asarray(x)
    sh_b = NamedSharding(mesh, P("batch"))
    sh_t = NamedSharding(mesh, P(None, "batch"))
    rep = NamedSharding(mesh, P())
    params_b = jax.tree.map(lambda x: _put(take(x), sh_b), params_b)
    n_tan = 0
    if tangents is not None:
        n_tan = int(jax.tree.leaves(tangents)[0].shape[0])
        tangents = jax.tree.map(lambda x: _put(np.concatenate([np.asarray(x), np.repeat(np.asarray(x)[:, :1], pad, axis=1)], 1)
                                                if pad else np.asarray(x), sh_t), tangents)
    consts = jax.device_put(consts, rep)
    Mp = M + pad

    compile_s = 0.0
    t_c = time.perf_counter()
    v_init, v_chunk, v_rebuild, v_init_tan, v_kinds = _batched_fns(st, length, n_tan)
    state = v_init(params_b, consts, jnp.asarray(-settle * dt, consts.rest.dtype))
    kinds = np.asarray(_get(v_kinds(params_b, consts)))
    n_active = (kinds != scene_mod.INACTIVE).sum(axis=1)[:M]
    d_fl = None
    if n_tan:
        zeros_fl = jax.tree.map(lambda x: jnp.zeros((n_tan,) + x.shape, x.dtype), _float_part(state))
        d_pos = v_init_tan(params_b, tangents, consts, jnp.asarray(-settle * dt, consts.rest.dtype))
        d_fl = (d_pos,) + tuple(zeros_fl[1:])
    compile_s += time.perf_counter() - t_c

    S = n_total
    kept = {k: None for k in _KEPT}
    tan_out = {"probes": None, "wall_force": None} if n_tan else None
    status, message = ["ok"] * Mp, [""] * Mp
    alive = np.ones(Mp, bool)
    steps_done = np.zeros(Mp, np.int64)
    last_note = [0.0]
    recorded = np.zeros(Mp, np.int64)  # good steps recorded (a failed member's include its last chunk's)
    run_s = 0.0

    def stops(target):
        return _put(np.where(alive, target, steps_done).astype(np.int32), sh_b)

    def do_chunk(state, params, target, d_fl):
        nonlocal st, v_init, v_chunk, v_rebuild, v_init_tan, compile_s
        while True:
            t0 = time.perf_counter()
            if n_tan:
                new, obs, tans = v_chunk(state, params, consts, stops(target), d_fl, tangents)
            else:
                new, obs = v_chunk(state, params, consts, stops(target))
                tans = None
            obs_h = _get(obs)
            dt_s = time.perf_counter() - t0
            over = np.asarray(obs_h.overflow) & alive[:, None]
            if not over.any():
                return state, new, obs_h, _get(tans) if tans is not None else None, tans, dt_s
            spec = neighbors.grow(st.spec, neighbors.NeighborList(None, np.asarray(obs_h.nbr_max), np.asarray(obs_h.cell_max), None),
                                  short_max=np.asarray(obs_h.short_max))
            st = st._replace(spec=spec)
            t_c = time.perf_counter()
            v_init, v_chunk, v_rebuild, v_init_tan, _ = _batched_fns(st, length, n_tan)
            state = v_rebuild(state, params, consts)
            compile_s += time.perf_counter() - t_c
            _note(f"neighbour list overflow: re-allocated (capacity {spec.capacity}, cell capacity {spec.cell_capacity})")

    def advance(state, params, target, d_fl, record_from):
        """Chunks until every live member reaches ``target`` steps; records observables at
        global step indices (record_from + step) when record_from is not None."""
        nonlocal run_s
        while True:
            cur = steps_done.copy()
            if not (alive & (cur < target)).any():
                return state, d_fl
            state, new, obs, tans_h, tans_dev, dt_s = do_chunk(state, params, target, d_fl)  # state: rebuilt on overflow
            run_s += dt_s
            n_valid = np.minimum(length, np.where(alive, target - cur, 0))
            bad = np.asarray(failed(obs))
            keep = np.ones(Mp, bool)
            for i in range(Mp):
                if not alive[i] or n_valid[i] <= 0:
                    continue
                b_i = bad[i, : n_valid[i]]
                if b_i.any():
                    k = int(np.argmax(b_i))
                    o_i = simulate._step_obs(Observables(*(np.asarray(a)[i] for a in obs)), k)
                    kind = simulate._failure_kind(o_i)
                    phase = "during the relaxed start, " if record_from is None else ""
                    t_fail = (cur[i] + k + 1) * dt if record_from is not None else (cur[i] + k + 1 - settle) * dt
                    status[i] = "unstable"
                    message[i] = phase + simulate._failure_message(kind, int(cur[i] + k + 1), t_fail, o_i, st)
                    alive[i], keep[i] = False, False
                    n_valid[i] = k  # the good steps of the chunk are recorded; the state is not advanced
            if record_from is not None:
                for name in _KEPT:
                    a = np.asarray(getattr(obs, name))
                    if kept[name] is None:
                        kept[name] = np.zeros((Mp, S) + a.shape[2:], a.dtype)
                    for i in range(Mp):
                        if n_valid[i] > 0:
                            kept[name][i, cur[i]: cur[i] + n_valid[i]] = a[i, : n_valid[i]]
                if n_tan:
                    for j, name in enumerate(("probes", "wall_force")):
                        a = np.asarray(tans_h[1][j])  # (T, Mp, L, ...)
                        if tan_out[name] is None:
                            tan_out[name] = np.zeros((n_tan, Mp, S) + a.shape[3:], a.dtype)
                        for i in range(Mp):
                            if n_valid[i] > 0:
                                tan_out[name][:, i, cur[i]: cur[i] + n_valid[i]] = a[:, i, : n_valid[i]]
            steps_done[:] = np.where(keep, cur + n_valid, cur)
            if record_from is not None:
                recorded[:] = np.where(n_valid > 0, cur + n_valid, recorded)
            if keep.all():
                state = new
                if n_tan:
                    d_fl = tans_dev[0]
            else:  # failed members keep their state at the chunk's start
                sel = _put(keep, sh_b)
                state = jax.tree.map(lambda a, b: jnp.where(sel.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, state)
                if n_tan:
                    selt = _put(keep, NamedSharding(mesh, P("batch")))
                    d_fl = jax.tree.map(lambda a, b: jnp.where(selt.reshape((1, -1) + (1,) * (a.ndim - 2)), a, b), tans_dev[0], d_fl)
            if progress and record_from is not None and (time.perf_counter() - last_note[0] > 5.0 or not (alive & (steps_done < target)).any()):
                last_note[0] = time.perf_counter()
                _note(f"sweep: t = {steps_done[alive].min(initial=target) * dt:.3f}/{n_total * dt:.3f} s, "
                      f"{int(alive[:M].sum())}/{M} members running")

    if settle:
        p_settle = params_b._replace(damping=jnp.full_like(params_b.damping, cfg.run.settle_damping))
        state, d_fl = advance(state, p_settle, settle, d_fl, None)
        state = state._replace(t=jnp.zeros_like(state.t), step=jnp.zeros_like(state.step))
        if n_tan:
            d_fl = (d_fl[0], d_fl[1], d_fl[2], jnp.zeros_like(d_fl[3]))
        steps_done[:] = 0
    for name in _KEPT:  # members that never recorded a step
        if kept[name] is None:
            shape = {"probes": (len(cfg.probes),), "wall_force": (2,)}.get(name, ())
            kept[name] = np.zeros((Mp, S) + shape)
    state, d_fl = advance(state, params_b, n_total, d_fl, 0)
    if n_tan:
        for name, shape in (("probes", (len(cfg.probes),)), ("wall_force", (2,))):
            if tan_out[name] is None:
                tan_out[name] = np.zeros((n_tan, Mp, S) + shape)
        tan_out = {k: v[:, :M] for k, v in tan_out.items()}
    return MemberRun(status[:M], message[:M], recorded[:M].copy(), {k: v[:M] for k, v in kept.items()},
                     tan_out, st.spec, compile_s, run_s, n_active)


def _note(text: str) -> None:
    sys.stderr.write(f"mpsjax: {text}\n")
    sys.stderr.flush()


def series_rows(values: np.ndarray, n_steps: int, m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(t_mid (R,), means (R, ...)): the output-interval means of per-step values (S, ...) over
    the first n_steps steps, as ``mpsjax run`` writes them (a last partial interval included)."""
    rows = math.ceil(n_steps / m)
    t, out = np.zeros(rows), np.zeros((rows,) + values.shape[1:])
    for k in range(rows):
        a, b = k * m, min((k + 1) * m, n_steps)
        t[k] = (a + b) / 2 * dt
        out[k] = values[a:b].mean(axis=0)
    return t, out


def row_steps(status: str, n: int, m: int) -> int:
    """Steps that make series rows: all n of a finished member (a last partial interval
    included), only whole output intervals of an unstable one (as ``mpsjax run`` writes them)."""
    return n if status == "ok" else (n // m) * m


def member_summary(cfg: Config, run: MemberRun, i: int) -> dict:
    """Peaks (of output-interval means after run.peak_after, as ``mpsjax run`` reports them), raw
    peaks, mean wall forces, CG and CFL statistics of member i."""
    dt = cfg.solver.dt
    m = max(1, int(round(cfg.run.output_interval / dt)))
    n = int(run.steps[i])
    names = [p.name for p in cfg.probes]
    o = run.obs
    t_rows, pr = series_rows(o["probes"][i], row_steps(run.status[i], n, m), m, dt)
    late = t_rows >= cfg.run.peak_after
    t_steps = (1 + np.arange(n)) * dt
    late_s = t_steps >= cfg.run.peak_after
    peaks = pr[late].max(axis=0) if late.any() else np.full(len(names), np.nan)
    raw = o["probes"][i, :n][late_s].max(axis=0) if late_s.any() else np.full(len(names), np.nan)
    fw = o["wall_force"][i, :n].mean(axis=0) if n else np.full(2, np.nan)
    cg = o["cg_iters"][i, :n]
    return {"status": run.status[i], "message": run.message[i], "steps": n,
            "peaks": dict(zip(names, map(float, peaks))), "peaks_raw": dict(zip(names, map(float, raw))),
            "wall_force_mean": {"left": float(fw[0]), "right": float(fw[1])},
            "cg_mean": float(cg.mean()) if n else 0.0, "cg_max": int(cg.max()) if n else 0,
            "worst_cfl": float(o["cfl"][i, :n].max()) if n else 0.0,
            "worst_residual": float(o["cg_residual"][i, :n].max()) if n else 0.0,
            "escaped_particles": int(o["escaped"][i, :n].max()) if n else 0,
            "active_particles": int(run.n_active[i])}


def batch_size(cfg: Config, st: Static, n_particles: int, members: int, n_dev: int) -> int:
    """Members per batch: as many as the memory estimate allows (a multiple of the device count)."""
    itemsize = 8 if cfg.solver.precision == "float64" else 4
    est = simulate.memory_estimate(n_particles, st.spec.capacity, cfg.dim, itemsize, st.spec)
    avail, _ = simulate.available_memory(cfg.run.memory_limit)
    per_dev = max(1, int(0.5 * avail // est)) if avail else members
    return max(n_dev, min(members, per_dev * n_dev) // n_dev * n_dev)


def sweep(cfg: Config, key: str, values, out_dir: str | None = None, *, batch: int | None = None,
          devices=None, progress: bool = False, plot: bool = True) -> dict:
    """Run the config once per value of traced key ``key`` (vmapped, sharded, batched); write the
    outputs listed in the module docstring to out_dir (if given).  Returns a dict with 'key',
    'values', 'members' (one :func:`member_summary` each, plus 'value'), 'series' (per member:
    t (R,), probes (R, P)), 'compile_s', 'run_s', 'wall_s', 'batch', 'devices'."""
    wall0 = time.perf_counter()
    values = np.asarray(values, float)
    member_configs(cfg, key, values)  # validates every value (ConfigError names key and value)
    st, params, consts, sc = simulate.split(cfg)
    simulate._check_memory(cfg, st, consts)
    mesh = _mesh(devices)
    n_dev = mesh.devices.size
    bsz = batch or batch_size(cfg, st, consts.rest.shape[0], len(values), n_dev)
    if bsz < 1:
        raise ConfigError("--batch", bsz, "must be >= 1")
    members, series = [], []
    compile_s = run_s = 0.0
    dt = cfg.solver.dt
    m = max(1, int(round(cfg.run.output_interval / dt)))
    for b0 in range(0, len(values), bsz):
        vals = values[b0: b0 + bsz]
        res = run_members(cfg, stack_params(cfg, key, vals), devices=devices, progress=progress, st=st, consts=consts)
        st = st._replace(spec=res.spec)
        compile_s += res.compile_s
        run_s += res.run_s
        for i, v in enumerate(vals):
            s = member_summary(cfg, res, i)
            s["value"] = float(v)
            members.append(s)
            n = int(res.steps[i])
            nn = row_steps(res.status[i], n, m)
            t, pr = series_rows(res.obs["probes"][i], nn, m, dt)
            _, fx = series_rows(res.obs["front_x"][i], nn, m, dt)
            _, fw = series_rows(res.obs["wall_force"][i], nn, m, dt)
            series.append({"t": t, "probes": pr, "front_x": fx, "wall_force": fw})
    out = {"key": key, "values": values.tolist(), "members": members, "series": series, "compile_s": compile_s,
           "run_s": run_s, "wall_s": time.perf_counter() - wall0, "batch": bsz,
           "devices": [str(d) for d in mesh.devices.ravel()]}
    if out_dir is not None and jax.process_index() == 0:
        write_outputs(cfg, out, out_dir, plot=plot)
    return out


def write_outputs(cfg: Config, res: dict, out_dir: str, plot: bool = True) -> None:
    """sweep.csv, series/NNN.csv, summary.json, config.toml and (plot) sweep.png under out_dir."""
    os.makedirs(os.path.join(out_dir, "series"), exist_ok=True)
    names = [p.name for p in cfg.probes]
    key = res["key"]
    cols = [key, "status", *[f"peak_{n}" for n in names], *[f"raw_peak_{n}" for n in names],
            "wall_force_left", "wall_force_right", "cg_mean", "cg_max", "worst_cfl", "escaped_particles",
            "active_particles", "message"]
    lines = [",".join(cols)]
    for s in res["members"]:
        row = [repr(s["value"]), s["status"], *[repr(s["peaks"][n]) for n in names], *[repr(s["peaks_raw"][n]) for n in names],
               repr(s["wall_force_mean"]["left"]), repr(s["wall_force_mean"]["right"]), repr(s["cg_mean"]), str(s["cg_max"]),
               repr(s["worst_cfl"]), str(s["escaped_particles"]), str(s["active_particles"]),
               '"' + s["message"].replace('"', "'") + '"']
        lines.append(",".join(row))
    io.write_text_atomic(os.path.join(out_dir, "sweep.csv"), "\n".join(lines) + "\n")
    for i, sr in enumerate(res["series"]):
        w = io.SeriesWriter(os.path.join(out_dir, "series", f"{i:03d}.csv"),
                            ["time", *names, "front_x", "wall_force_left", "wall_force_right"])
        w.rows([[t, *p, f, *fw] for t, p, f, fw in zip(sr["t"], sr["probes"], sr["front_x"], sr["wall_force"])])
        w.close()
    io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
    io.write_json_atomic(os.path.join(out_dir, "summary.json"), {k: v for k, v in res.items() if k != "series"})
    if plot:
        from . import plot as plot_mod
        plot_mod.sweep_peaks(res, names, os.path.join(out_dir, "sweep.png"))
