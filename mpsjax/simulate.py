"""From a validated Config to a finished run: the Static/Params split, the compiled chunk
(``lax.scan`` of the step), and the host loop that checks, re-allocates, writes and reports.

The one place that decides what is static and what is traced is :func:`split`:

* Static (recompile when they change): ``dim``, ``l0`` and every tank/fluid-block size (they set
  the particle count), wall layers, radii, ``solver.dt``, the solver's discrete choices
  (gradient form, correction, clamping, collision, surface tests, CG tolerance and cap,
  precision), the neighbour capacity, probe averaging options.
* Params (traced leaves, sweepable and differentiable): ``fluid.density``, ``fluid.viscosity``,
  ``fluid.gravity``, ``solver.gamma``, ``solver.compressibility``, and the motion's amplitudes,
  frequency, phases, ramp time, duration and centre (``motion.*`` but ``kind``, which is static:
  ``Static.moving``), and each baffle's ``x_start``, ``length`` and ``height`` (the plate's
  particle count, from the config's length and thickness, is static; :mod:`mpsjax.baffles`).
  :data:`TRACED` maps each traced config key to its leaf.  The neighbour grid covers the tank at any roll angle (it does not depend on
  the traced amplitude) and at the configured sway amplitude.
"""
from __future__ import annotations

import copy
import functools
import itertools
import math
import os
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import baffles as baffles_mod, io, motion as motion_mod, neighbors, probes, scene as scene_mod
from .config import Config, ConfigError, motion_center, to_toml
from .step import Consts, Observables, Params, State, Static, failed, make_step, resolve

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
        probe_radius=cfg.probe.radius * l0, probe_particles=cfg.probe.particles, cfl_max=s.cfl_max, speed_max=speed_bound(cfg, sc),
        moving=cfg.motion.kind != "none", laplacian_empty=s.laplacian_empty,
        cg_warm_start=s.cg_warm_start, cg_preconditioner=s.cg_preconditioner,
        baffle_windows=tuple(scene_mod.hidden_window(b.length, b.thickness, l0) for b in cfg.baffles))


def motion_params(cfg: Config, dtype=jnp.float64) -> motion_mod.MotionParams:
    """Traced motion parameters of a config (angles in rad; amplitudes of absent parts 0)."""
    m = cfg.motion
    roll = math.radians(m.roll_amplitude) if m.kind in ("roll", "roll_sway") else 0.0
    sway = m.sway_amplitude if m.kind in ("sway", "roll_sway") else 0.0
    vals = (roll, sway, m.frequency, math.radians(m.roll_phase), math.radians(m.sway_phase), m.ramp_time, m.duration)
    return motion_mod.MotionParams(*(jnp.asarray(v, dtype) for v in vals), jnp.asarray(motion_center(cfg), dtype))


# config key -> (path of its leaf in Params, factor from the config's unit to the leaf's)
TRACED = {
    "fluid.density": (("density",), 1.0),
    "fluid.viscosity": (("viscosity",), 1.0),
    "fluid.gravity": (("gravity",), 1.0),
    "solver.gamma": (("gamma",), 1.0),
    "solver.compressibility": (("compressibility",), 1.0),
    "motion.roll_amplitude": (("motion", "roll"), math.pi / 180),
    "motion.sway_amplitude": (("motion", "sway"), 1.0),
    "motion.frequency": (("motion", "omega"), 1.0),
    "motion.roll_phase": (("motion", "roll_phase"), math.pi / 180),
    "motion.sway_phase": (("motion", "sway_phase"), math.pi / 180),
    "motion.ramp_time": (("motion", "ramp_time"), 1.0),
    "motion.duration": (("motion", "duration"), 1.0),
    "baffles.N.x_start": (("baffles", "x_start"), 1.0),
    "baffles.N.length": (("baffles", "length"), 1.0),
    "baffles.N.height": (("baffles", "height"), 1.0),
}


