"""Cell-sorted ("sorted-hash") neighbour list with fixed capacity.

The simulation domain is covered by a regular grid of cubic cells whose edge
``cell_size`` is at least the cutoff, so every neighbour of a particle lies in
its own cell or one of the ``3**dim - 1`` adjacent cells.  ``build`` is pure
JAX: it is jit-able with the :class:`NeighborSpec` as a static argument and
vmap-able over ``positions`` / ``active``.  All buffers have fixed sizes taken
from the spec; when they are too small the returned list is incomplete and
``overflow`` is set, after which the host should call :func:`grow` and rebuild.

Typical host loop::

    spec = allocate(x, active, cutoff, lo, hi)
    build_jit = jax.jit(build, static_argnums=0)
    nl = build_jit(spec, x, active)
    if nl.overflow:                   # host check, e.g. once per step or chunk
        spec = grow(spec, nl)
        nl = build_jit(spec, x, active)

Units: positions, cutoff, lo, hi and cell_size are in metres.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["NeighborSpec", "NeighborList", "allocate", "build", "grow"]

# Cells are made this much larger than the cutoff so that float rounding in
# ``floor((x - lo) / cell_size)`` cannot separate a true neighbour pair by
# more than one cell.
_CELL_MARGIN = 1e-3


class NeighborSpec(NamedTuple):
    """Static (hashable) description of the grid and buffer sizes.

    All fields are plain Python ints / floats / tuples, so a spec can be passed
    as a static argument to ``jax.jit``.

    Attributes:
        dim: spatial dimension, 2 or 3.
        cutoff: neighbour radius [m]; ``j`` is a neighbour of ``i`` when
            ``|r_j - r_i| < cutoff`` (strict).
        lo: grid origin [m], tuple of ``dim`` floats (corner of cell 0).
        n_cells: number of cells per axis, tuple of ``dim`` ints.
        cell_size: cell edge length [m], ``>= cutoff``.
        cell_capacity: maximum number of particles stored per cell.
        capacity: ``K``, maximum number of neighbours stored per particle.
        short_cutoff: radius [m] of the short list (:func:`shorten`), ``<= cutoff``;
            0 when there is none.
        short_capacity: ``Ks``, neighbours stored per particle in the short list (0: none).
    """

    dim: int
    cutoff: float
    lo: tuple
    n_cells: tuple
    cell_size: float
    cell_capacity: int
    capacity: int
    short_cutoff: float = 0.0
    short_capacity: int = 0


class NeighborList(NamedTuple):
    """Result of :func:`build` (a pytree of arrays).

    With ``N`` particles and ``K = spec.capacity`` (leading batch axes are
    added when ``build`` is vmapped):

    Attributes:
        idx: ``(N, K)`` int32 neighbour indices.  Valid entries come first in
            each row (in cell order), the rest is padded with the sentinel
            ``N``.
        count: ``(N,)`` int32 true number of neighbours found; may exceed
            ``K`` on overflow (then only the first ``K`` are stored).
        max_cell: ``()`` int32 largest cell occupancy seen.
        overflow: ``()`` bool, true when ``any(count > K)`` or
            ``max_cell > cell_capacity``; the list is then incomplete.
    """

    idx: jax.Array
    count: jax.Array
    max_cell: jax.Array
    overflow: jax.Array


# --------------------------------------------------------------------------
# host side
# --------------------------------------------------------------------------


def _sized(value: int, factor: float, minimum: int) -> int:
    """``max(minimum, ceil(value * factor))`` as a Python int."""
    return max(int(minimum), int(math.ceil(float(value) * float(factor))))


def allocate(positions, active, cutoff, lo, hi, *, capacity_factor=1.3,
             min_capacity=8, short_cutoff=0.0) -> NeighborSpec:
    """Make a :class:`NeighborSpec` sized for the given configuration (host).

    The grid covers the box ``[lo, hi]`` plus one cell of margin on each side;
    ``cell_size = cutoff * (1 + 1e-3)``.  ``cell_capacity`` and ``capacity``
    are the actual maximum cell occupancy / neighbour count of the active
    particles, times ``capacity_factor`` (rounded up), and at least
    ``min_capacity``.

    Args:
        positions: ``(N, D)`` float particle positions [m].
        active: ``(N,)`` bool, which rows are real particles.
        cutoff: neighbour radius [m], > 0.
        lo, hi: ``(D,)`` lower / upper corners of the box the grid must
            cover [m].
        capacity_factor: head-room multiplier for both capacities.
        min_capacity: lower bound for both capacities.
        short_cutoff: radius [m] of a short list (0 < short_cutoff < cutoff), sized the same
            way; 0 for none.

    Returns:
        The spec (all fields plain Python values).
    """
    positions = np.asarray(positions)
    active = np.asarray(active, dtype=bool)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(f"positions must be (N, 2) or (N, 3), got {positions.shape}")
    dim = positions.shape[1]
    if active.shape != positions.shape[:1]:
        raise ValueError(f"active must be ({positions.shape[0]},), got {active.shape}")
    cutoff = float(cutoff)
    if not cutoff > 0.0:
        raise ValueError(f"cutoff must be > 0, got {cutoff}")
    lo = np.asarray(lo, dtype=np.float64).reshape(dim)
    hi = np.asarray(hi, dtype=np.float64).reshape(dim)
    if np.any(hi < lo):
        raise ValueError(f"need hi >= lo, got lo={lo}, hi={hi}")

    cell_size = cutoff * (1.0 + _CELL_MARGIN)
    n_cells = tuple(int(math.ceil((h - l) / cell_size)) + 2 for l, h in zip(lo, hi))
    grid_lo = tuple(float(l - cell_size) for l in lo)

    spec = NeighborSpec(dim=dim, cutoff=cutoff, lo=grid_lo, n_cells=n_cells,
                        cell_size=cell_size, cell_capacity=1, capacity=1)
    max_cell, max_count = _host_maxima(spec, positions[active])
    spec = spec._replace(
        cell_capacity=_sized(max_cell, capacity_factor, min_capacity),
        capacity=_sized(max_count, capacity_factor, min_capacity),
    )
    short_cutoff = float(short_cutoff)
    if 0.0 < short_cutoff < cutoff:
        _, short_count = _host_maxima(spec._replace(cutoff=short_cutoff), positions[active])
        spec = spec._replace(short_cutoff=short_cutoff,
                             short_capacity=min(spec.capacity, _sized(short_count, capacity_factor, min_capacity)))
    return spec


def _host_maxima(spec: NeighborSpec, x: np.ndarray, chunk: int = 1 << 15) -> tuple:
    """Exact (max cell occupancy, max neighbour count) of positions ``x`` (M, D).

    numpy version of :func:`build`'s cell search (no JAX compile on the host
    path); ``x`` holds only active particles.
    """
    if len(x) == 0:
        return 0, 0
    x = np.asarray(x, dtype=np.float64)
    n_cells = np.asarray(spec.n_cells)
    n_total = int(np.prod(n_cells))
    stride = np.asarray(strides(spec.n_cells))
    coords = np.floor((x - np.asarray(spec.lo)) / spec.cell_size)
    coords = np.clip(np.nan_to_num(coords), 0, n_cells - 1).astype(np.int64)
    cid = coords @ stride
    order = np.argsort(cid, kind="stable")
    occupancy = np.bincount(cid, minlength=n_total)
    start = np.cumsum(occupancy) - occupancy
    cap = int(occupancy.max())
    slot = np.arange(cap)
    filled = slot < occupancy[:, None]
    table = np.where(filled, order[np.minimum(start[:, None] + slot, len(x) - 1)], -1)
    table = np.concatenate([table, np.full((1, cap), -1)])  # empty cell n_total
    pos = np.concatenate([x, np.zeros((1, spec.dim))])      # row -1 -> dummy
    offsets = np.array(list(itertools.product((-1, 0, 1), repeat=spec.dim)))
    max_count = 0
    for lo_i in range(0, len(x), chunk):
        sl = slice(lo_i, lo_i + chunk)
        count = np.zeros(len(x[sl]), dtype=np.int64)
        for off in offsets:
            nc = coords[sl] + off
            inside = np.all((nc >= 0) & (nc < n_cells), axis=1)
            cand = table[np.where(inside, nc @ stride, n_total)]  # (chunk, cap)
            with np.errstate(invalid="ignore"):  # inf - inf for escaped particles
                d2 = np.sum((pos[cand] - x[sl, None, :]) ** 2, axis=-1)
            self_ = cand == np.arange(lo_i, lo_i + len(count))[:, None]
            count += np.sum((cand >= 0) & ~self_ & (d2 < spec.cutoff ** 2), axis=1)
        max_count = max(max_count, int(count.max()))
    return cap, max_count


def grow(spec: NeighborSpec, nl: NeighborList, factor=1.5, short_max=None) -> NeighborSpec:
    """Return a spec with larger buffers after an overflow (host).

    Only ``nl.count`` and ``nl.max_cell`` are read (``idx`` / ``overflow`` may
    be ``None``, e.g. a list rebuilt from per-step maxima); they may carry any
    leading batch axes (vmapped builds, scanned steps): maxima are taken over
    everything.  Overflow is detected as ``max(count) > capacity`` or
    ``max(max_cell) > cell_capacity``.  Without overflow the spec is returned
    unchanged.  Otherwise the new spec has
    ``cell_capacity >= factor * max(max_cell)`` and
    ``capacity >= factor * max(count)``; when cells overflowed the counts are
    underestimates, so the count is additionally scaled by
    ``max_cell / cell_capacity`` (capped at ``3**dim * cell_capacity``, the
    number of candidates, beyond which capacity is useless).  Capacities never
    shrink.  One call is usually enough; callers should still rebuild and
    repeat while ``overflow`` is set.  ``short_max`` (any shape): the largest
    short-list count seen (:func:`shorten`); the short capacity grows the same
    way when it is exceeded.
    """
    if spec.short_capacity and short_max is not None:
        s_max = int(np.max(np.asarray(short_max), initial=0))
        if s_max > spec.short_capacity:
            spec = spec._replace(short_capacity=_sized(s_max, factor, 1))
    max_count = int(np.max(np.asarray(nl.count), initial=0))
    max_cell = int(np.max(np.asarray(nl.max_cell), initial=0))
    cell_over = max_cell > spec.cell_capacity
    if not cell_over and max_count <= spec.capacity:
        return spec._replace(short_capacity=min(spec.short_capacity, spec.capacity))
    cell_capacity = max(spec.cell_capacity, _sized(max_cell, factor, 1))
    if cell_over:
        max_count = int(math.ceil(max_count * max_cell / spec.cell_capacity))
    capacity = max(spec.capacity,
                   min(_sized(max_count, factor, 1), 3 ** spec.dim * cell_capacity))
    return spec._replace(cell_capacity=cell_capacity, capacity=capacity,
                         short_capacity=min(spec.short_capacity, capacity))


# --------------------------------------------------------------------------
# device side
# --------------------------------------------------------------------------


def strides(n_cells) -> tuple:
    """Row-major strides of the cell grid (last axis fastest)."""
    out = [1] * len(n_cells)
    for d in range(len(n_cells) - 2, -1, -1):
        out[d] = out[d + 1] * int(n_cells[d + 1])
    return tuple(out)


def cell_coords(spec: NeighborSpec, positions: jax.Array) -> jax.Array:
    """``(N, D)`` int32 cell coordinates, clipped to the grid."""
    lo = jnp.asarray(spec.lo, dtype=positions.dtype)
    c = jnp.floor((positions - lo) / spec.cell_size)
    # Clip in float first so huge / inf values do not overflow the int cast.
    hi = jnp.asarray(spec.n_cells, dtype=positions.dtype) - 1
    c = jnp.clip(c, 0, hi)
    return c.astype(jnp.int32)


def _linear(spec: NeighborSpec, coords: jax.Array) -> jax.Array:
    """Row-major linear cell id of int32 cell coordinates ``(..., D)``."""
    return coords @ jnp.asarray(strides(spec.n_cells), dtype=jnp.int32)


def build(spec: NeighborSpec, positions, active) -> NeighborList:
    """Build the neighbour list (jit-able with ``spec`` static, vmap-able).

    Args:
        spec: static grid / capacity description (see :func:`allocate`).
        positions: ``(N, D)`` float32 or float64 positions [m]; the dtype is
            kept for the distance computation.  Particles outside the grid are
            clipped into the edge cells (still correct, only more crowded).
        active: ``(N,)`` bool.  Inactive particles have no neighbours (row all
            sentinel, count 0) and are no one's neighbour.

    Returns:
        :class:`NeighborList`: ``j`` is listed for ``i`` iff ``j != i``, both
        are active and ``|r_j - r_i| < spec.cutoff`` (as long as
        ``overflow`` is false).
    """
    positions = jnp.asarray(positions)
    active = jnp.asarray(active, dtype=bool)
    n, dim = positions.shape
    if dim != spec.dim:
        raise ValueError(f"positions have dim {dim}, spec has dim {spec.dim}")
    n_total = math.prod(spec.n_cells)
    cap = spec.cell_capacity
    k = spec.capacity
    sentinel = jnp.int32(n)
    if n == 0:
        return NeighborList(idx=jnp.zeros((0, k), jnp.int32),
                            count=jnp.zeros((0,), jnp.int32),
                            max_cell=jnp.int32(0), overflow=jnp.bool_(False))

    # 1. Sort particles by cell id (inactive ones, id n_total, go to the end).
    coords = cell_coords(spec, positions)  # (N, D)
    cid = jnp.where(active, _linear(spec, coords), n_total).astype(jnp.int32)
    order = jnp.argsort(cid).astype(jnp.int32)  # (N,) particle ids by cell
    sorted_cid = cid[order]

    # 2. Start and occupancy of every cell in the sorted order.
    cells = jnp.arange(n_total, dtype=jnp.int32)
    start = jnp.searchsorted(sorted_cid, cells, side="left").astype(jnp.int32)
    stop = jnp.searchsorted(sorted_cid, cells, side="right").astype(jnp.int32)
    occupancy = stop - start  # (n_total,)
    max_cell = jnp.max(occupancy, initial=0).astype(jnp.int32)

    # 3. (n_total + 1, cap) tables of particle ids (padded with the sentinel)
    #    and, per axis, of their coordinates; the extra last row is an
    #    always-empty cell used for neighbour cells outside the grid.
    slot = jnp.arange(cap, dtype=jnp.int32)
    src = jnp.minimum(start[:, None] + slot, n - 1)
    filled = slot < occupancy[:, None]
    table = jnp.where(filled, order[src], sentinel)  # (n_total, cap)
    table = jnp.concatenate([table, jnp.full((1, cap), sentinel, jnp.int32)])
    sorted_pos = positions[order]

    # 4. Candidates from the 3**dim surrounding cells (not wrapped), gathered
    #    as whole cell rows.
    offsets = jnp.asarray(list(itertools.product((-1, 0, 1), repeat=dim)), jnp.int32)
    ncoords = coords[:, None, :] + offsets  # (N, 3**D, D)
    inside = jnp.all((ncoords >= 0) & (ncoords < jnp.asarray(spec.n_cells, jnp.int32)), -1)
    ncid = jnp.where(inside, _linear(spec, ncoords), n_total)  # (N, 3**D)
    cand = table[ncid].reshape(n, -1)  # (N, M), M = 3**D * cap

    # 5. Squared distances, one axis at a time (structure-of-arrays layout is
    #    several times faster on CPU than reducing over a trailing D axis).
    r2 = jnp.zeros(cand.shape, positions.dtype)
    for d in range(dim):
        coord = jnp.concatenate([sorted_pos[src, d], jnp.zeros((1, cap), positions.dtype)])
        diff = coord[ncid].reshape(n, -1) - positions[:, d, None]
        r2 = r2 + diff * diff  # (N, M) [m^2]
    self_idx = jnp.arange(n, dtype=jnp.int32)[:, None]
    mask = ((cand != sentinel) & (cand != self_idx) & active[:, None]
            & (r2 < spec.cutoff * spec.cutoff))
    count = jnp.sum(mask, axis=1, dtype=jnp.int32)

    # 6. Compact valid candidates into the first K slots of each row
    #    (cumsum + dropping scatter: on CPU several times faster than a
    #    stable argsort / top_k of the mask).
    idx = _compact(cand, mask, k, sentinel)

    overflow = jnp.any(count > k) | (max_cell > cap)
    return NeighborList(idx=idx, count=count, max_cell=max_cell, overflow=overflow)


def _compact(cand: jax.Array, mask: jax.Array, k: int, sentinel) -> jax.Array:
    """Move the ``mask``-ed entries of each row of ``cand`` (N, M) to the front.

    Returns ``(N, k)`` int32, valid entries first (in original order), padded
    with ``sentinel``; entries beyond ``k`` are dropped.
    """
    n = cand.shape[0]
    pos = jnp.cumsum(mask, axis=1, dtype=jnp.int32) - 1
    pos = jnp.where(mask, pos, k)  # invalid -> out of bounds -> dropped
    rows = jnp.arange(n, dtype=jnp.int32)[:, None]
    out = jnp.full((n, k), sentinel, dtype=jnp.int32)
    return out.at[rows, pos].set(cand, mode="drop")


def shorten(spec: NeighborSpec, idx, r2):
    """The short list: the entries of a list (idx (N, K), squared distances r2 (N, K), m^2, at
    the current positions) closer than ``spec.short_cutoff``, compacted into
    ``spec.short_capacity`` slots.

    Operators whose kernel reaches only the short radius (number density, gradient, divergence,
    collision, shifting: re_nd) then loop over Ks slots instead of K (the list is sized for the
    Laplacian's re_lap, about (re_lap / re_nd)^D times more).  Returns (idx_s (N, Ks) int32 padded
    with the sentinel N, count (N,) int32: the true number, which exceeds Ks on overflow).
    """
    n = idx.shape[0]
    mask = (idx < n) & (r2 < spec.short_cutoff * spec.short_cutoff)
    count = jnp.sum(mask, axis=1, dtype=jnp.int32)
    return _compact(idx, mask, spec.short_capacity, jnp.int32(n)), count
