"""One semi-implicit MPS time step (docs/method.md, "Time step") as a pure function, built of
named stages (compare jax-cfd's ``equations.py``):

1. :func:`explicit`: u* = u + dt (nu lap u + g), r* = r + dt u* (fluid only);
2. :func:`solids`: walls and plates at t + dt from their prescribed motion;
3. :func:`neighbourhood`: neighbours at r*, the optional explicit-stage collision, the pairs;
4. :func:`surface_stage`: n*, the surface vector, free-surface flags, div u*;
5. :func:`source`: the pressure equation's source term (solver.source, density_source, gamma);
6. :func:`pressure_system` and :func:`pressure_solve`: the equation and its PCG solve;
7. :func:`correction`: u = u* - dt/rho grad P, r = r* + dt (u - u*);
8. :func:`regularise`: the final-stage collision model, the relaxed start's damping, shifting;
9. :func:`observe`: probes, gauges, checks (one :class:`mpsjax.result.Result` code).

``make_step(static)`` chains them into ``step(state, params, consts) -> (state, Observables)``,
each stage under ``jax.named_call`` so that profiles and HLO name it.  Under
solver.dt_control = 'cfl' a step of dt is k substeps of dt/k, k chosen from the CFL and viscous
limits at the step's start (:func:`substep_count`, :class:`TimeStepOptions`).  A new source term or
regulariser is a new function chosen by the Static config.

Static (hashable, a jit static argument) holds everything that changes shapes or control flow,
grouped into :class:`PressureOptions`, :class:`mpsjax.surface.SurfaceOptions`,
:class:`mpsjax.regularisers.RegulariserOptions`, :class:`Checks` and :class:`ProbeOptions`;
Params (a pytree of scalars) everything that may be swept or differentiated.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import baffles as baffles_mod, motion, multigrid, neighbors, operators as ops, ppe, probes, regularisers as reg
from . import result as result_mod, surface as fs
from . import kernels
from .kernels import Reference
from .scene import DUMMY, FLUID, INACTIVE, WALL


class PressureOptions(NamedTuple):
    """Static choices of the pressure equation and its solve (solver.*): gradient form, its
    correction, the walls' part in it, the clamp, the density source, the empty-support rule, CG."""

    gradient: str
    gradient_correction: bool
    wall_pressure: str
    clamp_negative: bool
    density_source: str
    laplacian_empty: str
    cg_tol: float
    cg_max_iter: int
    cg_warm_start: bool = True
    cg_preconditioner: str = "jacobi"
    source: str = "mixed"
    laplacian: str = "standard"
    split: str = "none"
    density_correction: str = "velocity"


class Checks(NamedTuple):
    """The per-step failure thresholds: cfl_max (max|u| dt / l0), speed_max (m/s)."""

    cfl_max: float
    speed_max: float


class TimeStepOptions(NamedTuple):
    """How a step of Static.dt is taken (solver.dt_control): 'fixed' (one substep) or 'cfl': k
    equal substeps, k the smallest whole number with (max|u| + g dt) (dt/k) / l0 <= cfl_target and
    nu (dt/k) / l0^2 <= VISCOUS_NUMBER, at most max_substeps (:func:`substep_count`); gamma
    (solver.substep_gamma): 'constant' (each substep's source has Params.gamma) or 'scaled' (gamma
    (h/dt)^2 in a substep of h: the density term gamma (rho/h^2) (n* - n0)/n0 keeps the size it has
    in a whole step, instead of growing k^2 times when a step splits)."""

    control: str = "fixed"
    cfl_target: float = 0.2
    max_substeps: int = 1
    gamma: str = "scaled"


VISCOUS_NUMBER = 0.2  # dt nu / l0^2 at most this (the explicit viscous term's limit, with a margin)


class ProbeOptions(NamedTuple):
    """Probe averaging: radius, m; particles: 'fluid' or 'fluid_wall'."""

    radius: float
    particles: str


class Static(NamedTuple):
    """Hashable configuration of a compiled step. Lengths in m, times in s.  dim; l0; dt; ref: the
    kernel's reference sums; re_nd, re_lap: kernel radii; spec: the neighbour buffers; dtype;
    extent: the tank's inner size; closed: it has a lid; moving: a prescribed motion;
    baffle_windows: each plate's hidden-site window; time_step: how a step of dt is split
    (:class:`TimeStepOptions`); then the option groups."""

    dim: int
    l0: float
    dt: float
    ref: Reference
    re_nd: float
    re_lap: float
    spec: neighbors.NeighborSpec
    dtype: str
    extent: tuple
    closed: bool
    moving: bool
    pressure: PressureOptions
    surface: fs.SurfaceOptions
    regulariser: reg.RegulariserOptions
    checks: Checks
    probe: ProbeOptions
    baffle_windows: tuple = ()
    time_step: TimeStepOptions = TimeStepOptions()


class Params(NamedTuple):
    """Traced physical numbers (scalars): density kg/m^3, viscosity m^2/s, gravity m/s^2,
    gamma (source-term weight), compressibility Pa^-1, damping (fraction of fluid velocity
    removed per step: 0 in a run, > 0 only in the relaxed start); motion: the tank's prescribed
    motion (amplitudes, frequency, phases, ramp, centre; read only when Static.moving); baffles:
    the plates' placement (x_start, length, height, m; see :mod:`mpsjax.baffles`); seed: the
    realisation (run.seed, a whole number held as a float; 0: none) and jitter: its lattice
    jitter amplitude, m (read only by :func:`mpsjax.problem.init_state`)."""

    density: jnp.ndarray
    viscosity: jnp.ndarray
    gravity: jnp.ndarray
    gamma: jnp.ndarray
    compressibility: jnp.ndarray
    damping: jnp.ndarray
    motion: motion.MotionParams
    baffles: baffles_mod.BaffleParams
    seed: jnp.ndarray
    jitter: jnp.ndarray