def traced_key(cfg: Config, key: str) -> tuple[tuple, int | None, float]:
    """(leaf path in Params, baffle index or None, unit factor) of a traced config key, e.g.
    ``baffles.0.height``; ConfigError naming the key when it is static (it changes array shapes
    or control flow: only the keys of :data:`TRACED` may be swept or differentiated) or has no
    effect in this config (a motion amplitude of a motion kind that lacks it, a missing baffle)."""
    parts = key.split(".")
    index = None
    if len(parts) == 3 and parts[0] == "baffles":
        if not parts[1].isdigit() or int(parts[1]) >= len(cfg.baffles):
            raise ConfigError(key, parts[1], f"baffle index must be in [0, {len(cfg.baffles) - 1}] "
                                             f"(the config has {len(cfg.baffles)} [[baffles]])")
        index, pattern = int(parts[1]), f"baffles.N.{parts[2]}"
    else:
        pattern = key
    if pattern not in TRACED:
        raise ConfigError("--param", key, "must be a traced parameter (this key changes array shapes or compiled "
                                          "control flow): " + ", ".join(TRACED))
    m = cfg.motion.kind
    needs = {"motion.roll_amplitude": ("roll", "roll_sway"), "motion.roll_phase": ("roll", "roll_sway"),
             "motion.sway_amplitude": ("sway", "roll_sway"), "motion.sway_phase": ("sway", "roll_sway")}
    if key.startswith("motion.") and (m == "none" or m not in needs.get(key, (m,))):
        raise ConfigError("motion.kind", m, f"must be one of {needs.get(key, ('roll', 'sway', 'roll_sway'))} "
                                            f"for {key} to have an effect")
    path, factor = TRACED[pattern]
    return path, index, factor


def with_param(params: Params, cfg: Config, key: str, value) -> Params:
    """params with the leaf of traced config key ``key`` set to ``value`` (in the config's unit:
    degrees for angles; may be a tracer, so that vmap/jvp/grad act through it)."""
    path, index, factor = traced_key(cfg, key)
    value = jnp.asarray(value) * factor

    def put(obj, path_):
        leaf = getattr(obj, path_[0])
        if len(path_) > 1:
            return obj._replace(**{path_[0]: put(leaf, path_[1:])})
        new = leaf.at[index].set(value.astype(leaf.dtype)) if index is not None else value.astype(leaf.dtype)
        return obj._replace(**{path_[0]: new})

    return put(params, path)


def get_param(params: Params, cfg: Config, key: str):
    """The value of traced key ``key`` in params, in the config's unit."""
    path, index, factor = traced_key(cfg, key)
    leaf = params
    for p_ in path:
        leaf = getattr(leaf, p_)
    return (leaf[index] if index is not None else leaf) / factor


def speed_bound(cfg: Config, sc: scene_mod.Scene | None = None) -> float:
    """The largest fluid speed a step may reach, m/s: solver.speed_max, or (0, the default) three
    times the free-fall speed over the tank height, 3 sqrt(2 g H), plus the walls' largest speed (roll
    amplitude x frequency x the farthest tank corner's distance from the roll centre, plus sway
    amplitude x frequency).  Water in a tank gets its speed from falling and from the walls; a
    run-away of the pressure solution passes this bound while CFL, containment and CG look fine
    (the factor 3 leaves room for jets: the dam break's fastest particle reaches 4.1 m/s, 1.4 times
    sqrt(2 g H) of its 0.438 m tank). sc: the built scene, for its extent; without it the extent
    comes from the config alone (:func:`mpsjax.scene.extent_of`, the same numbers)."""
    if cfg.solver.speed_max > 0:
        return float(cfg.solver.speed_max)
    extent = scene_mod.extent_of(cfg) if sc is None else sc.extent
    height = float(extent[-1])
    v = 3.0 * math.sqrt(2.0 * cfg.fluid.gravity * height)
    m = cfg.motion
    if m.kind != "none":
        c = np.asarray(motion_center(cfg), float)
        corners = np.array(list(itertools.product(*[(0.0, float(e)) for e in extent])))
        r = float(np.max(np.linalg.norm(corners - c, axis=1)))
        roll = math.radians(m.roll_amplitude) if m.kind in ("roll", "roll_sway") else 0.0
        sway = m.sway_amplitude if m.kind in ("sway", "roll_sway") else 0.0
        v += (roll * r + sway) * m.frequency
    return v


def grid_bounds(cfg: Config, sc: scene_mod.Scene):
    """(lo, hi) (D,), m: the box the neighbour grid covers: the scene's box, widened to hold the
    tank rolled to any angle about its centre and swayed by the configured amplitude."""
    m = cfg.motion
    if m.kind == "none":
        return sc.grid_lo, sc.grid_hi
    rolls = m.kind in ("roll", "roll_sway")
    sway = m.sway_amplitude if m.kind in ("sway", "roll_sway") else 0.0
    return motion_mod.reach((sc.grid_lo, sc.grid_hi), motion_center(cfg), math.pi if rolls else 0.0, sway)


