"""From a validated Config to what a compiled run needs: the scene, the Static/Params split, the
initial state and the compiled chunk (``lax.scan`` of the step).  Pure functions, no host loop
(that is :mod:`mpsjax.simulate`).

* Static (recompile when they change): ``dim``, ``l0`` and every tank/fluid-block size (they set
  the particle count), wall layers, radii, ``solver.dt``, the solver's discrete choices
  (gradient form, correction, clamping, collision, surface tests, CG tolerance and cap,
  precision), the neighbour capacity, probe averaging options.
* Params (traced leaves, sweepable and differentiable): the keys of :data:`mpsjax.traced.TRACED`
  (fluid properties, gamma, compressibility, the motion's numbers, each baffle's x_start, length
  and height).  The neighbour grid covers the tank at any roll angle (it does not depend on the
  traced amplitude) and at the configured sway amplitude.

:func:`build` gives a :class:`Problem` (config, static, params, consts, scene);
:func:`with_param` / :func:`get_param` set and read a traced key in a Params pytree, so that
``jax.grad(lambda h: f(rollout(problem, with_param(problem.params, "baffles.0.height", h))))``
works (:func:`mpsjax.simulate.rollout`).
"""
from __future__ import annotations

import functools
import itertools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import baffles as baffles_mod, motion as motion_mod, neighbors, probes, result as result_mod, scene as scene_mod
from .config import Config, ConfigError, motion_center
from .regularisers import RegulariserOptions
from .schedule import Schedule
from .step import Checks, Consts, Params, PressureOptions, ProbeOptions, State, Static, TimeStepOptions, make_step, resolve
from .surface import SurfaceOptions
from .traced import leaf


class Problem(NamedTuple):
    """A built scene: cfg (Config), static (Static, hashable), params (Params, the config's traced
    values), consts (Consts, the scene's arrays), scene (the host :class:`mpsjax.scene.Scene`)."""

    cfg: Config
    static: Static
    params: Params
    consts: Consts
    scene: scene_mod.Scene


class Prepared(NamedTuple):
    """Everything a run needs: config, host scene, static config, params, constants, initial state."""

    cfg: Config
    scene: scene_mod.Scene
    static: Static
    params: Params
    consts: Consts
    state: State

def static_of(cfg: Config, sc: scene_mod.Scene, spec: neighbors.NeighborSpec) -> Static:
    """The Static of a config and its built scene, with neighbour spec ``spec``: the one place
    where the config's multiples of l0 become metres for the step."""
    s, l0 = cfg.solver, cfg.l0
    pressure = PressureOptions(
        gradient=s.gradient, gradient_correction=s.gradient_correction, wall_pressure=s.wall_pressure_in_gradient,
        clamp_negative=s.clamp_negative, density_source=s.density_source, laplacian_empty=s.laplacian_empty,
        cg_tol=s.cg_tol, cg_max_iter=s.cg_max_iter, cg_warm_start=s.cg_warm_start, cg_preconditioner=preconditioner(cfg, sc), source=s.source,
        laplacian=s.laplacian, split=s.pressure_split, density_correction=s.density_correction)
    surface = SurfaceOptions(threshold=s.surface_threshold, nd_beta=s.surface_nd_beta, fluid=s.surface_fluid,
                             wall=s.surface_wall, pressure=s.surface_pressure)
    regulariser = RegulariserOptions(
        collision=s.collision, stage=s.collision_stage, model=s.collision_model, distance=s.collision_distance * l0,
        restitution=s.restitution, dpc_lambda=s.dpc_lambda, dpc_p_min=s.dpc_p_min, dpc_distance=s.dpc_distance * l0,
        shifting=s.shifting, shifting_max=s.shifting_max * l0, ds_distance=s.ds_distance * l0,
        shifting_form=s.shifting_form)
    return Static(
        dim=cfg.dim, l0=l0, dt=s.dt, ref=sc.ref, re_nd=s.re_nd * l0, re_lap=s.re_lap * l0, spec=spec, dtype=s.precision,
        extent=tuple(float(e) for e in sc.extent), closed=cfg.tank.closed, moving=cfg.motion.kind != "none",
        pressure=pressure, surface=surface, regulariser=regulariser,
        checks=Checks(cfl_max=s.cfl_max, speed_max=speed_bound(cfg, sc)),
        probe=ProbeOptions(radius=probes.footprint(cfg)[1], particles=cfg.probe.particles),
        baffle_windows=tuple(scene_mod.hidden_window(b.length, b.thickness, l0) for b in cfg.baffles),
        # a fixed step reads none of the control's settings: one Static (one compilation) for any of them
        time_step=TimeStepOptions(control="cfl", cfl_target=s.cfl_target, max_substeps=s.max_substeps,
                                  gamma=s.substep_gamma) if s.dt_control == "cfl" else TimeStepOptions())


