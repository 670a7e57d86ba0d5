"""Cell-aggregation multigrid: a preconditioner for the pressure equation whose CG iteration
count does not grow with resolution the way Jacobi's does.

Why: Jacobi-preconditioned CG needs iterations growing like 1/l0 (the Poisson matrix's condition
number grows like 1/l0^2), so at fine resolution the solve dominates a step (experiments/README.md,
"Cost against scene size").  The smooth part of the error, which Jacobi removes slowly, is what a
coarse grid removes cheaply.

Levels:

* level 0 is the particles: the operator of :func:`mpsjax.ppe.make_operator`, smoothed by Jacobi;
* level 1 is the neighbour list's cell grid (cells of edge >= re_lap, so that every nonzero
  A_ij joins a cell to itself or to one of its 3**D - 1 neighbours): each cell aggregates the
  *unknown* particles in it, and the level-1 matrix is the Galerkin product A_1 = P^T A P with the
  piecewise-constant prolongation P (P_iI = 1 when particle i is unknown and in cell I), stored
  as a 3**D-point stencil on the grid;
* each further level aggregates 2**D cells of the one before (again a Galerkin product, again a
  3**D-point stencil), until at most ``coarsest`` cells remain; that level is solved exactly
  (a dense Cholesky factor, rebuilt every step: the matrix moves with the particles).

One application is M^-1 r = omega D^-1 r + P V(P^T r): additive at the particle level (no
particle matvec, so it costs about one matvec), a symmetric V-cycle on the grid levels (one
Jacobi sweep before and after each scaled coarse correction).  It is a fixed linear map,
symmetric positive definite (a sum of a positive diagonal and P V P^T with V SPD), so it may
precondition CG.  Empty cells (no unknown particle) have zero rows and columns and stay at zero.

Everything is built once per step from the same pair weights as the matvec, in fixed-size
arrays: jit-able, vmap-able, and its hierarchy is outside differentiation (``stop_gradient``:
a preconditioner changes how fast CG converges, never the solution it converges to).
"""
from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import neighbors
from .operators import Pairs, gather

__all__ = ["Hierarchy", "grid_dims", "build", "apply"]

# Jacobi weight (Gershgorin: D^-1 A has its spectrum in (0, 2), so 1 converges) and the scaling of
# each grid level's coarse correction (piecewise-constant aggregation under-corrects smooth error;
# scaling by 1 < s < 2 keeps the cycle symmetric positive definite). Chosen by measurement,
# experiments/README.md ("Cost against scene size, and the multigrid preconditioner"): still water, from zero to 1e-8.
OMEGA = 1.0
COARSE_SCALE = 1.5


def _offsets(dim: int) -> np.ndarray:
    """(3**D, D) int stencil offsets in row-major order (the centre is entry 3**D // 2)."""
    return np.asarray(list(itertools.product((-1, 0, 1), repeat=dim)), np.int64)


