"""From a validated Config to a finished run: the Static/Params split, the compiled chunk
(``lax.scan`` of the step), and the host loop that checks, re-allocates, writes and reports.

The one place that decides what is static and what is traced is :func:`split`:

* Static (recompile when they change): ``dim``, ``l0`` and every tank/fluid-block size (they set
  the particle count), wall layers, radii, ``solver.dt``, the solver's discrete choices
  (gradient form, correction, clamping, collision, surface tests, CG tolerance and cap,
  precision), the neighbour capacity, probe averaging options.
* Params (traced leaves, sweepable and differentiable): ``fluid.density``, ``fluid.viscosity``,
  ``fluid.gravity``, ``solver.gamma``, ``solver.compressibility``.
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

from . import io, neighbors, probes, scene as scene_mod
from .config import Config, to_toml
from .step import Consts, Observables, Params, State, Static, failed, make_step

jax.config.update("jax_enable_x64", True)


class Prepared(NamedTuple):
    """Everything a run needs: config, host scene, static config, params, constants, initial state."""

    cfg: Config
    scene: scene_mod.Scene
    static: Static
    params: Params
    consts: Consts
    state: State


def _static(cfg: Config, sc: scene_mod.Scene, spec: neighbors.NeighborSpec) -> Static:
    s, l0 = cfg.solver, cfg.l0
    return Static(
        dim=cfg.dim, l0=l0, dt=s.dt, ref=sc.ref, re_nd=s.re_nd * l0, re_lap=s.re_lap * l0, spec=spec,
        dtype=s.precision, gradient=s.gradient, gradient_correction=s.gradient_correction,
        wall_pressure=s.wall_pressure_in_gradient, clamp_negative=s.clamp_negative, collision=s.collision, collision_stage=s.collision_stage,
        collision_distance=s.collision_distance * l0, restitution=s.restitution,
        surface_threshold=s.surface_threshold, surface_nd_beta=s.surface_nd_beta,
        density_source=s.density_source, surface_fluid=s.surface_fluid, surface_wall=s.surface_wall, cg_tol=s.cg_tol, cg_max_iter=s.cg_max_iter,
        extent=tuple(float(e) for e in sc.extent), closed=cfg.tank.closed,
        shifting=s.shifting, shifting_max=s.shifting_max * l0,
        probe_radius=cfg.probe.radius * l0, probe_particles=cfg.probe.particles, cfl_max=s.cfl_max)


def split(cfg: Config, sc: scene_mod.Scene | None = None, spec: neighbors.NeighborSpec | None = None):
    """(Static, Params, Consts) of a config; builds the scene and sizes the neighbour list if not given."""
    sc = sc if sc is not None else scene_mod.build(cfg)
    dt = jnp.float64 if cfg.solver.precision == "float64" else jnp.float32
    active = sc.kind != scene_mod.INACTIVE
    if spec is None:
        spec = neighbors.allocate(sc.pos, active, (cfg.solver.re_lap + cfg.solver.neighbor_skin) * cfg.l0,
                                  sc.grid_lo, sc.grid_hi)
    st = _static(cfg, sc, spec)
    f = cfg.fluid
    params = Params(*(jnp.asarray(v, dt) for v in (f.density, f.viscosity, f.gravity, cfg.solver.gamma,
                                                  cfg.solver.compressibility, 0.0)))
    q = probes.sampling_points(cfg, sc.extent)
    consts = Consts(jnp.asarray(sc.kind), jnp.asarray(sc.body), jnp.asarray(sc.pos, dt),
                    jnp.asarray(q, dt), jnp.asarray([g.x for g in cfg.gauges], dt))
    return st, params, consts, sc


def init_state(st: Static, consts: Consts) -> State:
    """Particles at their lattice sites, at rest, zero pressure, t = 0."""
    pos = consts.rest
    nbr = neighbors.build(st.spec, pos, consts.kind != scene_mod.INACTIVE)
    z = jnp.zeros((), pos.dtype)
    return State(pos, jnp.zeros_like(pos), jnp.zeros(pos.shape[0], pos.dtype), z, jnp.int32(0), nbr)


def prepare(cfg: Config) -> Prepared:
    """Scene, split and initial state of a config."""
    st, params, consts, sc = split(cfg)
    return Prepared(cfg, sc, st, params, consts, init_state(st, consts))


def make_chunk(st: Static, length: int):
    """``chunk(state, params, consts, n_total) -> (state, Observables stacked (length, ...))``: a
    ``lax.scan`` of ``length`` steps; steps numbered n_total and beyond are skipped (state unchanged,
    their observables are not to be read).  Pure; jit it (``compiled_chunk`` does, with caching)."""
    step = make_step(st)

    def chunk(state, params, consts, n_total):
        def body(s, _):
            return lax.cond(s.step < n_total, lambda s_: step(s_, params, consts),
                            lambda s_: (s_, _empty_obs(step, s_, params, consts)), s)

        return lax.scan(body, state, None, length=length)

    return chunk


def _empty_obs(step, s, params, consts):
    shapes = jax.eval_shape(step, s, params, consts)[1]
    return jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)


@functools.lru_cache(maxsize=16)
def _jitted_chunk(st: Static, length: int):
    return jax.jit(make_chunk(st, length))


def compiled_chunk(st: Static, length: int, state, params, consts):
    """(compiled chunk, compile seconds): ahead-of-time compiled for these shapes (persistent cache applies)."""
    t0 = time.perf_counter()
    fn = _jitted_chunk(st, length).lower(state, params, consts, jnp.int32(0)).compile()
    return fn, time.perf_counter() - t0


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (default ~/.cache/mpsjax/jax, or $MPSJAX_CACHE)."""
    path = path or os.environ.get("MPSJAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "mpsjax", "jax")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


class Progress:
    """A one-line progress bar on stderr: simulated time, rate and ETA."""

    def __init__(self, end_time: float, enabled: bool):
        self.end, self.enabled, self.t0 = end_time, enabled, time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, t: float, steps_per_s: float) -> None:
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        frac = min(1.0, t / self.end)
        eta = el * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = f"[{bar}] t = {t:.3f}/{self.end:.3f} s  {steps_per_s:7.1f} steps/s  ETA {eta:6.1f} s"
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def _failure_message(kind: str, step: int, t: float, obs_i: dict, st: Static) -> str:
    what = {
        "nan": "NaN/Inf in positions or pressure",
        "escaped": f"{obs_i['escaped']} fluid particle(s) beyond a wall face (first: particle {obs_i['bad_index']} "
                   f"at {np.round(obs_i['bad_pos'], 4).tolist()} m)",
        "cg_fail": f"CG did not converge in {st.cg_max_iter} iterations (residual {obs_i['cg_residual']:.2e})",
        "cfl_fail": f"CFL {obs_i['cfl']:.3f} above solver.cfl_max = {st.cfl_max:g}",
    }[kind]
    hint = {"nan": "a smaller solver.dt or a finer l0", "escaped": "a smaller solver.dt or the collision model",
            "cg_fail": "a larger solver.cg_max_iter, solver.compressibility > 0 (closed pockets) or a smaller dt",
            "cfl_fail": "a smaller solver.dt"}[kind]
    return f"unstable at step {step} (t = {t:.4f} s): {what}; try {hint}"