class Consts(NamedTuple):
    """Per-scene constant arrays. kind, body: (N,) int32; rest: (N, D) body-frame positions, m
    (kind and rest as built for the config's baffles; ``step`` re-places the plates from
    Params.baffles, see :func:`resolve`); probe_q: (P, D) probe sampling points (tank frame), m;
    gauge_x: (G,) gauge positions, m; kind_base, plate, plate_u, plate_dz: (N,) the scene's
    fields of those names (:class:`mpsjax.scene.Scene`); face_area: (F, N) area (m^2; m per unit
    width in 2-D) that each first-layer wall particle stands for on the faces x = 0 and x = L; rows:
    (R,) int32 the particles that may be unknowns of the pressure equation (fluid sites and wall
    particles; dummies never are), the rows CG works on (:func:`mpsjax.ppe.restrict`)."""

    kind: jnp.ndarray
    body: jnp.ndarray
    rest: jnp.ndarray
    probe_q: jnp.ndarray
    gauge_x: jnp.ndarray
    kind_base: jnp.ndarray
    plate: jnp.ndarray
    plate_u: jnp.ndarray
    plate_dz: jnp.ndarray
    face_area: jnp.ndarray
    rows: jnp.ndarray


class State(NamedTuple):
    """pos, vel: (N, D) m, m/s; p: (N,) Pa; t: () s; step: () int32; nbr: neighbour list at the
    last r* (reused, with fresh distances, for the next step's viscous term)."""

    pos: jnp.ndarray
    vel: jnp.ndarray
    p: jnp.ndarray
    t: jnp.ndarray
    step: jnp.ndarray
    nbr: neighbors.NeighborList


class Observables(NamedTuple):
    """Per-step records: probes (P,) Pa; gauges (G,) m; front_x m; wall_force (2,) pressure force
    on the faces x = 0 and x = L (outward positive; N per m of width in 2-D, N in 3-D); max_speed
    m/s; cfl; cg_iters; cg_residual; n_surface; result: () int32, the step's
    :class:`mpsjax.result.Result` code; escaped: the count of fluid particles beyond a wall;
    bad_index, bad_pos: the first particle beyond a wall or with a non-finite position, else -1;
    rebuilt: whether the neighbour list was rebuilt this step (with a skin it is kept while no
    particle has moved half the skin); demand: the :class:`mpsjax.neighbors.Demand` of the
    step's lists (:func:`mpsjax.neighbors.overflows` tells whether it overflowed); volume: () m^D
    (m^2 per metre of width in 2-D), the fluid's volume (:func:`mpsjax.probes.fluid_volume`);
    substeps: () int32, the substeps the step took (1 unless solver.dt_control = 'cfl').  With
    substeps, probes, gauges, front_x, wall_force, n_surface, volume and escaped are the last
    substep's; max_speed, cfl and cg_residual the largest, cg_iters the sum, rebuilt any, demand
    the largest, result the first failure (:func:`combine`)."""

    probes: jnp.ndarray
    gauges: jnp.ndarray
    front_x: jnp.ndarray
    wall_force: jnp.ndarray
    max_speed: jnp.ndarray
    cfl: jnp.ndarray
    cg_iters: jnp.ndarray
    cg_residual: jnp.ndarray
    n_surface: jnp.ndarray
    result: jnp.ndarray
    escaped: jnp.ndarray
    bad_index: jnp.ndarray
    bad_pos: jnp.ndarray
    rebuilt: jnp.ndarray
    demand: neighbors.Demand
    volume: jnp.ndarray
    substeps: jnp.ndarray


class Masks(NamedTuple):
    """(N,) bool particle classes of a step: fluid, wall, dummy, solid (wall or dummy), active."""

    fluid: jnp.ndarray
    wall: jnp.ndarray
    dummy: jnp.ndarray
    solid: jnp.ndarray
    active: jnp.ndarray


class Neighbourhood(NamedTuple):
    """The pairs at r*: nbr (the list), rebuilt (() bool); pr: pairs of the whole list; prs: of
    its short section (the re_nd operators read it: their weights vanish beyond re_nd);
    fluid_j, wall_j, solid_j: (N, K) bool kinds of pr's neighbours; fluid_s, wall_s, solid_s:
    the same for prs."""

    nbr: neighbors.NeighborList
    rebuilt: jnp.ndarray
    pr: ops.Pairs
    prs: ops.Pairs
    fluid_j: jnp.ndarray
    wall_j: jnp.ndarray
    solid_j: jnp.ndarray
    fluid_s: jnp.ndarray
    wall_s: jnp.ndarray
    solid_s: jnp.ndarray


class SurfaceState(NamedTuple):
    """At r*: n_star (N,) number density; fvec (N, D) surface vector; surface (N,) bool free-
    surface flags; unknown (N,) bool rows of the pressure equation; div (N,) 1/s div u*."""

    n_star: jnp.ndarray
    fvec: jnp.ndarray
    surface: jnp.ndarray
    unknown: jnp.ndarray
    div: jnp.ndarray


