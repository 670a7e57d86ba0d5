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
        spec = grow(spec, demand_of(nl))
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

__all__ = ["Demand", "NeighborSpec", "NeighborList", "allocate", "build", "compact", "demand_of", "grow", "overflows", "short",
           "stale", "update"]

# Cells are made this much larger than the cutoff so that float rounding in
# ``floor((x - lo) / cell_size)`` cannot separate a true neighbour pair by
# more than one cell.
_CELL_MARGIN = 1e-3
# Head-room of lap_capacity (the pressure matrix's compacted columns): its count is measured every
# step and regrown on overflow, and every slot costs in each CG iteration, so it is sized tighter.
LAP_FACTOR = 1.1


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
        short_cutoff: radius [m] of the short list, ``<= cutoff``; 0 when there is none.
        short_capacity: ``Ks`` (0: none). With a short list each row of ``idx`` is split in two
            sections: slots ``[0, Ks)`` hold the neighbours closer than ``short_cutoff + skin``
            (the short list, :func:`short`: the operators whose kernel reaches only the short
            radius loop over Ks slots), slots ``[Ks, K)`` the others; each section has its valid
            entries first.
        lap_capacity: ``Kl``, the most neighbours closer than ``cutoff - skin`` a particle may
            have (the columns of the pressure matrix, compacted every step by
            :func:`mpsjax.ppe.restrict`); 0: not used.
        skin: the part of ``cutoff`` [m] that is margin (a Verlet skin): a list built at
            positions r0 holds every pair closer than ``cutoff - skin`` (and its short section
            every pair closer than ``short_cutoff``) at any positions r with
            ``max |r - r0| <= skin / 2`` (:func:`stale`, :func:`update`). 0: no reuse, a list is
            valid only at the positions it was built at.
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
    skin: float = 0.0
    lap_capacity: int = 0


class NeighborList(NamedTuple):
    """Result of :func:`build` (a pytree of arrays).

    With ``N`` particles and ``K = spec.capacity`` (leading batch axes are
    added when ``build`` is vmapped):

    Attributes:
        idx: ``(N, K)`` int32 neighbour indices.  Valid entries come first in
            each row (in cell order; in each of the two sections when the spec has a short
            list), the rest is padded with the sentinel ``N``.
        count: ``(N,)`` int32 true number of neighbours found; may exceed
            ``K`` on overflow (then only the first ``K`` are stored).
        max_cell: ``()`` int32 largest cell occupancy seen.
        overflow: ``()`` bool, :func:`overflows` of the build's :class:`Demand`: a section or a
            cell is too small; the list is then incomplete.
        ref: ``(N, D)`` the positions [m] it was built at (for the skin test of
            :func:`stale`).
        near: ``(N,)`` int32 true number of neighbours closer than ``short_cutoff + skin``
            (0 without a short list).
    """

    idx: jax.Array
    count: jax.Array
    max_cell: jax.Array
    overflow: jax.Array
    ref: jax.Array | None = None
    near: jax.Array | None = None


# --------------------------------------------------------------------------
# host side
# --------------------------------------------------------------------------


def _sized(value: int, factor: float, minimum: int) -> int:
    """``max(minimum, ceil(value * factor))`` as a Python int."""
    return max(int(minimum), int(math.ceil(float(value) * float(factor))))


def allocate(positions, active, cutoff, lo, hi, *, capacity_factor=1.3,
             min_capacity=8, short_cutoff=0.0, skin=0.0) -> NeighborSpec:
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
        skin: the margin [m] included in ``cutoff`` (0 <= skin < cutoff): see
            :class:`NeighborSpec`.  A short list needs short_cutoff + skin < cutoff (else none).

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

    skin = float(skin)
    if not 0.0 <= skin < cutoff:
        raise ValueError(f"skin must be in [0, cutoff = {cutoff}), got {skin}")
    short_cutoff = float(short_cutoff)
    if not short_cutoff + skin < cutoff:
        short_cutoff = 0.0
    spec = NeighborSpec(dim=dim, cutoff=cutoff, lo=grid_lo, n_cells=n_cells,
                        cell_size=cell_size, cell_capacity=1, capacity=1, skin=skin)
    cuts = (cutoff, short_cutoff + skin) if short_cutoff > 0.0 else (cutoff, cutoff)
    max_cell, counts = _host_counts(spec, positions[active], cuts + (cutoff - skin,))
    spec = spec._replace(cell_capacity=_sized(max_cell, capacity_factor, min_capacity),
                         lap_capacity=_sized(counts[2].max(initial=0), LAP_FACTOR, min_capacity))
    if short_cutoff > 0.0:
        ks = _sized(counts[1].max(initial=0), capacity_factor, min_capacity)
        kf = _sized((counts[0] - counts[1]).max(initial=0), capacity_factor, min_capacity)
        return spec._replace(capacity=ks + kf, short_cutoff=short_cutoff, short_capacity=ks)
    return spec._replace(capacity=_sized(counts[0].max(initial=0), capacity_factor, min_capacity))