def _regrow(st: Static, state: State, consts: Consts, params: Params, obs: Observables, chunk_len: int):
    """Neighbour overflow in a chunk: a larger spec, the state's list rebuilt with it, and the chunk
    compiled for it. Returns (static, state, compiled chunk, compile seconds)."""
    spec = neighbors.grow(st.spec, neighbors.NeighborList(None, obs.nbr_max, obs.cell_max, None))
    st = st._replace(spec=spec)
    state = state._replace(nbr=neighbors.build(spec, state.pos, consts.kind != scene_mod.INACTIVE))
    fn, c_s = compiled_chunk(st, chunk_len, state, params, consts)
    return st, state, fn, c_s


def run(cfg: Config, out_dir: str, progress: bool | None = None) -> dict:
    """Run a config to run.end_time, writing DIR/series.csv, DIR/summary.json, DIR/config.toml.

    Returns the summary dict. Stops early (status 'unstable') at the first failed step and keeps
    everything written up to the last complete output interval before it.
    """
    os.makedirs(out_dir, exist_ok=True)
    io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
    wall0 = time.perf_counter()
    prep = prepare(cfg)
    st, params, consts, state = prep.static, prep.params, prep.consts, prep.state
    dt = cfg.solver.dt
    n_total = int(round(cfg.run.end_time / dt))
    m = max(1, int(round(cfg.run.output_interval / dt)))
    chunk_len = cfg.run.chunk_steps or m * math.ceil(100 / m)
    chunk_len = m * math.ceil(chunk_len / m)
    names = [p.name for p in cfg.probes]
    gnames = [g.name for g in cfg.gauges]
    writer = io.SeriesWriter(os.path.join(out_dir, "series.csv"), ["time", *names, "front_x", *gnames])
    counts = prep.scene.counts()
    n_active = counts["fluid"] + counts["wall"] + counts["dummy"]

    fn, compile_s = compiled_chunk(st, chunk_len, state, params, consts)
    settle_s, settle_steps = time.perf_counter(), int(round(cfg.run.settle_time / dt))
    if settle_steps:  # relaxed start: damped steps with the same compiled chunk, then t = 0
        p_settle = params._replace(damping=jnp.asarray(cfg.run.settle_damping, params.damping.dtype))
        while int(state.step) < settle_steps:
            new_state, obs = fn(state, p_settle, consts, jnp.int32(settle_steps))
            obs = Observables(*(np.asarray(o)[: settle_steps - int(state.step)] for o in obs))
            if obs.overflow.any():
                st, state, fn, c_s = _regrow(st, state, consts, params, obs, chunk_len)
                compile_s += c_s
                continue
            state = new_state
            if bool(np.asarray(failed(obs)).any()):
                break
        state = state._replace(t=jnp.zeros_like(state.t), step=jnp.int32(0))
    settle_s = time.perf_counter() - settle_s
    bar = Progress(cfg.run.end_time, cfg.run.progress if progress is None else progress)
    stats = dict(cg_sum=0, cg_max=0, cfl=0.0, res=0.0, raw_peak=np.full(len(names), -np.inf), escaped=0,
                 steps=0, speed=0.0, realloc=0)
    series_peak = np.full(len(names), -np.inf)
    status, message = "ok", "finished"
    run_s = 0.0
    step0 = 0
    while step0 < n_total:
        t_chunk = time.perf_counter()
        new_state, obs = fn(state, params, consts, jnp.int32(n_total))
        obs = jax.device_get(obs)
        run_s += time.perf_counter() - t_chunk
        n_valid = min(chunk_len, n_total - step0)
        obs = Observables(*(np.asarray(a)[:n_valid] for a in obs))
        if obs.overflow.any():  # re-allocate the neighbour list with more room and redo the chunk
            st, state, fn, c_s = _regrow(st, state, consts, params, obs, chunk_len)
            compile_s += c_s
            stats["realloc"] += 1
            continue
        bad = np.asarray(failed(obs))
        n_ok = int(np.argmax(bad)) if bad.any() else n_valid
        n_rows = n_ok // m if bad.any() else math.ceil(n_valid / m)
        rows = []
        for k in range(n_rows):
            sl = slice(k * m, min((k + 1) * m, n_ok))
            t_mid = (step0 + (sl.start + sl.stop) / 2) * dt
            pr = obs.probes[sl].mean(axis=0)
            series_peak = np.maximum(series_peak, pr) if len(names) else series_peak
            rows.append([t_mid, *pr, obs.front_x[sl].mean(), *obs.gauges[sl].mean(axis=0)])
        writer.rows(rows)
        good = slice(0, n_ok)
        if n_ok:
            stats["cg_sum"] += int(obs.cg_iters[good].sum())
            stats["cg_max"] = max(stats["cg_max"], int(obs.cg_iters[good].max()))
            stats["cfl"] = max(stats["cfl"], float(obs.cfl[good].max()))
            stats["res"] = max(stats["res"], float(obs.cg_residual[good].max()))
            stats["escaped"] = max(stats["escaped"], int(obs.escaped[good].max()))
            stats["speed"] = float(obs.max_speed[n_ok - 1])
            if len(names):
                stats["raw_peak"] = np.maximum(stats["raw_peak"], obs.probes[good].max(axis=0))
        stats["steps"] += n_ok
        if bad.any():
            i = n_ok
            o_i = {f: np.asarray(getattr(obs, f))[i] for f in Observables._fields}
            kind = next(k for k in ("nan", "escaped", "cg_fail", "cfl_fail") if (o_i[k] > 0 if k == "escaped" else o_i[k]))
            status, message = "unstable", _failure_message(kind, step0 + i + 1, (step0 + i + 1) * dt, o_i, st)
            break
        state = new_state
        step0 += n_valid
        bar.update(step0 * dt, step0 / max(run_s, 1e-9))
    bar.close()
    writer.close()
    steps = stats["steps"]
    summary = {
        "status": status,
        "message": message,
        "peaks": {n: float(v) for n, v in zip(names, series_peak)},
        "peaks_raw": {n: float(v) for n, v in zip(names, stats["raw_peak"])},
        "peak_filter": f"mean over each output interval of {m} steps ({m * dt:g} s); raw = per-step maximum",
        "escaped_particles": stats["escaped"],
        "particles": counts,
        "steps": steps,
        "simulated_time": steps * dt,
        "wall_time_s": time.perf_counter() - wall0,
        "compile_time_s": compile_s,
        "settle": {"time_s": cfg.run.settle_time, "steps": settle_steps, "wall_time_s": settle_s},
        "run_time_s": run_s,
        "particle_steps_per_s": n_active * steps / run_s if run_s > 0 else 0.0,
        "cg_iterations": {"mean": stats["cg_sum"] / steps if steps else 0.0, "max": stats["cg_max"]},
        "worst_cfl": stats["cfl"],
        "worst_residual": stats["res"],
        "final_max_speed": stats["speed"],
        "neighbor_reallocations": stats["realloc"],
        "neighbor_capacity": st.spec.capacity,
        "precision": cfg.solver.precision,
    }
    io.write_json_atomic(os.path.join(out_dir, "summary.json"), summary)
    return summary