MULTIGRID_MIN_PARTICLES = 4000  # solver.cg_preconditioner = 'auto': multigrid from this many active particles


def preconditioner(cfg: Config, sc: scene_mod.Scene) -> str:
    """The CG preconditioner a config gets: solver.cg_preconditioner, or for 'auto' multigrid
    from MULTIGRID_MIN_PARTICLES active particles and Jacobi below (the still-water step at 4,492
    particles: multigrid 29 against Jacobi 35 ms in float64, 17 against 25 in float32;
    experiments/results/bench_speed_hydrostatic.md; smaller scenes were not measured to gain)."""
    pc = cfg.solver.cg_preconditioner
    if pc != "auto":
        return pc
    if cfg.solver.laplacian == "projection":  # matrix-free: no multigrid hierarchy to build
        return "jacobi"
    return "multigrid" if int(np.sum(sc.kind != scene_mod.INACTIVE)) >= MULTIGRID_MIN_PARTICLES else "jacobi"


def motion_params(cfg: Config, dtype=jnp.float64) -> motion_mod.MotionParams:
    """Traced motion parameters of a config (:func:`mpsjax.motion.params_of`, as JAX arrays)."""
    return motion_mod.params_of(cfg, dtype, jnp)


def with_param(params: Params, key: str, value) -> Params:
    """params with the leaf of traced config key ``key`` (e.g. ``baffles.0.height``) set to
    ``value`` in the config's unit (degrees for angles); value may be a tracer, so that
    vmap/jvp/grad act through it.  ConfigError naming the key when it is not traced or names a
    baffle that params do not have."""
    path, index, factor = leaf(key)
    value = jnp.asarray(value) * factor

    def put(obj, path_):
        lf = getattr(obj, path_[0])
        if len(path_) > 1:
            return obj._replace(**{path_[0]: put(lf, path_[1:])})
        if index is not None:
            if index >= lf.shape[-1]:
                raise ConfigError(key, index, f"baffle index must be in [0, {lf.shape[-1] - 1}]")
            new = lf.at[..., index].set(value.astype(lf.dtype))
        else:
            new = jnp.broadcast_to(value.astype(lf.dtype), lf.shape) if lf.ndim else value.astype(lf.dtype)
        return obj._replace(**{path_[0]: new})

    return put(params, path)


def get_param(params: Params, key: str):
    """The value of traced key ``key`` in params, in the config's unit."""
    path, index, factor = leaf(key)
    lf = params
    for p_ in path:
        lf = getattr(lf, p_)
    return (lf[..., index] if index is not None else lf) / factor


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
        v += (m.roll * r + m.sway) * m.frequency
    return v


def grid_bounds(cfg: Config, sc: scene_mod.Scene):
    """(lo, hi) (D,), m: the box the neighbour grid covers: the scene's box, widened to hold the
    tank rolled to any angle about its centre and swayed by the configured amplitude."""
    m = cfg.motion
    if m.kind == "none":
        return sc.grid_lo, sc.grid_hi
    rolls = m.kind in ("roll", "roll_sway")
    return motion_mod.reach((sc.grid_lo, sc.grid_hi), motion_center(cfg), math.pi if rolls else 0.0, m.sway)