def split(cfg: Config, sc: scene_mod.Scene | None = None, spec: neighbors.NeighborSpec | None = None):
    """(Static, Params, Consts) of a config; builds the scene and sizes the neighbour list if not given."""
    sc = sc if sc is not None else scene_mod.build(cfg)
    dt = jnp.float64 if cfg.solver.precision == "float64" else jnp.float32
    active = sc.kind != scene_mod.INACTIVE
    if spec is None:
        lo, hi = grid_bounds(cfg, sc)
        spec = neighbors.allocate(sc.pos, active, (cfg.solver.re_lap + cfg.solver.neighbor_skin) * cfg.l0, lo, hi,
                                  short_cutoff=cfg.solver.re_nd * cfg.l0)
    st = _static(cfg, sc, spec)
    params = params_of(cfg)
    q = probes.sampling_points(cfg, sc.extent)
    consts = Consts(jnp.asarray(sc.kind), jnp.asarray(sc.body), jnp.asarray(sc.pos, dt),
                    jnp.asarray(q, dt), jnp.asarray([g.x for g in cfg.gauges], dt),
                    jnp.asarray(sc.kind_base), jnp.asarray(sc.plate), jnp.asarray(sc.plate_u, dt),
                    jnp.asarray(sc.plate_dz, dt), jnp.asarray(scene_mod.face_areas(sc, cfg.l0), dt))
    return st, params, consts, sc


def params_of(cfg: Config) -> Params:
    """The traced parameters of a config (no scene is built): fluid properties, gamma,
    compressibility, motion and baffle placement, in the config's precision."""
    dt = jnp.float64 if cfg.solver.precision == "float64" else jnp.float32
    f = cfg.fluid
    return Params(*(jnp.asarray(v, dt) for v in (f.density, f.viscosity, f.gravity, cfg.solver.gamma,
                                                cfg.solver.compressibility, 0.0)), motion_params(cfg, dt),
                  baffles_mod.params_of(cfg, dt))


def init_state(st: Static, consts: Consts, params: Params | None = None, t0: float = 0.0) -> State:
    """Particles at their lattice sites carried by the tank's pose at t = 0 (identity unless a
    phase tilts it), fluid at rest, zero pressure, time t0 (< 0: a relaxed start runs first)."""
    if params is not None:
        consts = resolve(consts, params, st)
    pos = consts.rest
    if st.moving and params is not None:
        pos = motion_mod.pose(pos, jnp.zeros((), pos.dtype), params.motion)
    nbr = neighbors.build(st.spec, pos, consts.kind != scene_mod.INACTIVE)
    z = jnp.asarray(t0, pos.dtype)
    return State(pos, jnp.zeros_like(pos), jnp.zeros(pos.shape[0], pos.dtype), z, jnp.int32(0), nbr)


def prepare(cfg: Config) -> Prepared:
    """Scene, split and initial state of a config."""
    st, params, consts, sc = split(cfg)
    t0 = -int(round(cfg.run.settle_time / cfg.solver.dt)) * cfg.solver.dt
    return Prepared(cfg, sc, st, params, consts, init_state(st, consts, params, t0))


def step_counts(cfg: Config) -> tuple[int, int, int, int]:
    """(n_total, settle, m, chunk_len): steps to run.end_time, steps of the relaxed start, steps per
    output interval, and steps per compiled chunk (run.chunk_steps or about 100, a multiple of m)."""
    dt = cfg.solver.dt
    n_total = int(round(cfg.run.end_time / dt))
    settle = int(round(cfg.run.settle_time / dt))
    m = max(1, int(round(cfg.run.output_interval / dt)))
    chunk_len = cfg.run.chunk_steps or m * math.ceil(100 / m)
    return n_total, settle, m, m * math.ceil(chunk_len / m)


def make_chunk(st: Static, length: int, remat: bool = False):
    """``chunk(state, params, consts, n_total) -> (state, Observables stacked (length, ...))``: a
    ``lax.scan`` of ``length`` steps; steps numbered n_total and beyond are skipped (state unchanged,
    their observables are not to be read).  Pure; jit it (``compiled_chunk`` does, with caching).
    remat: wrap each step in ``jax.checkpoint`` (reverse mode keeps one state per step, not the
    step's intermediates; :mod:`mpsjax.gradients`)."""
    step = make_step(st)
    if remat:
        step = jax.checkpoint(step)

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


def _step_obs(obs: Observables, i: int) -> dict:
    """One step's observables from a chunk's stacked ones, as {field: host value}."""
    return {f: np.asarray(getattr(obs, f))[i] for f in Observables._fields}