class System(NamedTuple):
    """The restricted pressure equation: matvec, b (R,), x0 (R,), prec (a preconditioner: an
    array for Jacobi/none, a function for multigrid), rows (R,) int32, p_surf ((N,) Pa or None:
    the Dirichlet values), lap_max () int32 (its most nonzero columns in a row)."""

    matvec: object
    b: jnp.ndarray
    x0: jnp.ndarray
    prec: object
    rows: jnp.ndarray
    p_surf: object
    lap_max: jnp.ndarray
    p_base: object = None


def work_dtype(st: Static):
    """The dtype of the pair work and the pressure solve: float32 under 'float32' and 'mixed'
    precision (the state stays float64 under 'mixed'), else float64."""
    return jnp.float64 if st.dtype == "float64" else jnp.float32


def gravity_vector(dim: int, g, dtype):
    """(D,) acceleration, m/s^2, pointing down the last axis."""
    return jnp.zeros(dim, dtype).at[-1].set(-g)


def resolve(consts: Consts, params: Params, st: Static) -> Consts:
    """Consts with kind and rest for the plates placed at params.baffles (traced)."""
    kind, rest = baffles_mod.place(consts.kind_base, consts.rest, consts.plate, consts.plate_u, consts.plate_dz,
                                   params.baffles, st.baffle_windows, st.l0)
    return consts._replace(kind=kind, rest=rest)


def masks_of(kind) -> Masks:
    """The particle classes of kind (N,) int32."""
    fluid, wall, dummy = kind == FLUID, kind == WALL, kind == DUMMY
    return Masks(fluid, wall, dummy, wall | dummy, kind != INACTIVE)


def explicit(state: State, params: Params, mk: Masks, st: Static, dt):
    """Stage 1, at r^n with last step's neighbour table: (u*, r*) (N, D) m/s, m; viscosity and
    gravity move the fluid only."""
    g = gravity_vector(st.dim, params.gravity, state.pos.dtype)
    if st.pressure.split == "hydrostatic":  # gravity is balanced by the hydrostatic part of P (correction)
        g = jnp.zeros_like(g)
    pr0 = ops.pairs(state.pos, state.nbr.idx, st.re_nd, st.re_lap, work_dtype(st))
    lap_u = ops.laplacian(pr0, state.vel, st.ref.lap_coef)
    u_star = jnp.where(mk.fluid[:, None], state.vel + dt * (params.viscosity * lap_u + g), state.vel)
    r_star = jnp.where(mk.fluid[:, None], state.pos + dt * u_star, state.pos)
    return u_star, r_star


def solids(consts: Consts, t1, mp, mk: Masks, u_star, r_star):
    """Stage 2: walls and plates at their prescribed pose at t1 = t + dt (s); (u*, r*)."""
    s_pos, s_vel = motion.solid_state(consts.rest, t1, mp)
    return jnp.where(mk.solid[:, None], s_vel, u_star), jnp.where(mk.solid[:, None], s_pos, r_star)


def neighbourhood(st: Static, nbr0, kind, mk: Masks, u_star, r_star, dt, axis_name=None):
    """Stage 3: the neighbour list at r* (kept while the skin allows), Lee's collision model if it
    acts at the explicit stage, and the pairs.  Returns (Neighbourhood, u*, r*)."""
    rg = st.regulariser
    nbr, rebuilt = neighbors.update(st.spec, nbr0, r_star, mk.active, axis_name)
    pr = ops.pairs(r_star, nbr.idx, st.re_nd, st.re_lap, work_dtype(st))
    kind_j = ops.gather(kind, nbr.idx)  # sentinel reads 0 but its weights are 0
    fluid_j, wall_j = (kind_j == FLUID) & pr.valid, (kind_j == WALL) & pr.valid
    solid_j = ((kind_j == WALL) | (kind_j == DUMMY)) & pr.valid
    if rg.collision and rg.stage in ("explicit", "both"):
        u_star, r_star = reg.collide(pr, u_star, r_star, mk.fluid, solid_j, rg.distance, rg.restitution, dt)
        pr = ops.pairs(r_star, nbr.idx, st.re_nd, st.re_lap, work_dtype(st))
    ks = st.spec.short_capacity
    if ks:
        prs = ops.head(pr, ks)
        fluid_s, wall_s, solid_s = fluid_j[:, :ks], wall_j[:, :ks], solid_j[:, :ks]
    else:
        prs, fluid_s, wall_s, solid_s = pr, fluid_j, wall_j, solid_j
    return Neighbourhood(nbr, rebuilt, pr, prs, fluid_j, wall_j, solid_j, fluid_s, wall_s, solid_s), u_star, r_star


def surface_stage(st: Static, prs: ops.Pairs, mk: Masks, u_star) -> SurfaceState:
    """Stage 4: number density, surface vector and flags, and div u* at r* (short section)."""
    n_star = ops.number_density(prs)
    fvec = ops.surface_vector(prs, st.dim, st.ref.n0_nd)
    surface = fs.flags(fvec, n_star, mk.fluid, mk.wall, st.surface, st.ref)
    unknown = (mk.fluid | mk.wall) & ~surface
    div = ops.divergence(prs, u_star, st.dim, st.ref.n0_nd)
    return SurfaceState(n_star, fvec, surface, unknown, div)