def split(cfg: Config, sc: scene_mod.Scene | None = None, spec: neighbors.NeighborSpec | None = None):
    """(Static, Params, Consts, Scene) of a config; builds the scene and sizes the neighbour list if
    not given.  ConfigError for a float64 config while JAX's x64 mode is off (:func:`check_precision`)."""
    check_precision(cfg)
    sc = sc if sc is not None else scene_mod.build(cfg)
    dt = state_dtype(cfg.solver.precision)
    active = sc.kind != scene_mod.INACTIVE
    if spec is None:
        lo, hi = grid_bounds(cfg, sc)
        spec = neighbors.allocate(sc.pos, active, (cfg.solver.re_lap + cfg.solver.neighbor_skin) * cfg.l0, lo, hi,
                                  short_cutoff=cfg.solver.re_nd * cfg.l0, skin=cfg.solver.neighbor_skin * cfg.l0)
    st = static_of(cfg, sc, spec)
    params = params_of(cfg)
    q = probes.sampling_points(cfg, sc.extent)
    consts = Consts(jnp.asarray(sc.kind), jnp.asarray(sc.body), jnp.asarray(sc.pos, dt),
                    jnp.asarray(q, dt), jnp.asarray([g.x for g in cfg.gauges], dt),
                    jnp.asarray(sc.kind_base), jnp.asarray(sc.plate), jnp.asarray(sc.plate_u, dt),
                    jnp.asarray(sc.plate_dz, dt), jnp.asarray(scene_mod.face_areas(sc, cfg.l0), dt),
                    jnp.asarray(np.flatnonzero(np.isin(sc.kind_base, (scene_mod.FLUID, scene_mod.WALL))), jnp.int32))
    return st, params, consts, sc


def params_of(cfg: Config) -> Params:
    """The traced parameters of a config (no scene is built): fluid properties, gamma,
    compressibility, motion and baffle placement, in the config's precision."""
    dt = state_dtype(cfg.solver.precision)
    f = cfg.fluid
    return Params(*(jnp.asarray(v, dt) for v in (f.density, f.viscosity, f.gravity, cfg.solver.gamma,
                                                cfg.solver.compressibility, 0.0)), motion_params(cfg, dt),
                  baffles_mod.params_of(cfg, dt), jnp.asarray(cfg.run.seed, dt), jnp.asarray(cfg.run.jitter * cfg.l0, dt))


def lattice_jitter(fluid, dim: int, seed, amplitude, dtype):
    """The seeded displacement of the initial lattice (N, D), m: uniform in [-amplitude, amplitude]
    per coordinate for the fluid particles (fluid: (N,) bool), zero elsewhere and for seed 0.
    seed: a whole number held as a float (traced, so that one batch may hold several
    realisations); jax.random's threefry keys make a seed reproduce bitwise on a backend."""
    seed = lax.stop_gradient(seed)
    key = jax.random.key(seed.astype(jnp.uint32))
    u = jax.random.uniform(key, (fluid.shape[0], dim), dtype, -1.0, 1.0)
    on = fluid[:, None] & (seed > 0)
    return jnp.where(on, lax.stop_gradient(amplitude) * u, 0.0).astype(dtype)


def init_state(st: Static, consts: Consts, params: Params | None = None, t0: float = 0.0) -> State:
    """Particles at their lattice sites carried by the tank's pose at t = 0 (identity unless a
    phase tilts it), fluid at rest, zero pressure, time t0 (< 0: a relaxed start runs first)."""
    if params is not None:
        consts = resolve(consts, params, st)
    pos = consts.rest
    if params is not None:
        pos = pos + lattice_jitter(consts.kind == scene_mod.FLUID, pos.shape[1], params.seed, params.jitter, pos.dtype)
    if st.moving and params is not None:
        pos = motion_mod.pose(pos, jnp.zeros((), pos.dtype), params.motion)
    nbr = neighbors.build(st.spec, pos, consts.kind != scene_mod.INACTIVE)
    z = jnp.asarray(t0, pos.dtype)
    return State(pos, jnp.zeros_like(pos), jnp.zeros(pos.shape[0], pos.dtype), z, jnp.int32(0), nbr)


def prepare(cfg: Config) -> Prepared:
    """Scene, split and initial state of a config (at the relaxed start's first step, t0 < 0)."""
    st, params, consts, sc = split(cfg)
    return Prepared(cfg, sc, st, params, consts, init_state(st, consts, params, Schedule.of(cfg).t0))