def _failure_kind(obs_i: dict) -> str:
    """The first failure flag set in one step's observables (as host values)."""
    return next(k for k in ("nan", "escaped", "cg_fail", "cfl_fail", "speed_fail") if (obs_i[k] > 0 if k == "escaped" else obs_i[k]))


def _failure_message(kind: str, step: int, t: float, obs_i: dict, st: Static) -> str:
    what = {
        "nan": "NaN/Inf in positions or pressure",
        "escaped": f"{obs_i['escaped']} fluid particle(s) beyond a wall face (first: particle {obs_i['bad_index']} "
                   f"at {np.round(obs_i['bad_pos'], 4).tolist()} m)",
        "cg_fail": f"CG did not converge in {st.cg_max_iter} iterations (residual {obs_i['cg_residual']:.2e})",
        "cfl_fail": f"CFL {obs_i['cfl']:.3f} above solver.cfl_max = {st.cfl_max:g}",
        "speed_fail": f"largest fluid speed {obs_i['max_speed']:.3g} m/s above the bound {st.speed_max:.3g} m/s "
                      "(solver.speed_max; 0 = 3 sqrt(2 g H) + the walls' speed): the pressure solution ran away",
    }[kind]
    hint = {"nan": "a smaller solver.dt or a finer l0", "escaped": "a smaller solver.dt or the collision model",
            "cg_fail": "a larger solver.cg_max_iter, solver.compressibility > 0 (closed pockets) or a smaller dt",
            "cfl_fail": "a smaller solver.dt",
            "speed_fail": "another solver.gradient form (experiments/README.md, stability map), a smaller dt or a finer l0"}[kind]
    return f"unstable at step {step} (t = {t:.4f} s): {what}; try {hint}"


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


def _write_snapshot(snaps, state: State, consts: Consts, t: float) -> None:
    pos, vel, p = (np.asarray(a) for a in jax.device_get((state.pos, state.vel, state.p)))
    snaps.write(t, pos, vel, p, np.asarray(consts.kind))


def _regrow(st: Static, state: State, consts: Consts, params: Params, obs: Observables, chunk_len: int):
    """Neighbour overflow in a chunk: a larger spec, the state's list rebuilt with it, and the chunk
    compiled for it. Returns (static, state, compiled chunk, compile seconds)."""
    spec = neighbors.grow(st.spec, neighbors.NeighborList(None, obs.nbr_max, obs.cell_max, None), short_max=obs.short_max)
    st = st._replace(spec=spec)
    state = state._replace(nbr=neighbors.build(spec, state.pos, consts.kind != scene_mod.INACTIVE))
    fn, c_s = compiled_chunk(st, chunk_len, state, params, consts)
    return st, state, fn, c_s


def _note(text: str) -> None:
    sys.stderr.write(f"mpsjax: {text}\n")
    sys.stderr.flush()


def memory_estimate(n: int, k: int, d: int, itemsize: int, spec: neighbors.NeighborSpec | None = None) -> int:
    """Bytes of a step's working set with n particle slots, neighbour capacity k, dimension d and
    itemsize-byte floats, counted generously: the state (positions, velocities, pressure, the
    (n, k) neighbour list; twice, as the scan's carry in and out), the constants, ~20 (n, k) and
    ~4 (n, k, d) pair arrays the step materialises (kernel weights, distances, offsets, gradient
    and Laplacian terms), ~30 (n, d) per-particle arrays (CG vectors, temporaries) and the cell grid."""
    nk = n * k
    state = 2 * (2 * n * d * itemsize + n * itemsize + nk * 4 + n * 4)
    consts = 2 * n * 4 + n * d * itemsize
    pairs = 20 * nk * itemsize + 4 * nk * d * itemsize + 2 * nk * 4
    particles = 30 * n * d * itemsize
    grid = 2 * 4 * math.prod(spec.n_cells) * spec.cell_capacity if spec is not None else 0
    return int(state + consts + pairs + particles + grid)


def available_memory(limit_gb: float = 0.0) -> tuple[int | None, str]:
    """(bytes, where from) a run may use: ``limit_gb`` GB when > 0; else the free memory of JAX's
    first device when it reports one (GPU: bytes_limit - bytes_in_use); else the host's
    MemAvailable (/proc/meminfo) or available physical pages; (None, ...) when nothing is known."""
    if limit_gb > 0:
        return int(limit_gb * 1e9), "run.memory_limit"
    try:
        ms = jax.devices()[0].memory_stats()
    except Exception:  # some backends do not implement it
        ms = None
    if ms and "bytes_limit" in ms:
        return int(ms["bytes_limit"]) - int(ms.get("bytes_in_use", 0)), f"free memory of {jax.devices()[0].device_kind}"
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "host MemAvailable"
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "host available pages"
    except (ValueError, OSError, AttributeError):
        return None, "unknown"