def source(st: Static, params: Params, sf: SurfaceState, prs: ops.Pairs, u_star, dt):
    """Stage 5: the source term (N,) Pa/m^2 of the pressure equation lap P = src, as
    solver.source asks:

    * 'mixed': (1 - gamma) (rho/dt) div u* - gamma (rho/dt^2) (n* - n0)/n0, with the density
      deviation as solver.density_source asks ('full'; 'compression': max(n* - n0, 0);
      'interior': full except within re_nd of the free surface);
    * 'hs': -(rho / (n0 dt)) Dn/Dt, the higher-order source (Khayyer & Gotoh 2009), Dn/Dt the
      exact rate of the number density along u* (:func:`mpsjax.operators.density_rate`);
    * 'hs_ecs': -(rho / (n0 dt)) (Dn/Dt + ECS), ECS = |e| Dn/Dt + |Dn/Dt| e with e = (n* - n0)/n0,
      the error-compensating source (Khayyer & Gotoh 2011): two-sided, and zero at rest."""
    rho, n0 = params.density, st.ref.n0_nd
    if st.pressure.source in ("hs", "hs_ecs"):
        rate = ops.density_rate(prs, u_star, st.re_nd)
        if st.pressure.source == "hs_ecs":
            e = (sf.n_star - n0) / n0
            rate = rate + jnp.abs(e) * rate + jnp.abs(rate) * e
        return -rho / (n0 * dt) * rate
    gamma = params.gamma
    div = sf.div
    if st.pressure.laplacian == "projection":  # the divergence J's projection removes: -(1/n0) Dn/Dt
        div = -ops.density_rate(prs, u_star, st.re_nd) / n0
    dn = sf.n_star - n0
    if st.pressure.density_source == "compression":
        dn = jnp.maximum(dn, 0.0)
    elif st.pressure.density_source == "interior":
        near_surface = jnp.any(ops.gather(sf.surface, prs.j) & (prs.w_nd > 0), axis=1) | sf.surface
        dn = jnp.where(near_surface, jnp.maximum(dn, 0.0), dn)
    return (1.0 - gamma) * rho / dt * div - gamma * rho / dt**2 * dn / n0


def pressure_system(st: Static, params: Params, consts: Consts, hood: Neighbourhood, sf: SurfaceState, mk: Masks,
                    src, p_prev, r_star, dt) -> System:
    """Stage 6: the pressure equation over the rows that may be unknown (consts.rows) and the
    matrix's nonzero columns: Dirichlet surface values moved to the right-hand side, the
    compressibility on the diagonal, the warm start and the preconditioner."""
    ref, pr, po = st.ref, hood.pr, st.pressure
    coef, n0_lap = ref.lap_coef, ref.n0_lap
    if po.laplacian == "hl":  # the same pairs, the higher-order Laplacian's weights
        w_hl = jnp.where(pr.valid, kernels.hl_weight(jnp.sqrt(pr.r2), st.re_lap, st.dim), 0.0).astype(pr.w_lap.dtype)
        pr, coef, n0_lap = pr._replace(w_lap=w_hl), ref.hl_coef, ref.n0_hl
    rho = params.density
    p_surf = fs.value(sf.fvec, sf.n_star, mk.fluid & sf.surface, rho, params.gravity, st.surface, ref, st.l0)
    if po.laplacian == "projection":
        return projection_system(st, params, consts, hood, sf, mk, src, p_prev, p_surf, r_star, dt)
    b = jnp.where(sf.unknown, -src, 0.0)
    fw_j = (hood.fluid_j | hood.wall_j).astype(work_dtype(st))
    empty_zero = mk.fluid if po.laplacian_empty == "zero" else None
    p_base = None
    known_d = p_surf
    if po.split == "hydrostatic":
        # solve for P - P_h, P_h = rho g . r* the hydrostatic field at the particles: the Dirichlet
        # values and the empty support's P = 0 become -P_h; the warm start is shifted alike
        p_base = hydrostatic_field(params, r_star, mk.fluid)
        known_d = (0.0 if p_surf is None else p_surf) - p_base
        p_prev = p_prev - p_base
        b = b - jnp.where(sf.unknown, rho * params.compressibility / dt**2 * p_base, 0.0)  # compressibility on P
        if empty_zero is not None:
            empty = jnp.maximum(n0_lap - jnp.sum(pr.w_lap, axis=1), 0.0)
            b = b - jnp.where(sf.unknown & empty_zero, coef * empty * p_base, 0.0)
    if known_d is not None:
        # the known surface values move to the right-hand side of their unknown neighbours
        known = ops.gather(known_d, pr.j) * fw_j * ~ops.gather(sf.unknown, pr.j)
        b = b + jnp.where(sf.unknown, coef * jnp.sum(pr.w_lap * known, axis=1), 0.0)
    off, diag = ppe.operator_weights(pr, sf.unknown, fw_j, coef, rho * params.compressibility / dt**2,
                                     empty_zero, n0_lap)
    x0 = jnp.where(sf.unknown, p_prev, 0.0) if po.cg_warm_start else jnp.zeros_like(p_prev)
    wd = work_dtype(st)  # the solve's dtype (float32 under 'mixed' precision)
    b, x0, off, diag = b.astype(wd), x0.astype(wd), off.astype(wd), diag.astype(wd)
    rows = consts.rows
    j_r, unk_r, off_r, diag_r, cols = ppe.restrict(rows, pr.j, sf.unknown, off, diag, st.spec.lap_capacity)
    matvec = ppe.matvec_of(j_r, unk_r, off_r, diag_r)
    if po.cg_preconditioner == "multigrid":
        hier = multigrid.build(st.spec, r_star[rows].astype(wd), j_r, unk_r, diag_r, off_r)
        dims = multigrid.grid_dims(st.spec.n_cells)
        prec = lambda r: multigrid.apply(hier, r, dims)  # noqa: E731
    else:
        prec = diag_r if po.cg_preconditioner == "jacobi" else jnp.ones_like(diag_r)
    return System(matvec, b[rows], x0[rows], prec, rows, p_surf, jnp.max(cols), p_base)