def _host_counts(spec: NeighborSpec, x: np.ndarray, cutoffs: tuple, chunk: int = 1 << 15) -> tuple:
    """(max cell occupancy, per-cutoff (M,) int neighbour counts) of positions ``x`` (M, D)
    (each cutoff <= spec.cutoff, strict ``<``).

    numpy version of :func:`build`'s cell search (no JAX compile on the host
    path); ``x`` holds only active particles.
    """
    if len(x) == 0:
        return 0, tuple(np.zeros(0, np.int64) for _ in cutoffs)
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
    counts = tuple(np.zeros(len(x), np.int64) for _ in cutoffs)
    for lo_i in range(0, len(x), chunk):
        sl = slice(lo_i, lo_i + chunk)
        for off in offsets:
            nc = coords[sl] + off
            inside = np.all((nc >= 0) & (nc < n_cells), axis=1)
            cand = table[np.where(inside, nc @ stride, n_total)]  # (chunk, cap)
            with np.errstate(invalid="ignore"):  # inf - inf for escaped particles
                d2 = np.sum((pos[cand] - x[sl, None, :]) ** 2, axis=-1)
            ok = (cand >= 0) & (cand != np.arange(lo_i, lo_i + len(x[sl]))[:, None])
            for c, cut in zip(counts, cutoffs):
                c[sl] += np.sum(ok & (d2 < cut ** 2), axis=1)
    return cap, counts


class Demand(NamedTuple):
    """What the particles asked of the neighbour buffers (int, any leading axes: steps, members;
    :func:`overflows` and :func:`grow` take the maxima over all of them).

    neighbors: the largest neighbour count; cell: the largest cell occupancy; short: the largest
    count of the short section (``NeighborList.near``; 0 without a short list); far: the largest
    count outside it (``count - near``); lap: the most nonzero off-diagonal entries in a row of
    the pressure matrix (0 where the matrix is not compacted)."""

    neighbors: jax.Array
    cell: jax.Array
    short: jax.Array
    far: jax.Array
    lap: jax.Array


def demand_of(nl: NeighborList, lap=0) -> Demand:
    """The :class:`Demand` of one list (device or host arrays), with the pressure matrix's ``lap``."""
    near = nl.near if nl.near is not None else jnp.zeros_like(nl.count)
    return Demand(jnp.max(nl.count), nl.max_cell, jnp.max(near), jnp.max(nl.count - near), jnp.asarray(lap, jnp.int32))


def overflows(spec: NeighborSpec, d: Demand):
    """Whether demand ``d`` exceeds a buffer of ``spec``: the one test of an overflow (a list
    built under it is incomplete; jax-md's ``did_buffer_overflow``).  Elementwise over ``d``'s
    axes (jnp or numpy arrays)."""
    if spec.short_capacity:
        over = (d.short > spec.short_capacity) | (d.far > spec.capacity - spec.short_capacity)
    else:
        over = d.neighbors > spec.capacity
    over = over | (d.cell > spec.cell_capacity)
    if spec.lap_capacity:
        over = over | (d.lap > spec.lap_capacity)
    return over


def grow(spec: NeighborSpec, d: Demand, factor=1.5) -> NeighborSpec:
    """Return a spec with larger buffers after an overflow (host): where an overflow is handled.

    ``d`` may carry any leading axes (scanned steps, members; entries of members that are not to
    count set to 0): maxima are taken over everything.  Without overflow (:func:`overflows`) the
    spec is returned unchanged.  Otherwise each overflowing size becomes ``factor`` times the
    largest seen (``cell_capacity`` from ``d.cell``); when cells overflowed the counts are
    underestimates, so they are additionally scaled by ``d.cell / cell_capacity`` (capped at
    ``3**dim * cell_capacity``, the number of candidates, beyond which capacity is useless).
    Capacities never shrink.  One call is usually enough; callers still rebuild and repeat while
    the demand overflows.  ``lap_capacity`` grows the same way when ``d.lap`` exceeds it.
    """
    mx = lambda a: int(np.max(np.asarray(a), initial=0))  # noqa: E731
    if spec.lap_capacity and mx(d.lap) > spec.lap_capacity:
        spec = spec._replace(lap_capacity=_sized(mx(d.lap), factor, 1))
    max_count, max_cell = mx(d.neighbors), mx(d.cell)
    cell_over = max_cell > spec.cell_capacity
    if spec.short_capacity:
        ks, kf = spec.short_capacity, spec.capacity - spec.short_capacity
        sections = [(mx(d.short), ks), (mx(d.far), kf)]
    else:
        sections = [(max_count, spec.capacity)]
    if not cell_over and all(c <= k for c, k in sections):
        return spec
    # something overflowed: every buffer gets head-room for what was seen
    cell_capacity = max(spec.cell_capacity, _sized(max_cell, factor, 1))
    limit = 3 ** spec.dim * cell_capacity
    sizes = []
    for count, cap in sections:
        if cell_over:  # counts from overflowed cells are underestimates
            count = int(math.ceil(count * max_cell / spec.cell_capacity))
        sizes.append(max(cap, min(_sized(count, factor, 1), limit)) if (cell_over or count > cap) else cap)
    if spec.short_capacity:
        return spec._replace(cell_capacity=cell_capacity, capacity=sizes[0] + sizes[1], short_capacity=sizes[0])
    return spec._replace(cell_capacity=cell_capacity, capacity=sizes[0])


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