def _check_memory(cfg: Config, st: Static, consts: Consts) -> tuple[int, int | None]:
    """(estimate, available) bytes; ConfigError (exit code 2) when the estimate does not fit."""
    n, d = consts.rest.shape
    itemsize = np.dtype(consts.rest.dtype).itemsize
    est = memory_estimate(n, st.spec.capacity, d, itemsize, st.spec)
    avail, source = available_memory(cfg.run.memory_limit)
    if avail is not None and est > avail:
        key, val = ("run.memory_limit", cfg.run.memory_limit) if cfg.run.memory_limit > 0 else ("l0", cfg.l0)
        raise ConfigError(key, val, f"{n} particles x neighbour capacity {st.spec.capacity} ({d}-D, {cfg.solver.precision}) "
                                    f"need an estimated {est} bytes ({est / 1e9:.3g} GB) but {avail} bytes ({avail / 1e9:.3g} GB) "
                                    f"are available ({source}); use a coarser l0, a smaller scene, float32, or set run.memory_limit")
    return est, avail


def _write_failure(path: str, state: State, consts: Consts, bad_index: int, t: float) -> None:
    """The state at the last good chunk boundary as a .vtp (active particles): velocity, pressure,
    kind, flagged (int8, 1 at the failing step's first offending particle) and index (the
    particle's index in the simulation's arrays)."""
    pos, vel, p = (np.asarray(a) for a in jax.device_get((state.pos, state.vel, state.p)))
    kind = np.asarray(consts.kind)
    flagged = np.zeros(kind.shape[0], np.int8)
    if 0 <= bad_index < kind.shape[0]:
        flagged[bad_index] = 1
    keep = kind != scene_mod.INACTIVE
    io.write_vtp(path, pos[keep], {"velocity": vel[keep], "pressure": p[keep], "kind": kind[keep].astype(np.int8),
                                   "flagged": flagged[keep], "index": np.nonzero(keep)[0].astype(np.int32)}, time=t)