def projection_system(st: Static, params: Params, consts: Consts, hood: Neighbourhood, sf: SurfaceState, mk: Masks,
                      src, p_prev, p_surf, r_star, dt) -> System:
    """Stage 6 under solver.laplacian = 'projection' (:func:`mpsjax.ppe.projection_operator`):
    J J^T over the short pairs, on the fluid rows.  The unknown is the constraint's multiplier
    M, the fluid's P (or P - P_h under solver.pressure_split = 'hydrostatic'); walls and dummies
    carry M = 0, and the known surface values of M move to the right-hand side."""
    wd = work_dtype(st)
    rows, prs = consts.rows, hood.prs
    e = ops.constraint_weights(prs, st.re_nd, st.ref.n0_nd)
    diag_extra = jnp.asarray(params.density * params.compressibility / dt**2, wd)  # the solve's dtype ('mixed')
    c = st.ref.proj_coef
    mv, diag, unknown = ppe.projection_operator(prs, e, sf.unknown, mk.fluid, c, diag_extra)
    p_known = jnp.where(mk.fluid & sf.surface, 0.0 if p_surf is None else p_surf, 0.0)
    p_base = None
    if st.pressure.split == "hydrostatic":
        p_base = jnp.where(mk.fluid, hydrostatic_field(params, r_star, mk.fluid), 0.0)
        p_known = jnp.where(mk.fluid & ~unknown, p_known - p_base, 0.0)
        p_prev = p_prev - p_base
    fl = mk.fluid.astype(prs.r2.dtype)
    b = -src - c * ops.constraint_rate(prs, e, fl[:, None] * ops.constraint_gradient(prs, e, p_known))
    if p_base is not None:  # the compressibility acts on P, not on P - P_h
        b = b - diag_extra * p_base
    b = jnp.where(unknown, b, 0.0).astype(wd)
    x0 = jnp.where(unknown, p_prev, 0.0).astype(wd) if st.pressure.cg_warm_start else jnp.zeros_like(b)
    n = sf.unknown.shape[0]

    def matvec(x):
        return mv(jnp.zeros((n,), x.dtype).at[rows].set(x))[rows]

    prec = diag[rows].astype(wd) if st.pressure.cg_preconditioner != "none" else jnp.ones((rows.shape[0],), wd)
    return System(matvec, b[rows], x0[rows], prec, rows, p_surf, jnp.int32(0), p_base)


def wall_pressure(st: Static, params: Params, hood: Neighbourhood, mk: Masks, unknown, p):
    """P (N,) Pa with each unknown wall particle's value extrapolated from the fluid in reach (the
    projection solves for the fluid only): sum_j W_ij (P_j + rho g (z_j - z_i)) / sum_j W_ij over
    fluid neighbours j (re_nd, at r*), 0 with none, then the clamp (solver.clamp_negative) as the
    solve's own values get it; walls on the free surface keep 0.  The tank's own acceleration is
    left out.  unknown: (N,) bool, the pressure equation's unknowns."""
    prs = hood.prs
    w = prs.w_nd * hood.fluid_s
    dz = prs.rij[-1]  # z_j - z_i
    num = jnp.sum(w * (ops.gather(ops.field(prs, p), prs.j) + params.density * params.gravity * dz), axis=1)
    den = jnp.sum(w, axis=1)
    p_w = jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0).astype(p.dtype)
    if st.pressure.clamp_negative:
        p_w = jnp.maximum(p_w, 0.0)
    return jnp.where(mk.wall & unknown, p_w, p)


def hydrostatic_field(params: Params, pos, fluid):
    """P_h = rho g (z_top - z) (N,) Pa at positions pos (N, D) m, z_top the highest fluid
    particle (fluid (N,) bool; held out of derivatives): the hydrostatic field whose gradient
    rho g balances gravity exactly (solver.pressure_split = 'hydrostatic'), zero at a still
    surface."""
    z_top = jax.lax.stop_gradient(jnp.max(jnp.where(fluid, pos[:, -1], -jnp.inf)))
    return params.density * params.gravity * (z_top - pos[:, -1])


def pressure_solve(st: Static, sys_: System, unknown, p_prev):
    """Stage 6b: PCG on the system; (P (N,) Pa, ppe info).  Rows that are not unknown get their
    Dirichlet value; negative pressure is clamped to 0 if solver.clamp_negative."""
    p, info = ppe.solve(sys_.matvec, sys_.b, sys_.x0, sys_.prec, st.pressure.cg_tol, st.pressure.cg_max_iter)
    p = jnp.zeros_like(p_prev).at[sys_.rows].set(p)
    if sys_.p_base is not None:  # the solve's unknown was P - P_h
        p = p + sys_.p_base
    p = jnp.where(unknown, p, 0.0 if sys_.p_surf is None else sys_.p_surf)
    if st.pressure.clamp_negative:
        p = jnp.maximum(p, 0.0)
    return p, info