def _cell_table(spec: NeighborSpec, positions, active):
    """The particles sorted into cells: table (n_cells + 1, cap) int32 particle ids per cell,
    padded with the sentinel N (the extra last row: an always-empty cell for neighbour cells
    outside the grid); coords (N, D) each particle's cell; order (N,) particle ids by cell
    (inactive ones, cell id n_cells, last); src (n_cells, cap) their positions in that order;
    max_cell () the largest occupancy."""
    n = positions.shape[0]
    n_total = math.prod(spec.n_cells)
    cap = spec.cell_capacity
    coords = cell_coords(spec, positions)  # (N, D)
    cid = jnp.where(active, _linear(spec, coords), n_total).astype(jnp.int32)
    order = jnp.argsort(cid).astype(jnp.int32)  # (N,) particle ids by cell
    sorted_cid = cid[order]
    cells = jnp.arange(n_total, dtype=jnp.int32)
    start = jnp.searchsorted(sorted_cid, cells, side="left").astype(jnp.int32)
    stop = jnp.searchsorted(sorted_cid, cells, side="right").astype(jnp.int32)
    occupancy = stop - start  # (n_total,)
    max_cell = jnp.max(occupancy, initial=0).astype(jnp.int32)
    slot = jnp.arange(cap, dtype=jnp.int32)
    src = jnp.minimum(start[:, None] + slot, n - 1)
    filled = slot < occupancy[:, None]
    table = jnp.where(filled, order[src], jnp.int32(n))  # (n_total, cap)
    table = jnp.concatenate([table, jnp.full((1, cap), jnp.int32(n), jnp.int32)])
    return table, coords, order, src, max_cell


def _candidates(spec: NeighborSpec, positions, table, coords, order, src):
    """Candidates from the 3**D surrounding cells (not wrapped), gathered as whole cell rows:
    cand (N, M) int32 ids, M = 3**D cap, and r2 (N, M) their squared distances, m^2, summed one
    axis at a time (structure-of-arrays: several times faster on CPU than reducing a trailing D)."""
    n, dim = positions.shape
    cap = spec.cell_capacity
    n_total = math.prod(spec.n_cells)
    sorted_pos = positions[order]
    offsets = jnp.asarray(list(itertools.product((-1, 0, 1), repeat=dim)), jnp.int32)
    ncoords = coords[:, None, :] + offsets  # (N, 3**D, D)
    inside = jnp.all((ncoords >= 0) & (ncoords < jnp.asarray(spec.n_cells, jnp.int32)), -1)
    ncid = jnp.where(inside, _linear(spec, ncoords), n_total)  # (N, 3**D)
    cand = table[ncid].reshape(n, -1)  # (N, M)
    r2 = jnp.zeros(cand.shape, positions.dtype)
    for d in range(dim):
        coord = jnp.concatenate([sorted_pos[src, d], jnp.zeros((1, cap), positions.dtype)])
        diff = coord[ncid].reshape(n, -1) - positions[:, d, None]
        r2 = r2 + diff * diff  # (N, M) [m^2]
    return cand, r2