def run(cfg: Config, out_dir: str, progress: bool | None = None, resume: bool = False) -> dict:
    """Run a config to run.end_time, writing DIR/series.csv, DIR/summary.json, DIR/config.toml and
    checkpoints in DIR/checkpoints (see :mod:`mpsjax.checkpoint`).

    Returns the summary dict. Stops early (status 'unstable') at the first failed step and keeps
    everything written up to the last complete output interval before it; the state at the start
    of the failing chunk (the last good one) goes to DIR/failure.vtp and to a checkpoint.

    resume: continue from DIR's latest checkpoint (DIR/config.toml must be ``cfg``, else
    ConfigError): series.csv is cut back to the rows written at the checkpoint, snapshots after
    it are dropped from the index, the relaxed start is skipped.  With no checkpoint the run
    starts from scratch (and says so on stderr).  Without ``resume`` old checkpoints are removed.
    Raises ConfigError before compiling when the estimated memory does not fit (run.memory_limit).
    """
    from . import checkpoint as ckpt

    wall0 = time.perf_counter()
    dt = cfg.solver.dt
    n_total, settle_steps, m, chunk_len = step_counts(cfg)
    names = [p.name for p in cfg.probes]
    gnames = [g.name for g in cfg.gauges]
    columns = ["time", *names, "front_x", *gnames, "max_speed", "cg_iters", "n_surface"]
    series_path = os.path.join(out_dir, "series.csv")
    failure_path = os.path.join(out_dir, "failure.vtp")

    meta, ck_step = None, None
    if resume:
        ck_step = ckpt.latest(out_dir)
        if ck_step is None:
            _note(f"--resume: no checkpoint in {ckpt.directory(out_dir)}; starting from scratch")
        else:
            meta = ckpt.read_meta(out_dir, ck_step)
            ckpt.check_config(out_dir, cfg, meta)
            if (meta["n_total"], meta["m"], meta["chunk_len"]) != (n_total, m, chunk_len):
                raise ConfigError("--resume", out_dir, f"checkpoint {ck_step} was written with {meta['n_total']} steps, "
                                                       f"m = {meta['m']}, chunk {meta['chunk_len']}: not this config's")
    st, params, consts, sc = split(cfg, spec=ckpt.spec_from_json(meta["spec"]) if meta else None)
    mem_est, mem_avail = _check_memory(cfg, st, consts)  # before anything is compiled or written
    changed = ckpt.changed_thresholds(out_dir, cfg) if meta is not None else []
    if changed:  # a failure threshold changed (ckpt.THRESHOLDS): config.toml is what the rest runs with
        _note(f"--resume: {', '.join(changed)} as given now; the run up to step {meta['step0']} is unchanged "
              "(a failure threshold stops a run, it does not change it)")
    if meta is not None and open(os.path.join(out_dir, "config.toml")).read() != to_toml(cfg):
        io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
    if meta is None:
        os.makedirs(out_dir, exist_ok=True)
        io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
        ckpt.clear(out_dir)
        if os.path.exists(failure_path):
            os.remove(failure_path)
    counts = sc.counts()
    n_active = counts["fluid"] + counts["wall"] + counts["dummy"]
    snap_steps = snapshot_steps(cfg, n_total, m)
    if meta is None:
        state = init_state(st, consts, params, -settle_steps * dt)
    else:
        like = jax.eval_shape(lambda c, p: init_state(st, c, p), consts, params)
        state = ckpt.restore(out_dir, ck_step, like)

    fn, compile_s = compiled_chunk(st, chunk_len, state, params, consts)
    settle_msg = None
    if meta is None:
        writer = io.SeriesWriter(series_path, columns)
        settle_s = time.perf_counter()
        if settle_steps:  # relaxed start: damped steps with the same compiled chunk, then t = 0
            p_settle = params._replace(damping=jnp.asarray(cfg.run.settle_damping, params.damping.dtype))
            while int(state.step) < settle_steps:
                new_state, obs = fn(state, p_settle, consts, jnp.int32(settle_steps))
                obs = Observables(*(np.asarray(o)[: settle_steps - int(state.step)] for o in obs))
                if obs.overflow.any():
                    st, state, fn, c_s = _regrow(st, state, consts, params, obs, chunk_len)
                    compile_s += c_s
                    continue
                bad_s = np.asarray(failed(obs))
                if bad_s.any():  # the relaxed start itself went unstable: stop, say so
                    i = int(np.argmax(bad_s))
                    o_i = _step_obs(obs, i)
                    kind = _failure_kind(o_i)
                    k_s = int(state.step) + i + 1
                    settle_msg = ("during the relaxed start (run.settle_time), " +
                                  _failure_message(kind, k_s, (k_s - settle_steps) * dt, o_i, st) +
                                  f"; the state before it is in {failure_path}")
                    _write_failure(failure_path, state, consts, int(o_i["bad_index"]), float(state.t))
                    break
                state = new_state
            state = state._replace(t=jnp.zeros_like(state.t), step=jnp.int32(0))
        settle_s = time.perf_counter() - settle_s
        stats = dict(cg_sum=0, cg_max=0, cfl=0.0, res=0.0, raw_peak=np.full(len(names), -np.inf), escaped=0,
                     steps=0, speed=0.0, realloc=0, noise_sq=np.zeros(len(names)), noise_n=0)
        series_peak = np.full(len(names), -np.inf)
        run_s, wall_before, ck_s = 0.0, 0.0, 0.0
        step0, rows_written = 0, 0
        snaps = io.SnapshotWriter(out_dir, cfg.dim) if snap_steps else None
        if snaps is not None and snap_steps[0] == 0:
            _write_snapshot(snaps, state, consts, 0.0)
    else:
        writer = ckpt.resume_series(series_path, columns, meta["rows"])
        stats = ckpt.stats_from_json(meta["stats"])
        series_peak = np.asarray(meta["series_peak"], dtype=np.float64)
        run_s, wall_before, ck_s = meta["run_time_s"], meta["wall_time_s"], meta["checkpoint_time_s"]
        compile_s += meta["compile_time_s"]
        settle_s = meta["settle_wall_time_s"]
        step0, rows_written = int(meta["step0"]), int(meta["rows"])
        # snapshots at or before the checkpoint stay (one at its very step was written before it)
        snaps = io.SnapshotWriter.resume(out_dir, cfg.dim, before=(step0 + 0.5) * dt) if snap_steps else None
        kept = [[t, os.path.relpath(f, out_dir)] for t, f in snaps.files] if snaps is not None else []
        if kept != meta["snapshots"]:
            _note(f"--resume: snapshots.pvd lists {len(kept)} snapshot(s) up to the checkpoint, the checkpoint "
                  f"{len(meta['snapshots'])}; continuing with the index on disk")
        _note(f"resuming from checkpoint step {step0} (t = {step0 * dt:.4f} s, {rows_written} series rows)")

    mgr = ckpt.Manager(out_dir, cfg.run.checkpoint_keep) if cfg.run.checkpoint_keep > 0 else None
    ck_every = int(round(cfg.run.checkpoint_every / dt)) if cfg.run.checkpoint_every > 0 else 100 * m
    ck_every = max(1, ck_every)
    next_ck = (step0 // ck_every + 1) * ck_every
    last_ck, last_ck_wall = ck_step, time.perf_counter()

    def save_checkpoint(state_, step0_, rows_, stats_, peak_):
        nonlocal ck_s, last_ck, last_ck_wall
        t0_ = time.perf_counter()
        mgr.save(step0_, state_, {
            "format": ckpt.FORMAT, "step0": step0_, "time": step0_ * dt, "rows": rows_,
            "stats": ckpt.stats_to_json(stats_), "series_peak": [float(x) for x in peak_],
            "snapshots": [[t, os.path.relpath(f, out_dir)] for t, f in snaps.files] if snaps is not None else [],
            "spec": ckpt.spec_to_json(st.spec), "config": to_toml(cfg),
            "n_total": n_total, "m": m, "chunk_len": chunk_len,
            "run_time_s": run_s, "compile_time_s": compile_s, "checkpoint_time_s": ck_s,
            "wall_time_s": wall_before + time.perf_counter() - wall0, "settle_wall_time_s": settle_s})
        ck_s += time.perf_counter() - t0_
        last_ck, last_ck_wall = step0_, time.perf_counter()

    bar = Progress(cfg.run.end_time, cfg.run.progress if progress is None else progress)
    chunk_times = []  # s/step of each full chunk run in this session (for the spread)
    status, message, failure_file = "ok", "finished", None
    if settle_msg is not None:
        status, message, failure_file = "unstable", settle_msg, os.path.basename(failure_path)
    while step0 < n_total and settle_msg is None:
        stop = next((k for k in snap_steps if k > step0), n_total)
        t_chunk = time.perf_counter()
        new_state, obs = fn(state, params, consts, jnp.int32(stop))
        obs = jax.device_get(obs)
        t_chunk = time.perf_counter() - t_chunk
        run_s += t_chunk
        n_valid = min(chunk_len, stop - step0)
        obs = Observables(*(np.asarray(a)[:n_valid] for a in obs))
        if obs.overflow.any():  # re-allocate the neighbour list with more room and redo the chunk
            st, state, fn, c_s = _regrow(st, state, consts, params, obs, chunk_len)
            compile_s += c_s
            stats["realloc"] += 1
            continue
        if n_valid == chunk_len:
            chunk_times.append(t_chunk / n_valid)
        before = (rows_written, copy.deepcopy(stats), series_peak.copy())  # at this chunk boundary
        bad = np.asarray(failed(obs))
        n_ok = int(np.argmax(bad)) if bad.any() else n_valid
        n_rows = n_ok // m if bad.any() else math.ceil(n_valid / m)
        rows = []
        for k in range(n_rows):
            sl = slice(k * m, min((k + 1) * m, n_ok))
            t_mid = (step0 + (sl.start + sl.stop) / 2) * dt
            pr = obs.probes[sl].mean(axis=0)
            if len(names) and t_mid >= cfg.run.peak_after:
                series_peak = np.maximum(series_peak, pr)
                stats["noise_sq"] += ((obs.probes[sl] - pr) ** 2).sum(axis=0)
                stats["noise_n"] += sl.stop - sl.start
            rows.append([t_mid, *pr, obs.front_x[sl].mean(), *obs.gauges[sl].mean(axis=0),
                         obs.max_speed[sl].max(), obs.cg_iters[sl].mean(), obs.n_surface[sl].mean()])
        writer.rows(rows)
        rows_written += len(rows)
        good = slice(0, n_ok)
        if n_ok:
            stats["cg_sum"] += int(obs.cg_iters[good].sum())
            stats["cg_max"] = max(stats["cg_max"], int(obs.cg_iters[good].max()))
            stats["cfl"] = max(stats["cfl"], float(obs.cfl[good].max()))
            stats["res"] = max(stats["res"], float(obs.cg_residual[good].max()))
            stats["escaped"] = max(stats["escaped"], int(obs.escaped[good].max()))
            stats["speed"] = float(obs.max_speed[n_ok - 1])
            t_steps = (step0 + 1 + np.arange(n_ok)) * dt
            late = t_steps >= cfg.run.peak_after
            if len(names) and late.any():
                stats["raw_peak"] = np.maximum(stats["raw_peak"], obs.probes[good][late].max(axis=0))
        stats["steps"] += n_ok
        if bad.any():
            i = n_ok
            o_i = _step_obs(obs, i)
            kind = _failure_kind(o_i)
            status, message = "unstable", _failure_message(kind, step0 + i + 1, (step0 + i + 1) * dt, o_i, st)
            bad_index = int(o_i["bad_index"])
            _write_failure(failure_path, state, consts, bad_index, step0 * dt)
            failure_file = os.path.basename(failure_path)
            message += (f"; the last good state (step {step0}, t = {step0 * dt:.4f} s, the start of the failing chunk) is in "
                        f"{failure_path}" + (f", particle {bad_index} flagged" if bad_index >= 0 else ""))
            if mgr is not None:
                if last_ck is None or last_ck < step0:
                    save_checkpoint(state, step0, *before)
                message += f"; checkpoint at step {last_ck} kept"
            break
        state = new_state
        step0 += n_valid
        if snaps is not None and step0 in snap_steps:
            _write_snapshot(snaps, state, consts, step0 * dt)
        if mgr is not None and step0 < n_total and (
                step0 >= next_ck or (cfg.run.checkpoint_wall > 0 and time.perf_counter() - last_ck_wall >= cfg.run.checkpoint_wall)):
            save_checkpoint(state, step0, rows_written, stats, series_peak)
            next_ck = (step0 // ck_every + 1) * ck_every
        bar.update(step0 * dt, step0 / max(run_s, 1e-9))
    if status == "ok" and mgr is not None and last_ck != step0:
        save_checkpoint(state, step0, rows_written, stats, series_peak)
    bar.close()
    writer.close()
    ck_steps = mgr.steps() if mgr is not None else []
    if mgr is not None:
        mgr.close()
    steps = stats["steps"]
    summary = {
        "status": status,
        "message": message,
        "peaks": {n: float(v) for n, v in zip(names, series_peak)},
        "peaks_raw": {n: float(v) for n, v in zip(names, stats["raw_peak"])},
        "peak_filter": f"mean over each output interval of {m} steps ({m * dt:g} s); raw = per-step maximum",
        "peak_after_s": cfg.run.peak_after,
        "probe_noise_rms": {n: float(np.sqrt(v / max(stats["noise_n"], 1))) for n, v in zip(names, stats["noise_sq"])},
        "probe_noise_note": "rms of the per-step probe values about their output-interval mean (step-to-step noise), Pa",
        "snapshots": [os.path.relpath(f, out_dir) for _, f in snaps.files] if snaps is not None else [],
        "escaped_particles": stats["escaped"],
        "particles": counts,
        "steps": steps,
        "simulated_time": steps * dt,
        "wall_time_s": wall_before + time.perf_counter() - wall0,
        "compile_time_s": compile_s,
        "settle": {"time_s": cfg.run.settle_time, "steps": settle_steps, "wall_time_s": settle_s},
        "run_time_s": run_s,
        "particle_steps_per_s": n_active * steps / run_s if run_s > 0 else 0.0,
        "step_time_s": {"median": float(np.median(chunk_times)) if chunk_times else None,
                        "q25": float(np.percentile(chunk_times, 25)) if chunk_times else None,
                        "q75": float(np.percentile(chunk_times, 75)) if chunk_times else None,
                        "chunks": len(chunk_times),
                        "note": f"wall seconds per step of each full {chunk_len}-step chunk run in this session"},
        "cg_iterations": {"mean": stats["cg_sum"] / steps if steps else 0.0, "max": stats["cg_max"]},
        "worst_cfl": stats["cfl"],
        "worst_residual": stats["res"],
        "final_max_speed": stats["speed"],
        "neighbor_reallocations": stats["realloc"],
        "neighbor_capacity": st.spec.capacity,
        "precision": cfg.solver.precision,
        "memory_estimate_bytes": mem_est,
        "memory_available_bytes": mem_avail,
        "failure_snapshot": failure_file,
        "checkpoints": {"dir": ckpt.SUBDIR, "steps": ck_steps, "time_s": ck_s},
        "resumed_from_step": int(meta["step0"]) if meta is not None else None,
    }
    io.write_json_atomic(os.path.join(out_dir, "summary.json"), summary)
    return summary