def isolated_weight(st: Static, params: Params, sf: SurfaceState, mk: Masks, dt):
    """Under solver.pressure_split = 'hydrostatic' u* has no gravity, which the exact gradient of
    P_h gives back; a fluid particle with n* < 0.5 n0 (isolated, a splash: too few neighbours for
    that gradient) gets g dt back here instead (N, D) m/s; 0 without the split."""
    if st.pressure.split != "hydrostatic":
        return 0.0
    g = gravity_vector(st.dim, params.gravity, jnp.asarray(dt).dtype)  # the state's dtype
    isolated = mk.fluid & (sf.n_star < 0.5 * st.ref.n0_nd)
    return jnp.where(isolated[:, None], dt * g, 0.0)


def correction(st: Static, hood: Neighbourhood, sf: SurfaceState, mk: Masks, p, params: Params, u_star, r_star, dt):
    """Stage 7: the pressure gradient (solver.gradient, its correction, the walls' part) and the
    implicit correction of the fluid; (u, r) (N, D)."""
    po, prs = st.pressure, hood.prs
    if po.laplacian == "projection":  # J^T M, the adjoint of the constraint's rate, M the fluid's multiplier
        m = p - hydrostatic_field(params, r_star, mk.fluid) if po.split == "hydrostatic" else p
        e = ops.constraint_weights(prs, st.re_nd, st.ref.n0_nd)
        grad = st.ref.proj_coef * ops.constraint_gradient(prs, e, jnp.where(mk.fluid, m, 0.0))
        u_new = jnp.where(mk.fluid[:, None], u_star - dt / params.density * grad + isolated_weight(st, params, sf, mk, dt),
                          u_star)
        return u_new, jnp.where(mk.fluid[:, None], r_star + dt * (u_new - u_star), r_star)
    if po.wall_pressure == "excluded":
        gmask = hood.fluid_s
        p_g = p
    else:
        gmask = hood.fluid_s | hood.wall_s
        p_g = jnp.where(mk.wall & (po.wall_pressure == "zero"), 0.0, p)
    gmask = gmask.astype(work_dtype(st))
    cmat = None
    if po.gradient_correction:
        cmat = ops.correction_matrix(prs, gmask, st.dim, st.ref.n0_nd, 0.05 if st.dim == 2 else 0.01)
    push_only = hood.wall_s if po.wall_pressure == "repulsive" else None
    rho = params.density
    if po.split == "hydrostatic":  # grad P = grad (P - P_h) + rho g, and u* has no gravity
        p_g = p_g - hydrostatic_field(params, r_star, mk.fluid)
    grad = ops.pressure_gradient(prs, p_g, gmask, st.dim, st.ref.n0_nd, po.gradient, cmat, push_only)
    u_new = jnp.where(mk.fluid[:, None], u_star - dt / rho * grad + isolated_weight(st, params, sf, mk, dt), u_star)
    r_new = jnp.where(mk.fluid[:, None], r_star + dt * (u_new - u_star), r_star)
    return u_new, r_new


def density_position(st: Static, params: Params, consts: Consts, hood: Neighbourhood, sf: SurfaceState, mk: Masks,
                     src, p_prev, u_star, r_star, dt):
    """Stages 6-7 under solver.density_correction = 'position': two solves of the same equation,
    one for the source's divergence part (its gradient corrects velocity and position, as the
    one-solve step does) and one for its density part, -gamma (rho/dt^2)(n* - n0)/n0, whose
    gradient moves the positions only, dr = -(dt^2/rho) grad P_n: a density error is undone
    without leaving a velocity behind.  P_n only moves particles (a multiplier, not a force), so
    the step's pressure, the one that accelerates the fluid and that the probes read, is P_div.
    Returns (P_div (N,) Pa, SolveInfo of both (iterations summed), lap_max () int32, u (N, D), r (N, D))."""
    src_div = (1.0 - params.gamma) * source(st, params._replace(gamma=jnp.zeros_like(params.gamma)), sf, hood.prs,
                                            u_star, dt)
    sys_d = pressure_system(st, params, consts, hood, sf, mk, src_div, p_prev, r_star, dt)
    p_div, info_d = pressure_solve(st, sys_d, sf.unknown, p_prev)
    u_new, r_new = correction(st, hood, sf, mk, p_div, params, u_star, r_star, dt)
    # the density part: the same matrix, P = 0 on the surface (the Dirichlet values are the first
    # solve's), from a zero start, no clamp
    wd = work_dtype(st)
    b_n = jnp.where(sf.unknown, -(src - src_div), 0.0).astype(wd)[sys_d.rows]
    sys_n = sys_d._replace(b=b_n, x0=jnp.zeros_like(b_n), p_surf=None)
    zero = jnp.zeros_like(p_prev)
    p_n, info_n = pressure_solve(st._replace(pressure=st.pressure._replace(clamp_negative=False)), sys_n, sf.unknown, zero)
    _, dr = correction(st, hood, sf, mk, p_n, params, jnp.zeros_like(u_star), jnp.zeros_like(r_star), dt)
    info = ppe.SolveInfo(info_d.iterations + info_n.iterations, jnp.maximum(info_d.residual, info_n.residual))
    return p_div, info, sys_d.lap_max, u_new, jnp.where(mk.fluid[:, None], r_new + dr, r_new)