def _pack(spec: NeighborSpec, cand, r2, mask, count):
    """(idx (N, K), near (N,)): the valid candidates (mask (N, M)) compacted into the first K
    slots of each row or, with a short list, the near ones (closer than short_cutoff + skin)
    into the first Ks and the others into the rest; entries past a capacity are dropped
    (cumsum + dropping scatter: on CPU several times faster than a stable argsort / top_k)."""
    n = cand.shape[0]
    k, ks = spec.capacity, spec.short_capacity
    sentinel = jnp.int32(n)
    if not ks:
        (idx,) = compact((cand,), mask, k, (sentinel,))
        return idx, jnp.zeros_like(count)
    rs = spec.short_cutoff + spec.skin
    near_mask = mask & (r2 < rs * rs)
    near = jnp.sum(near_mask, axis=1, dtype=jnp.int32)
    far_mask = mask & ~near_mask
    pn = jnp.cumsum(near_mask, axis=1, dtype=jnp.int32) - 1
    pf = ks + jnp.cumsum(far_mask, axis=1, dtype=jnp.int32) - 1
    pos = jnp.where(near_mask & (pn < ks), pn, jnp.where(far_mask & (pf < k), pf, k))
    rows = jnp.arange(n, dtype=jnp.int32)[:, None]
    idx = jnp.full((n, k), sentinel, jnp.int32).at[rows, pos].set(cand, mode="drop")
    return idx, near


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
    sentinel = jnp.int32(n)
    if n == 0:
        return NeighborList(idx=jnp.zeros((0, spec.capacity), jnp.int32),
                            count=jnp.zeros((0,), jnp.int32),
                            max_cell=jnp.int32(0), overflow=jnp.bool_(False), ref=positions,
                            near=jnp.zeros((0,), jnp.int32))

    table, coords, order, src, max_cell = _cell_table(spec, positions, active)
    cand, r2 = _candidates(spec, positions, table, coords, order, src)
    self_idx = jnp.arange(n, dtype=jnp.int32)[:, None]
    mask = ((cand != sentinel) & (cand != self_idx) & active[:, None]
            & (r2 < spec.cutoff * spec.cutoff))
    count = jnp.sum(mask, axis=1, dtype=jnp.int32)
    idx, near = _pack(spec, cand, r2, mask, count)
    overflow = overflows(spec, Demand(jnp.max(count), max_cell, jnp.max(near), jnp.max(count - near), jnp.int32(0)))
    return NeighborList(idx=idx, count=count, max_cell=max_cell, overflow=overflow,
                        ref=jax.lax.stop_gradient(positions), near=near)


def stale(spec: NeighborSpec, nl: NeighborList, positions, active) -> jax.Array:
    """``()`` bool: whether ``nl`` may miss a pair closer than ``cutoff - skin`` at
    ``positions`` (N, D) [m], i.e. some active particle moved more than ``skin / 2`` since the
    build (two particles approach by at most twice that).  Always true without a skin."""
    if spec.skin <= 0.0:
        return jnp.asarray(True)
    d = positions - nl.ref
    d2 = jnp.sum(d * d, axis=-1)
    moved = jnp.max(jnp.where(active, d2, 0.0), initial=0.0)
    return ~(moved <= (0.5 * spec.skin) ** 2)  # NaN positions count as stale


def update(spec: NeighborSpec, nl: NeighborList, positions, active, axis_name=None):
    """``(list, rebuilt)``: ``nl`` kept where it is still valid at ``positions`` (:func:`stale`),
    else rebuilt there (:func:`build`); rebuilt: ``()`` bool.

    Under ``jax.vmap`` a batched test would make ``lax.cond`` evaluate both branches for every
    member; give the vmapped axis' ``axis_name`` and the members rebuild together, when any of
    them needs it, so that the build is skipped for real."""
    need = stale(spec, nl, positions, active)
    if spec.skin <= 0.0:
        return build(spec, positions, active), need
    if axis_name is not None:
        need = jax.lax.pmax(need.astype(jnp.int32), axis_name) > 0
    new = jax.lax.cond(need, lambda: build(spec, positions, active), lambda: nl)
    return new, need


def compact(arrays: tuple, mask: jax.Array, k: int, fills: tuple) -> tuple:
    """Move the ``mask``-ed entries of each row of every array in ``arrays`` (each (N, M)) to the
    front of k slots, in their order, the rest filled with the matching entry of ``fills``;
    entries beyond k are dropped. One cumulative sum serves them all. Returns a tuple of (N, k)."""
    n = mask.shape[0]
    pos = jnp.cumsum(mask, axis=1, dtype=jnp.int32) - 1
    pos = jnp.where(mask, pos, k)  # invalid -> out of bounds -> dropped
    rows = jnp.arange(n, dtype=jnp.int32)[:, None]
    return tuple(jnp.full((n, k), f, a.dtype).at[rows, pos].set(a, mode="drop") for a, f in zip(arrays, fills))


def short(spec: NeighborSpec, idx):
    """The short section of a list's table idx (N, K): (N, Ks) (the whole table without a short
    list)."""
    return idx[:, :spec.short_capacity] if spec.short_capacity else idx