def make_chunk(st: Static, length: int, remat: bool = False, axis_name=None, loop: str = "while"):
    """``chunk(state, params, consts, n_total) -> (state, Observables stacked (length, ...))``: a
    ``lax.scan`` of ``length`` steps; steps numbered n_total and beyond are skipped (state unchanged,
    their observables are not to be read).  Pure; jit it (``compiled_chunk`` does, with caching).
    remat: wrap each step in ``jax.checkpoint`` (reverse mode keeps one state per step, not the
    step's intermediates; :mod:`mpsjax.gradients`).  axis_name: the name of the ``jax.vmap`` axis
    the chunk will run under, if any; loop: how a step's substeps run, 'while' or 'scan' (reverse
    mode; :func:`mpsjax.step.make_step`)."""
    step = make_step(st, axis_name, loop)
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


def state_dtype(precision: str):
    """The dtype of the state, the traced parameters and the scene's constants under
    solver.precision: float32 for 'float32', float64 for 'float64' and 'mixed'."""
    return jnp.float32 if precision == "float32" else jnp.float64


def check_precision(cfg: Config) -> None:
    """ConfigError naming solver.precision when a float64 or mixed config is built while JAX's x64
    mode is off (arrays would silently be float32): the CLI and the tests turn it on; a library sets
    no global flag, so a notebook calls ``jax.config.update("jax_enable_x64", True)`` itself."""
    if cfg.solver.precision in ("float64", "mixed") and not jax.config.jax_enable_x64:
        raise ConfigError("solver.precision", cfg.solver.precision, "needs JAX's 64-bit mode, which is off in this process: call "
                                                         "jax.config.update('jax_enable_x64', True) before building, "
                                                         "or set solver.precision = 'float32'")


def build(cfg: Config, spec: neighbors.NeighborSpec | None = None) -> Problem:
    """The :class:`Problem` of a config: scene, Static, Params and Consts (neighbour list sized for
    the initial state unless ``spec`` is given)."""
    st, params, consts, sc = split(cfg, spec=spec)
    return Problem(cfg, st, params, consts, sc)


def regrow(st: Static, demand: neighbors.Demand, codes=None, steps_axis: int = -1) -> Static | None:
    """The Static with neighbour buffers large enough for ``demand`` when it overflows those of
    ``st`` (:func:`mpsjax.neighbors.overflows`), else None: the one regrow helper of every path
    (the driver, reverse mode).  demand: host arrays with any leading axes (steps, members; set
    the entries of members that are not to count to 0).

    codes: the steps' result codes (mpsjax.result.Result), the shape of each demand array, steps
    along ``steps_axis``: where given, only the steps up to and including each member's first
    failed step count.  The steps after a failure are thrown away, and a run that blows up asks
    for hundreds of neighbours there (Case 1 at l0 = 0.007, float32, steps of 1.25e-3: a fluid
    speed of 27 m/s at the third step, then a demand that re-allocated the list from 78 to 1,204
    slots, recompiled and redid the chunk only to report the failure it had already seen; with
    0.5 s of relaxed start, 2,930 slots and no row written in 10 minutes).  The failing step itself
    still counts: its list may have overflowed, and then its failure is not to be trusted."""
    demand = neighbors.Demand(*(np.asarray(a) for a in demand))
    if codes is not None:
        codes = np.moveaxis(np.asarray(codes), steps_axis, -1)
        bad = codes != result_mod.Result.OK
        first = np.where(bad.any(-1), bad.argmax(-1), codes.shape[-1])
        keep = np.arange(codes.shape[-1]) <= first[..., None]
        demand = neighbors.Demand(*(np.where(np.moveaxis(keep, -1, steps_axis), a, 0) for a in demand))
    if not np.any(neighbors.overflows(st.spec, demand)):
        return None
    return st._replace(spec=neighbors.grow(st.spec, demand))


def settle_params(cfg: Config, params: Params) -> Params:
    """params for the relaxed start (run.settle_time): the fluid velocity damped by
    run.settle_damping per step (any leading member axes kept)."""
    return params._replace(damping=jnp.full_like(params.damping, cfg.run.settle_damping))