def regularise(st: Static, hood: Neighbourhood, sf: SurfaceState, mk: Masks, p, params: Params, u_new, r_new, dt):
    """Stage 8: the collision model at the final stage (DPC, DS or Lee's, at the corrected
    positions), the relaxed start's damping (Params.damping), and particle shifting; (u, r)."""
    rg = st.regulariser
    if rg.collision and rg.stage in ("final", "both"):
        pr_new = ops.pairs(r_new, hood.prs.j, st.re_nd, st.re_nd, work_dtype(st))
        if rg.model == "dpc":
            u_new, r_new = reg.dynamic_collision(pr_new, u_new, r_new, p, mk.fluid, hood.solid_s, rg.dpc_distance,
                                                 rg.dpc_lambda, rg.dpc_p_min, params.density, dt)
        elif rg.model == "ds":
            u_new, r_new = reg.dynamic_stabilization(pr_new, u_new, r_new, mk.fluid, hood.solid_s, rg.ds_distance, dt)
        else:
            u_new, r_new = reg.collide(pr_new, u_new, r_new, mk.fluid, hood.solid_s, rg.distance, rg.restitution, dt)
    u_new = jnp.where(mk.fluid[:, None], (1.0 - params.damping) * u_new, u_new)
    if rg.shifting > 0:
        r_new = r_new + reg.shift(hood.prs, sf.fvec, sf.surface, mk.fluid, rg.shifting, rg.shifting_max, st.l0, st.dim,
                                  st.ref.n0_nd, rg.shifting_form, sf.n_star)
    return u_new, r_new


def observe(st: Static, consts: Consts, hood: Neighbourhood, sf: SurfaceState, mk: Masks, info, lap_max, p,
            u_new, r_new, t1, mp, dt) -> Observables:
    """Stage 9: probes, gauges, front, wall force, volume, and the step's checks as one result code."""
    speed = jnp.where(mk.fluid, ops.norm(u_new, axis=1), 0.0)
    max_speed = jnp.max(speed)
    cfl = max_speed * dt / st.l0
    rt = motion.to_tank_frame(r_new, t1, mp)
    obs_p = probes.probe_pressures(rt, p, consts, st, mk.fluid, mk.wall & sf.unknown)
    gauges = probes.gauge_levels(rt, consts, st, mk.fluid)
    front = probes.front_position(rt, mk.fluid)
    out = probes.outside_tank(rt, st) & mk.fluid
    escaped = jnp.sum(out).astype(jnp.int32)
    finite_r = jnp.all(jnp.isfinite(r_new), axis=1)
    bad = out | ~finite_r
    bad_index = jnp.where(jnp.any(bad), jnp.argmax(bad), -1).astype(jnp.int32)
    nan = ~(jnp.all(finite_r) & jnp.all(jnp.isfinite(p)))
    cg_fail = (info.iterations >= st.pressure.cg_max_iter) & (info.residual > st.pressure.cg_tol)
    code = result_mod.first([(nan, result_mod.Result.NAN), (escaped > 0, result_mod.Result.ESCAPED),
                             (cg_fail, result_mod.Result.CG), (cfl > st.checks.cfl_max, result_mod.Result.CFL),
                             (max_speed > st.checks.speed_max, result_mod.Result.SPEED)])
    nbr = hood.nbr
    demand = neighbors.demand_of(nbr, lap_max)
    return Observables(obs_p, gauges, front, consts.face_area @ p, max_speed, cfl, info.iterations, info.residual,
                       jnp.sum(sf.surface & mk.fluid).astype(jnp.int32), code, escaped, bad_index,
                       r_new[jnp.maximum(bad_index, 0)], hood.rebuilt, demand,
                       probes.fluid_volume(sf.n_star, sf.surface, mk.fluid, st.ref.n0_nd, st.l0, st.dim), jnp.int32(1))


def substep_count(st: Static, state: State, params: Params, fluid) -> jnp.ndarray:
    """() int32 substeps of a step of st.dt under solver.dt_control = 'cfl': the smallest k in
    [1, max_substeps] with (max fluid |u| + g dt) (dt/k) / l0 <= cfl_target (the speed the explicit
    stage can reach, with the pressure correction's share left to the margin between cfl_target and
    cfl_max) and nu (dt/k) / l0^2 <= VISCOUS_NUMBER.  fluid: (N,) bool."""
    ts = st.time_step
    speed = jnp.max(jnp.where(fluid, ops.norm(state.vel, axis=1), 0.0)) + params.gravity * st.dt
    need = jnp.maximum(speed * st.dt / (ts.cfl_target * st.l0), params.viscosity * st.dt / (VISCOUS_NUMBER * st.l0 ** 2))
    return jnp.clip(jnp.ceil(need), 1, ts.max_substeps).astype(jnp.int32)


