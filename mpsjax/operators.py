"""MPS particle-interaction models (docs/method.md, "Operators") over a padded neighbour table.

All functions are pure and jit/vmap-able.  ``Pairs`` holds the pair geometry of one neighbour
table at one set of positions; every operator reads from it, so distances and weights are
computed once per step.  Neighbour index N (the sentinel) marks an empty slot.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .kernels import weight, weight_derivative


def gather(x, j):
    """x[j] with the sentinel index N (== len(x)) reading 0. x: (N, ...); j: (N, K) int."""
    return x.at[j].get(mode="fill", fill_value=0)


def norm(x, axis=-1, keepdims=False):
    """Euclidean norm along ``axis`` with a derivative of 0 (not NaN) at x = 0, so that zero
    vectors (solids' shift, a particle at rest) keep jvp/grad finite."""
    s = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


class Pairs(NamedTuple):
    """Pair geometry. j: (N, K) neighbour index; valid: (N, K) bool; rij: tuple of D arrays (N, K),
    the components of r_j - r_i, m (one array per axis: a trailing D axis is several times slower
    to gather and reduce on CPU); r2: (N, K) |r_ij|^2, m^2 (a large finite value where invalid);
    w_nd, w_lap: (N, K) kernel weights at re_nd and re_lap (0 where invalid)."""

    j: jnp.ndarray
    valid: jnp.ndarray
    rij: tuple
    r2: jnp.ndarray
    w_nd: jnp.ndarray
    w_lap: jnp.ndarray


def pairs(pos, idx, re_nd, re_lap, dtype=None) -> Pairs:
    """Pair geometry of positions pos (N, D), m, over the neighbour table idx (N, K); radii in m.
    dtype: the pair work's dtype (default pos's).  The differences r_j - r_i are taken in pos's
    dtype and then cast, so float64 positions keep their precision in a float32 pair table (the
    'mixed' precision: a difference of two nearby float64 positions is exact to float32's
    relative precision of l0, where two float32 positions 1 m from the origin carry 6e-8 m each)."""
    n = pos.shape[0]
    dtype = pos.dtype if dtype is None else jnp.dtype(dtype)
    valid = idx < n
    rij = tuple((gather(pos[:, d], idx) - pos[:, d, None]).astype(dtype) for d in range(pos.shape[1]))
    r2 = rij[0] * rij[0]
    for c in rij[1:]:
        r2 = r2 + c * c
    r2 = jnp.where(valid, r2, jnp.asarray((re_lap * 10) ** 2, dtype))
    r = jnp.sqrt(r2)
    w_nd = jnp.where(valid, weight(r, re_nd), 0.0).astype(dtype)
    w_lap = jnp.where(valid, weight(r, re_lap), 0.0).astype(dtype)
    return Pairs(idx, valid, rij, r2, w_nd, w_lap)


def field(pr: Pairs, x):
    """x cast to the pair work's dtype (a no-op where they agree): every operator gathers its
    field in that dtype, so a float64 state's pair sums run in float32 under 'mixed' precision."""
    return jnp.asarray(x, pr.r2.dtype)


def head(pr: Pairs, k: int) -> Pairs:
    """The first k slots of every row of pr (the short section of a split neighbour list,
    :func:`mpsjax.neighbors.short`): the same geometry, not recomputed."""
    return Pairs(pr.j[:, :k], pr.valid[:, :k], tuple(c[:, :k] for c in pr.rij), pr.r2[:, :k], pr.w_nd[:, :k],
                 pr.w_lap[:, :k])


def differences(pr: Pairs, u):
    """The pair differences u_j - u_i of a vector field u (N, D), one (N, K) array per axis (a
    tuple), in the pairs' dtype."""
    u = field(pr, u)
    return tuple(gather(u[:, d], pr.j) - u[:, d, None] for d in range(u.shape[1]))


def dot_rij(pr: Pairs, v):
    """(N, K) sum_d v_d r_ij,d for a tuple v of D arrays (N, K)."""
    out = v[0] * pr.rij[0]
    for a, c in zip(v[1:], pr.rij[1:]):
        out = out + a * c
    return out


def sum_rij(pr: Pairs, coef):
    """(N, D) sum_j coef_ij r_ij for coef (N, K)."""
    return jnp.stack([jnp.sum(coef * c, axis=1) for c in pr.rij], axis=1)


def number_density(pr: Pairs, mask_j=None):
    """n_i = sum_j W(r_ij, re_nd) over neighbours (optionally only where mask_j (N, K)). (N,)."""
    w = pr.w_nd if mask_j is None else pr.w_nd * mask_j
    return jnp.sum(w, axis=1)


def density_rate(pr: Pairs, u, re: float):
    """The rate of change of the number density along the velocity field u (N, D), m/s, (N,) 1/s:
    Dn_i/Dt = sum_j W'(r_ij) (r_ij . u_ij) / r_ij over neighbours inside re (m; the number
    density's, re_nd), W' the derivative of the package's kernel (:func:`mpsjax.kernels.weight_derivative`):
    the exact time derivative of :func:`number_density` when the particles move with u.  It is
    the higher-order source of Khayyer & Gotoh (2009), who write it for W = re/r - 1 as
    -sum_j (re / r_ij^3) (r_ij . u_ij)."""
    r = jnp.sqrt(pr.r2)
    dw = jnp.where(pr.valid, weight_derivative(r, re), 0.0)
    return jnp.sum(dw / r * dot_rij(pr, differences(pr, u)), axis=1)


def surface_vector(pr: Pairs, dim: int, n0: float):
    """F_i = (D / n0) sum_j (r_i - r_j) / r_ij W(r_ij, re_nd). (N, D), unitless."""
    inv_r = 1.0 / jnp.sqrt(pr.r2)
    return -(dim / n0) * sum_rij(pr, pr.w_nd * inv_r)


def divergence(pr: Pairs, u, dim: int, n0: float):
    """<div u>_i = (D / n0) sum_j (u_j - u_i) . r_ij / r_ij^2 W. u: (N, D), m/s. Returns (N,), 1/s."""
    return (dim / n0) * jnp.sum(dot_rij(pr, differences(pr, u)) / pr.r2 * pr.w_nd, axis=1)


def laplacian(pr: Pairs, phi, coef: float, mask_j=None):
    """<lap phi>_i = 2D / (n0 lambda) sum_j (phi_j - phi_i) W(r_ij, re_lap); coef = 2D/(n0 lambda), 1/m^2.

    phi: (N,) or (N, D); mask_j: (N, K) which neighbours take part (default all).
    """
    w = pr.w_lap if mask_j is None else pr.w_lap * mask_j
    phi = field(pr, phi)
    if phi.ndim == 2:
        return coef * jnp.stack([jnp.sum(w * d, axis=1) for d in differences(pr, phi)], axis=1)
    return coef * jnp.sum(w * (gather(phi, pr.j) - phi[:, None]), axis=1)


def correction_matrix(pr: Pairs, mask_j, dim: int, n0: float, det_min: float):
    """Corrective matrix C_i = [ (1/n0) sum_j W r_ij (x) r_ij / r_ij^2 ]^-1 over neighbours in mask_j.

    Makes the gradient of a linear field exact for any neighbourhood (Khayyer & Gotoh 2011).
    Where det(D M_i) <= det_min (a particle with too few or collinear neighbours) it falls back to
    D * I, the uncorrected operator. Returns (N, D, D), unitless.
    """
    w = pr.w_nd * mask_j / pr.r2
    m = jnp.stack([jnp.stack([jnp.sum(w * a * b, axis=1) for b in pr.rij], -1) for a in pr.rij], -2) / n0
    eye = jnp.eye(dim, dtype=m.dtype)
    det = jnp.linalg.det(dim * m)
    ok = det > det_min
    safe = jnp.where(ok[:, None, None], m, eye / dim)
    return jnp.where(ok[:, None, None], jnp.linalg.inv(safe), dim * eye)


def pressure_gradient(pr: Pairs, p, mask_j, dim: int, n0: float, form: str, cmat=None, push_only_j=None):
    """<grad P>_i over neighbours in mask_j (N, K). p: (N,), Pa. Returns (N, D), Pa/m.

    form: 'sum' -> (P_j + P_i); 'diff' -> (P_j - P_i); 'min' -> (P_j - Phat_i), Phat_i the minimum of
    P over i and its masked neighbours (Koshizuka); 'cmps' -> (P_i + P_j) - (Phat_i + Phat_j)
    (Khayyer & Gotoh 2008: antisymmetric, repulsion scaled by the local excess over the minimum).
    cmat: (N, D, D) corrective matrix, or None for the plain D / n0 operator.
    push_only_j: (N, K) bool neighbours whose pair term is clipped at 0 (they push, never pull).
    """
    p = field(pr, p)
    pj = gather(p, pr.j)
    if form == "sum":
        pair = pj + p[:, None]
    elif form == "diff":
        pair = pj - p[:, None]
    elif form in ("min", "cmps"):
        big = jnp.asarray(jnp.finfo(p.dtype).max, p.dtype)
        phat = jnp.minimum(p, jnp.min(jnp.where(mask_j * (pr.w_nd > 0), pj, big), axis=1))
        if form == "min":
            pair = pj - phat[:, None]
        else:
            pair = (pj + p[:, None]) - (gather(phat, pr.j) + phat[:, None])
    else:
        raise ValueError(f"unknown gradient form {form!r}")
    if push_only_j is not None:  # these neighbours only push i away: pair term clipped at 0
        pair = jnp.where(push_only_j, jnp.maximum(pair, 0.0), pair)
    v = sum_rij(pr, pair * pr.w_nd * mask_j / pr.r2)
    if cmat is None:
        return (dim / n0) * v
    return jnp.einsum("nab,nb->na", cmat, v) / n0


def constraint_weights(pr: Pairs, re: float, n0: float):
    """The pair vectors e_ij = W'(r_ij) r_ij / (r_ij n0), 1/m, one (N, K) array per axis (W' the
    derivative of the kernel of radius re, m): dC_i/dr_j = e_ij and dC_i/dr_i = -sum_j e_ij for the
    number-density constraint C_i = n_i / n0 - 1 (solver.laplacian = 'projection')."""
    r = jnp.sqrt(pr.r2)
    s = jnp.where(pr.valid, weight_derivative(r, re) / (r * n0), 0.0)
    return tuple(s * c for c in pr.rij)


def constraint_rate(pr: Pairs, e, v):
    """(J v)_i = sum_j (v_j - v_i) . e_ij, 1/s: the rate of C_i = n_i / n0 - 1 when the particles
    move with v (N, D), m/s (:func:`density_rate` / n0 for e of :func:`constraint_weights`)."""
    return sum(jnp.sum(dv * ek, axis=1) for dv, ek in zip(differences(pr, v), e))


def constraint_gradient(pr: Pairs, e, p):
    """(J^T P)_i = -sum_j (P_j + P_i) e_ij, (N, D) Pa/m: the adjoint of :func:`constraint_rate`,
    a (P_j + P_i) pressure gradient with the kernel's derivative (every neighbour; P (N,) Pa)."""
    p = field(pr, p)
    pair = gather(p, pr.j) + p[:, None]
    return jnp.stack([-jnp.sum(pair * ek, axis=1) for ek in e], axis=1)
