"""Regularisers of the particle distribution: the collision models that keep close pairs apart
(Lee's, DPC) and particle shifting.  Each is a pure function of the pairs at the current
positions (:class:`mpsjax.operators.Pairs`); :func:`mpsjax.step.make_step` chooses them from
:class:`RegulariserOptions`."""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import operators as ops


class RegulariserOptions(NamedTuple):
    """Static regulariser choices (solver.collision*, dpc_*, restitution, shifting*): lengths in m
    (the config's multiples of l0 already multiplied)."""

    collision: bool
    stage: str  # 'explicit', 'final' or 'both'
    model: str  # 'dpc', 'ds' or 'lee'
    distance: float  # Lee's collision distance, m
    restitution: float
    dpc_lambda: float
    dpc_p_min: float  # Pa
    dpc_distance: float  # m
    shifting: float
    shifting_max: float  # m
    ds_distance: float  # m (DS reach: solver.ds_distance times l0)
    shifting_form: str = "sum"


def collide(pr: ops.Pairs, u, r, fluid, solid_j, dist_min: float, restitution: float, dt: float):
    """Collision model (Lee et al. 2011): fluid particle i and neighbour j closer than dist_min and
    approaching exchange normal momentum with restitution e.  Fluid pairs have equal mass (each
    takes half the impulse); solids are infinitely heavy.  u, r: (N, D). Returns (u, r)."""
    dist = jnp.sqrt(pr.r2)
    vn = -ops.dot_rij(pr, ops.differences(pr, u)) / dist  # > 0: approaching
    close = pr.valid & (dist < dist_min) & (vn > 0) & fluid[:, None]
    share = jnp.where(solid_j, 1.0, 0.5)
    du = -ops.sum_rij(pr, (1.0 + restitution) * share * vn * close / dist)
    return u + du, r + dt * du


def dynamic_collision(pr: ops.Pairs, u, r, p, fluid, solid_j, reach: float, lam: float, p_min: float, rho, dt):
    """Dynamic particle collision (DPC; Jandaghian, Krimi, Zarrati & Shakibaeinia 2021, J. Comput.
    Phys.): a pairwise, antisymmetric regulariser of fluid particle i and neighbour j closer than
    reach (m: solver.dpc_distance times l0; the paper's is l0).  With d = r_j - r_i, v = u_j - u_i
    and chi = sqrt(reach / |d| - 1) (the kernel re/r - 1 at re = reach, normalised to 1 at reach/2):

    * an approaching pair (v . d < 0) loses its normal relative velocity in proportion
      k = min(chi, 1): du_i = k s (v . d) d / |d|^2, s = 1/2 for a fluid j and 1 for a solid
      (an infinitely heavy wall: the fluid particle takes all of it), j the opposite;
    * a separating pair is pushed apart by a background pressure that scales with the local one:
      du_i = -(dt / rho) p_b d / |d|^2, p_b = chi clip(lam |P_i + P_j|, p_min, lam max P).

    At rest on the initial lattice (every |d| >= l0 > reach) both parts vanish.  u, r: (N, D) m/s, m;
    p: (N,) Pa.  Returns (u, r), r moved by dt du."""
    r2 = pr.r2
    near = pr.valid & (r2 < reach * reach) & fluid[:, None]
    x = reach / jnp.sqrt(r2) - 1.0
    inside = x > 0
    chi = jnp.where(inside, jnp.sqrt(jnp.where(inside, x, 1.0)), 0.0)  # finite tangents beyond the reach too
    vd = ops.dot_rij(pr, ops.differences(pr, u))
    approach = vd < 0
    share = jnp.where(solid_j, 1.0, 0.5)
    coll = jnp.where(near & approach, jnp.minimum(chi, 1.0) * share * vd / r2, 0.0)
    p = ops.field(pr, p)  # the pair work's dtype (float32 under 'mixed' precision)
    p_max = jnp.max(jnp.where(fluid, p, 0.0))
    pb = chi * jnp.clip(lam * jnp.abs(p[:, None] + ops.gather(p, pr.j)), p_min, jnp.maximum(lam * p_max, p_min))
    rep = jnp.where(near & ~approach, -ops.field(pr, dt / rho) * pb / r2, 0.0)
    du = ops.sum_rij(pr, coll + rep)
    return u + du, r + dt * du


def dynamic_stabilization(pr: ops.Pairs, u, r, fluid, solid_j, reach: float, dt: float):
    """Dynamic stabilization (DS; Tsuruta, Khayyer & Gotoh 2013, Computers & Fluids 82), as the
    project's literature notes describe it: an antisymmetric pairwise push on fluid particle i and
    neighbour j closer than reach (m: solver.ds_distance times l0), sized so that the pair is back
    at reach after one step.  With d = r_j - r_i:

        du_i = -sum_j s (reach - |d|) / dt  d / |d|,  s = 1/2 for a fluid j, 1 for a solid j

    (a wall is infinitely heavy: the fluid particle takes all of the correction), and j gets the
    opposite.  Unlike DPC it has no background pressure, so it does nothing to pairs at or beyond
    reach: at rest on the initial lattice (|d| >= l0 > reach) it vanishes.  u, r: (N, D) m/s, m.
    Returns (u, r), r moved by dt du."""
    dist = jnp.sqrt(pr.r2)
    near = pr.valid & (dist < reach) & fluid[:, None]
    share = jnp.where(solid_j, 1.0, 0.5)
    coef = jnp.where(near, -share * (reach - dist) / (ops.field(pr, dt) * jnp.where(near, dist, 1.0)), 0.0)
    du = ops.sum_rij(pr, coef)
    return u + du, r + dt * du


def shift(pr: ops.Pairs, fvec, surface, fluid, coef: float, max_shift: float, l0: float, dim: int, n0: float,
          form: str = "sum", n=None):
    """Particle shifting: dr_i = -A l0^2 grad C_i, moving fluid particles down the concentration
    gradient without changing their velocity.  form 'sum': grad C_i = (D/n0) sum_j r_ij / r_ij^2 W
    (over all neighbours, solids included); 'diff': grad C_i = (D/n0) sum_j ((n_j - n_i)/n0)
    r_ij / r_ij^2 W, the gradient of the number density field n (N,) itself.  Free-surface
    particles move only tangentially (normal from F).  Each shift is capped at max_shift (m).
    Returns (N, D) displacements, m."""
    if form == "diff":
        nn = ops.field(pr, n) / n0
        gc = (dim / n0) * ops.sum_rij(pr, (ops.gather(nn, pr.j) - nn[:, None]) * pr.w_nd / pr.r2)
    else:
        gc = (dim / n0) * ops.sum_rij(pr, pr.w_nd / pr.r2)
    dr = -coef * l0**2 * gc
    nrm = fvec / jnp.maximum(ops.norm(fvec, axis=1, keepdims=True), 1e-30)
    dr = jnp.where(surface[:, None], dr - jnp.sum(dr * nrm, 1, keepdims=True) * nrm, dr)
    mag = ops.norm(dr, axis=1, keepdims=True)
    dr = dr * jnp.minimum(1.0, max_shift / jnp.maximum(mag, 1e-30))
    return jnp.where(fluid[:, None], dr, 0.0)