def combine(acc: Observables, new: Observables) -> Observables:
    """The observables of a step so far (``acc``, substeps before) and its next substep's
    (``new``), as one step's (see :class:`Observables`); acc.substeps counts the substeps."""
    failed = acc.result != result_mod.Result.OK
    keep = lambda a, b: jnp.where(failed, a, b)  # noqa: E731 (the first failure's particle)
    return new._replace(
        max_speed=jnp.maximum(acc.max_speed, new.max_speed), cfl=jnp.maximum(acc.cfl, new.cfl),
        cg_iters=acc.cg_iters + new.cg_iters, cg_residual=jnp.maximum(acc.cg_residual, new.cg_residual),
        result=result_mod.update(acc.result, new.result), escaped=keep(acc.escaped, new.escaped),
        bad_index=keep(acc.bad_index, new.bad_index), bad_pos=keep(acc.bad_pos, new.bad_pos),
        rebuilt=acc.rebuilt | new.rebuilt, demand=neighbors.Demand(*(jnp.maximum(a, b) for a, b in zip(acc.demand, new.demand))),
        substeps=acc.substeps + 1)


def make_step(st: Static, axis_name=None, loop: str = "while"):
    """Build the pure step function for static configuration ``st``: the stages above in order,
    ``step(state, params, consts) -> (state, Observables)`` advancing state.t by st.dt.
    axis_name: the name of the ``jax.vmap`` axis the step runs under, if any (members then
    rebuild their neighbour lists together, :func:`mpsjax.neighbors.update`).

    Under solver.dt_control = 'cfl' the step is :func:`substep_count` substeps of dt/k (a traced
    dt: a new k compiles nothing).  loop: how they run: 'while' (a ``lax.while_loop``: k substeps'
    work; forward mode and vmap, where members run until the last is done) or 'scan' (max_substeps
    iterations, those past k skipped by ``lax.cond``: reverse mode differentiates it; under vmap
    every iteration runs).  A fixed step has no loop."""
    sub = _make_substep(st, axis_name)
    if st.time_step.control == "fixed":
        return lambda state, params, consts: sub(state, params, consts, jnp.asarray(st.dt, state.pos.dtype))
    if loop not in ("while", "scan"):
        raise ValueError(f"loop must be 'while' or 'scan', not {loop!r}")

    def step(state: State, params: Params, consts: Consts):
        k = substep_count(st, state, params, consts.kind == FLUID)
        h = jnp.asarray(st.dt, state.pos.dtype) / k.astype(state.pos.dtype)
        t0 = state.t
        shapes = jax.eval_shape(sub, state, params, consts, h)[1]
        obs0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)._replace(substeps=jnp.int32(0))

        p_sub = params._replace(gamma=params.gamma / k.astype(h.dtype) ** 2) if st.time_step.gamma == "scaled" else params

        def one(i, s, acc):
            s = s._replace(t=t0 + i.astype(h.dtype) * h)  # each substep's clock from the step's start
            s1, o = sub(s, p_sub, consts, h)
            return s1, combine(acc, o)

        if loop == "while":
            def body(c):
                i, s, acc = c
                s1, acc1 = one(i, s, acc)
                return i + 1, s1, acc1

            _, s, acc = lax.while_loop(lambda c: c[0] < k, body, (jnp.int32(0), state, obs0))
        else:
            def body(c, i):
                s, acc = c
                return lax.cond(i < k, lambda: one(i, s, acc), lambda: (s, acc)), None

            (s, acc), _ = lax.scan(body, (state, obs0), jnp.arange(st.time_step.max_substeps, dtype=jnp.int32))
        return s._replace(t=t0 + jnp.asarray(st.dt, t0.dtype), step=state.step + 1), acc

    return step


def _make_substep(st: Static, axis_name=None):
    """``sub(state, params, consts, dt) -> (state, Observables)``: one step of dt (s, traced)."""
    nc = jax.named_call

    def step(state: State, params: Params, consts: Consts, dt):
        consts = resolve(consts, params, st)
        mk = masks_of(consts.kind)
        mp = params.motion if st.moving else None
        t1 = state.t + dt
        u_star, r_star = nc(explicit, name="explicit")(state, params, mk, st, dt)
        u_star, r_star = nc(solids, name="solids")(consts, t1, mp, mk, u_star, r_star)
        hood, u_star, r_star = nc(neighbourhood, name="neighbours")(st, state.nbr, consts.kind, mk, u_star, r_star, dt,
                                                                    axis_name)
        sf = nc(surface_stage, name="surface")(st, hood.prs, mk, u_star)
        src = nc(source, name="source")(st, params, sf, hood.prs, u_star, dt)
        if st.pressure.density_correction == "position":
            p, info, lap_max, u_new, r_new = nc(density_position, name="density_position")(st, params, consts, hood, sf, mk, src,
                                                                                 state.p, u_star, r_star, dt)
        else:
            sys_ = nc(pressure_system, name="pressure_equation")(st, params, consts, hood, sf, mk, src, state.p, r_star, dt)
            p, info = nc(pressure_solve, name="pressure_solve")(st, sys_, sf.unknown, state.p)
            lap_max = sys_.lap_max
            if st.pressure.laplacian == "projection":
                p = nc(wall_pressure, name="wall_pressure")(st, params, hood, mk, sf.unknown, p)
            u_new, r_new = nc(correction, name="correction")(st, hood, sf, mk, p, params, u_star, r_star, dt)
        u_new, r_new = nc(regularise, name="regulariser")(st, hood, sf, mk, p, params, u_new, r_new, dt)
        obs = nc(observe, name="observables")(st, consts, hood, sf, mk, info, lap_max, p, u_new, r_new, t1, mp, dt)
        return State(r_new, u_new, p, t1, state.step + 1, hood.nbr), obs

    return step
