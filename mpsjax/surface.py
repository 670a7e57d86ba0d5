"""The free surface: which particles are on it (Dirichlet rows of the pressure equation) and the
pressure they are given there (docs/method.md, "Free surface")."""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import operators as ops
from .kernels import Reference


class SurfaceOptions(NamedTuple):
    """Static free-surface rules (solver.surface_*): threshold (|F| > threshold |F|0), nd_beta
    (n* < nd_beta n0), fluid and wall: the rule names of :func:`flags`; pressure: the Dirichlet
    value, 'zero' or 'hydrostatic' (:func:`value`)."""

    threshold: float
    nd_beta: float
    fluid: str
    wall: str
    pressure: str = "zero"


def flags(fvec, n_star, fluid, wall, opts: SurfaceOptions, ref: Reference):
    """(N,) bool free-surface (Dirichlet, P = 0) flags from the surface vector F (N, D) and n* (N,).

    |F| > threshold |F|0 is the vector test; n* < beta n0 the number-density test.  Fluid:
    'F_and_nd' requires both (a particle with a nearly full support is never surface, which stops
    the flicker of the row below the surface), 'F_or_nd' either, 'F' the vector test alone.
    Walls: 'F_or_nd' catches dry wall particles at the contact line and in concave corners that
    the vector test misses.  Particles with n* < 0.5 n0 (isolated, splashing) are always surface.
    """
    f_test = ops.norm(fvec, axis=1) > opts.threshold * ref.f0
    nd_test = n_star < opts.nd_beta * ref.n0_nd
    rule_f = {"F": f_test, "F_and_nd": f_test & nd_test, "F_or_nd": f_test | nd_test}[opts.fluid]
    rule_w = {"F": f_test, "F_or_nd": f_test | nd_test}[opts.wall]
    isolated = n_star < 0.5 * ref.n0_nd
    return jnp.where(fluid, rule_f, jnp.where(wall, rule_w, False)) | isolated


def value(fvec, n_star, surf_fluid, rho, g, opts: SurfaceOptions, ref: Reference, l0: float):
    """(N,) Pa, the Dirichlet value of the free-surface fluid particles, or None for P = 0 there
    (pressure 'zero').  'hydrostatic': a surface particle's centre lies half a spacing (l0, m)
    inside the volume it stands for, so it gets the hydrostatic pressure of that depth,
    rho g (l0/2) max(n_z, 0), n = F / |F| the outward surface normal (F: (N, D) surface vector);
    particles with n* < 0.5 n0 (splashes) keep 0."""
    if opts.pressure == "zero":
        return None
    nz = fvec[:, -1] / jnp.maximum(ops.norm(fvec, axis=1), 1e-30)
    ok = surf_fluid & (n_star >= 0.5 * ref.n0_nd)
    return jnp.where(ok, rho * g * 0.5 * l0 * jnp.maximum(nz, 0.0), 0.0)