def grid_dims(n_cells: tuple, coarsest: int = 64) -> tuple:
    """Cells per axis of every grid level: the neighbour grid, then halved (rounded up) per axis
    until at most ``coarsest`` cells. Static: a tuple of tuples."""
    dims = [tuple(int(n) for n in n_cells)]
    while math.prod(dims[-1]) > coarsest and max(dims[-1]) > 1:
        dims.append(tuple((n + 1) // 2 for n in dims[-1]))
    return tuple(dims)


def _coarsen_maps(fine: tuple, coarse: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Static index maps of a 2**D aggregation: cell (prod(fine),) -> coarse cell, and stencil
    entry (prod(fine) * 3**D,) -> coarse stencil entry."""
    dim = len(fine)
    off = _offsets(dim)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in fine], indexing="ij"), -1).reshape(-1, dim)
    cidx = idx // 2
    cstr = np.asarray(neighbors.strides(coarse), np.int64)
    cell = cidx @ cstr
    # the coarse offset between the coarse cells of c and of c + o, each in {-1, 0, 1}
    co = (idx[:, None, :] + off[None]) // 2 - cidx[:, None, :]
    s = ((co + 1) * np.asarray(neighbors.strides((3,) * dim))).sum(-1)
    entry = cell[:, None] * 3**dim + s
    return cell, entry.reshape(-1)


def _neighbour_index(dims: tuple) -> tuple[np.ndarray, np.ndarray]:
    """For every cell and stencil entry, the neighbour cell's flat index (clipped into the grid)
    and whether it lies inside. Both (prod(dims), 3**D)."""
    dim = len(dims)
    off = _offsets(dim)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in dims], indexing="ij"), -1).reshape(-1, dim)
    nb = idx[:, None, :] + off[None]
    inside = np.all((nb >= 0) & (nb < np.asarray(dims)), -1)
    return np.clip(nb, 0, np.asarray(dims) - 1) @ np.asarray(neighbors.strides(dims), np.int64), inside


class Hierarchy(NamedTuple):
    """The per-step multigrid data (a pytree of arrays). cell: (N,) int32 level-1 cell of each
    particle; unknown: (N,) float 1 for the solved particles; inv_d: (N,) float, 1/A_ii (0 off the
    unknowns); stencils: per grid level but the last, (cells, 3**D) Galerkin stencils;
    inv_dc: per grid level but the last, (cells,) inverse diagonals (0 for empty cells);
    chol: (n, n) lower Cholesky factor of the coarsest level (identity on empty cells)."""

    cell: jnp.ndarray
    unknown: jnp.ndarray
    inv_d: jnp.ndarray
    stencils: tuple
    inv_dc: tuple
    chol: jnp.ndarray


def build(spec: neighbors.NeighborSpec, pos, pr: Pairs, unknown, diag, off_weight, coarsest: int = 64) -> Hierarchy:
    """The hierarchy of the operator A with A_ii = diag_i and A_ij = -off_weight_ij on the unknown
    block (rows of other particles are the identity and are left to the fine smoother).

    spec: the neighbour grid (its cells are level 1); pos: (N, D) m, the particles' positions;
    pr: the pair table of the operator, or its neighbour indices alone ((N, K) int, the sentinel N
    for empty slots: e.g. the restricted system of :func:`mpsjax.ppe.restrict`); unknown: (N,)
    bool; diag: (N,) float; off_weight: (N, K) float, c w_ij u_j (0 towards non-unknowns and in
    empty slots).
    """
    j = pr.j if isinstance(pr, Pairs) else pr
    dim = pos.shape[1]
    ns = 3**dim
    dims = grid_dims(spec.n_cells, coarsest)
    coords = neighbors.cell_coords(spec, pos)  # (N, D) int32
    cell = coords @ jnp.asarray(neighbors.strides(dims[0]), jnp.int32)  # the list's own cell ids
    unk = unknown.astype(diag.dtype)
    off = jnp.clip(gather(coords, j) - coords[:, None, :], -1, 1)  # sentinel: weight 0 anyway
    s = jnp.sum((off + 1) * jnp.asarray(neighbors.strides((3,) * dim), jnp.int32), -1)
    n1 = math.prod(dims[0])
    a = jnp.zeros((n1 * ns,), diag.dtype)
    a = a.at[(cell[:, None] * ns + s).reshape(-1)].add((-off_weight * unk[:, None]).reshape(-1))
    a = a.at[cell * ns + ns // 2].add(unk * diag)
    stencils, inv_dc = [], []
    for lv in range(len(dims) - 1):
        st = a.reshape(-1, ns)
        stencils.append(st)
        inv_dc.append(_inv(st[:, ns // 2]))
        _, entry = _coarsen_maps(dims[lv], dims[lv + 1])
        a = jnp.zeros((math.prod(dims[lv + 1]) * ns,), diag.dtype).at[jnp.asarray(entry)].add(a)
    st = a.reshape(-1, ns)
    nbr, inside = _neighbour_index(dims[-1])
    n = st.shape[0]
    rows = np.repeat(np.arange(n), ns)
    dense = jnp.zeros((n, n), diag.dtype).at[rows, nbr.reshape(-1)].add(jnp.where(jnp.asarray(inside), st, 0.0).reshape(-1))
    empty = st[:, ns // 2] <= 0
    dense = jnp.where(jnp.diag(empty), 1.0, dense)
    chol = jnp.linalg.cholesky(dense)
    # a coarsest matrix too ill-conditioned for the precision (NaN factor) falls back to its
    # diagonal: a weaker preconditioner, never a NaN one (CG would stop on it and call it converged)
    chol = jnp.where(jnp.all(jnp.isfinite(chol)), chol, jnp.diag(jnp.sqrt(jnp.abs(jnp.diag(dense)))))
    h = Hierarchy(cell, unk, _inv(jnp.where(unknown, diag, 0.0)), tuple(stencils), tuple(inv_dc), chol)
    return jax.tree_util.tree_map(jax.lax.stop_gradient, h)


def _inv(d):
    return jnp.where(d > 0, 1.0 / jnp.where(d > 0, d, 1.0), 0.0)


def _stencil_matvec(st, x, dims: tuple):
    """y = A x on a grid level: st (cells, 3**D), x (cells,)."""
    dim = len(dims)
    xp = jnp.pad(x.reshape(dims), 1)
    y = jnp.zeros(dims, x.dtype)
    for k, o in enumerate(_offsets(dim)):
        sl = tuple(slice(1 + oi, 1 + oi + n) for oi, n in zip(o, dims))
        y = y + st[:, k].reshape(dims) * xp[sl]
    return y.reshape(-1)


def apply(h: Hierarchy, r, dims: tuple):
    """z = M^-1 r = omega D^-1 r + P V(P^T r): the fine level is additive (Jacobi plus the
    prolonged coarse correction of the restricted residual, no fine matvec: a third of the cost
    of a multiplicative fine level for 1.3-1.4 times its iterations, measured), the grid levels
    are symmetric V-cycles with an exact coarsest solve. r: (N,); dims: the static
    :func:`grid_dims` of the hierarchy. Rows of non-unknown particles get z = r (identity rows)."""
    n1 = math.prod(dims[0])

    def grid_cycle(lv, rc):
        if lv == len(dims) - 1:
            return jax.scipy.linalg.cho_solve((h.chol, True), rc)
        st, inv_d = h.stencils[lv], h.inv_dc[lv]
        x = OMEGA * inv_d * rc
        res = rc - _stencil_matvec(st, x, dims[lv])
        cmap, _ = _coarsen_maps(dims[lv], dims[lv + 1])
        cmap = jnp.asarray(cmap)
        rcc = jax.ops.segment_sum(res, cmap, math.prod(dims[lv + 1]))
        x = x + COARSE_SCALE * grid_cycle(lv + 1, rcc)[cmap]
        return x + OMEGA * inv_d * (rc - _stencil_matvec(st, x, dims[lv]))

    rc = jax.ops.segment_sum(r * h.unknown, h.cell, n1)
    x = OMEGA * h.inv_d * r + grid_cycle(0, rc)[h.cell] * h.unknown
    return x * h.unknown + (1.0 - h.unknown) * r
