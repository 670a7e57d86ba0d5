"""Tests of the cell-sorted neighbour list (mpsjax.neighbors) against brute force."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402

from mpsjax.neighbors import NeighborList, NeighborSpec, allocate, build, grow  # noqa: E402

build_jit = jax.jit(build, static_argnums=0)
build_vmap = jax.jit(jax.vmap(build, in_axes=(None, 0, 0)), static_argnums=0)

N = 300                       # particles per configuration (fixed: one compile per spec)
CUTOFF = {2: 0.1, 3: 0.2}     # [m]
BOX = {2: (0.0, 0.0), 3: (0.0, 0.0, 0.0)}, {2: (1.0, 0.6), 3: (1.0, 0.6, 0.8)}  # lo, hi [m]


def make_config(dim, seed, n=N, frac_inactive=0.2, dtype=np.float64):
    """Random positions in the box (a few slightly outside it) and an active mask."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(BOX[0][dim]), np.array(BOX[1][dim])
    x = rng.uniform(lo - 0.05, hi + 0.05, size=(n, dim)).astype(dtype)
    active = rng.uniform(size=n) >= frac_inactive
    x[~active] = rng.uniform(-5.0, 5.0, size=(int((~active).sum()), dim))  # junk in padding rows
    return x, active


def brute_force(x, active, cutoff):
    """List of neighbour sets by the O(N^2) definition (numpy, float64)."""
    x = np.asarray(x, dtype=np.float64)
    d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    m = (d2 < cutoff * cutoff) & active[:, None] & active[None, :]
    np.fill_diagonal(m, False)
    return [set(np.flatnonzero(row).tolist()) for row in m]


def rows_as_sets(nl, n, ks=0):
    """Neighbour sets of a (non-batched) list, checking the row layout on the way: valid entries
    first, then the sentinel N, in the whole row or (ks > 0) in each of its two sections."""
    idx, count = np.asarray(nl.idx), np.asarray(nl.count)
    assert idx.dtype == np.int32 and count.dtype == np.int32
    k = idx.shape[1]
    out = []
    for i in range(n):
        row = set()
        for sec in ((idx[i, :ks], idx[i, ks:]) if ks else (idx[i],)):
            c = int(np.sum(sec < n))
            assert np.all(sec[:c] < n), "valid entries must come first"
            assert np.all(sec[c:] == n), "the rest must be the sentinel N"
            row |= set(sec[:c].tolist())
        assert len(row) == int(np.sum(idx[i] < n)), "no duplicates"
        if not ks:
            assert len(row) == min(int(count[i]), k)
        out.append(row)
    return out


def spec_for(dim, x, active):
    """Spec sized by allocate for the test box."""
    return allocate(x, active, CUTOFF[dim], BOX[0][dim], BOX[1][dim])


@pytest.mark.parametrize("dim", [2, 3])
def test_matches_brute_force(dim):
    """Jitted build equals the brute-force search as sets, with inactive padding rows, in 2-D and 3-D."""
    x, active = make_config(dim, seed=dim)
    spec = spec_for(dim, x, active)
    nl = build_jit(spec, jnp.asarray(x), jnp.asarray(active))
    assert not bool(nl.overflow)
    assert nl.idx.shape == (N, spec.capacity)
    ref = brute_force(x, active, CUTOFF[dim])
    assert rows_as_sets(nl, N) == ref
    np.testing.assert_array_equal(np.asarray(nl.count), [len(s) for s in ref])
    assert sum(len(s) for s in ref) > 5 * N  # the test is not vacuous


def test_float32_positions():
    """float32 positions are accepted as such and give the brute-force result."""
    x, active = make_config(2, seed=11, dtype=np.float32)
    spec = spec_for(2, x, active)
    nl = build_jit(spec, jnp.asarray(x, jnp.float32), jnp.asarray(active))
    assert not bool(nl.overflow)
    assert rows_as_sets(nl, N) == brute_force(x, active, CUTOFF[2])


def test_allocate_sizes_and_spec_is_static():
    """allocate sizes capacities from the actual maxima times the factor, covers the box, and is hashable."""
    x, active = make_config(2, seed=2)
    spec = spec_for(2, x, active)
    hash(spec)  # usable as a jit static argument
    assert spec.dim == 2 and spec.cell_size >= spec.cutoff == CUTOFF[2]
    assert all(isinstance(v, int) for v in spec.n_cells)
    for d in range(2):  # the grid covers [lo, hi]
        assert spec.lo[d] <= BOX[0][2][d]
        assert spec.lo[d] + spec.n_cells[d] * spec.cell_size >= BOX[1][2][d]
    max_count = max(len(s) for s in brute_force(x, active, CUTOFF[2]))
    assert spec.capacity == max(8, int(np.ceil(1.3 * max_count)))
    nl = build_jit(spec, jnp.asarray(x), jnp.asarray(active))
    assert spec.cell_capacity == max(8, int(np.ceil(1.3 * int(nl.max_cell))))
    small = allocate(x[:3], np.array([True, False, False]), 0.1, (0.0, 0.0), (1.0, 0.6), min_capacity=5)
    assert small.capacity == 5 and small.cell_capacity == 5


@pytest.mark.parametrize("shrink", [dict(capacity=2), dict(cell_capacity=1)])
def test_overflow_then_grow(shrink):
    """Too small a capacity or cell capacity sets overflow; grow + rebuild fixes it and matches brute force."""
    x, active = make_config(2, seed=3)
    xj, aj = jnp.asarray(x), jnp.asarray(active)
    ref = brute_force(x, active, CUTOFF[2])
    spec = spec_for(2, x, active)._replace(**shrink)
    nl = build_jit(spec, xj, aj)
    assert bool(nl.overflow)
    got = rows_as_sets(nl, N)
    assert all(g <= r for g, r in zip(got, ref))  # incomplete but never wrong
    if "capacity" in shrink:  # cells did not overflow: counts are still exact
        np.testing.assert_array_equal(np.asarray(nl.count), [len(s) for s in ref])
    spec2 = grow(spec, nl)
    assert spec2.capacity >= spec.capacity and spec2.cell_capacity >= spec.cell_capacity
    assert spec2.capacity >= 1.5 * int(np.max(nl.count)) or spec2.capacity == 9 * spec2.cell_capacity
    assert spec2.cell_capacity >= 1.5 * int(nl.max_cell) or spec2.cell_capacity == spec.cell_capacity
    nl2 = build_jit(spec2, xj, aj)
    assert not bool(nl2.overflow)
    assert rows_as_sets(nl2, N) == ref
    assert grow(spec2, nl2) == spec2  # no overflow: unchanged


def test_grow_reads_only_counts():
    """grow works from count / max_cell alone (idx and overflow None), with any leading axes."""
    spec = NeighborSpec(2, 0.1, (0.0, 0.0), (4, 4), 0.1, cell_capacity=10, capacity=20)
    nl = NeighborList(None, np.array([[3, 25], [7, 1]]), np.array([4, 9]), None)
    g = grow(spec, nl, factor=2.0)
    assert g.capacity >= 50 and g.cell_capacity >= 18  # both grown when either overflows
    nl = NeighborList(None, np.array([5, 8]), np.array([2, 12]), None)
    g = grow(spec, nl, factor=1.5)
    assert g.cell_capacity >= 18 and g.capacity == 20
    assert grow(spec, NeighborList(None, np.array([20]), np.array(10), None)) == spec


def test_vmap_batch():
    """build under jax.vmap over a batch of configurations with one spec equals per-configuration brute force; grow takes the batch max."""
    configs = [make_config(2, seed=s) for s in (20, 21, 22)]
    xb = jnp.asarray(np.stack([c[0] for c in configs]))
    ab = jnp.asarray(np.stack([c[1] for c in configs]))
    spec = spec_for(2, *configs[0])
    big = spec._replace(capacity=2 * spec.capacity, cell_capacity=2 * spec.cell_capacity)
    nlb = build_vmap(big, xb, ab)
    assert nlb.idx.shape == (3, N, big.capacity) and nlb.overflow.shape == (3,)
    assert not bool(np.any(nlb.overflow))
    for b, (x, active) in enumerate(configs):
        one = NeighborList(*(a[b] for a in nlb))
        assert rows_as_sets(one, N) == brute_force(x, active, CUTOFF[2])
    small = build_vmap(big._replace(capacity=2), xb, ab)
    assert bool(np.all(small.overflow))
    assert grow(big._replace(capacity=2), small).capacity >= 1.5 * int(np.max(small.count))


def test_inactive_particles():
    """Inactive rows are all sentinel with count 0 and never appear in another row, even when co-located with active ones."""
    x, active = make_config(2, seed=4, frac_inactive=0.5)
    x[~active] = x[active][: int((~active).sum())] + 1e-3  # inactive right next to active ones
    spec = spec_for(2, x, active)
    nl = build_jit(spec, jnp.asarray(x), jnp.asarray(active))
    idx, count = np.asarray(nl.idx), np.asarray(nl.count)
    assert np.all(idx[~active] == N) and np.all(count[~active] == 0)
    assert not np.isin(idx, np.flatnonzero(~active)).any()
    assert rows_as_sets(nl, N) == brute_force(x, active, CUTOFF[2])
    none = build_jit(spec, jnp.asarray(x), jnp.zeros(N, bool))
    assert np.all(np.asarray(none.idx) == N) and int(none.max_cell) == 0 and not bool(none.overflow)


SMALL_SPEC = NeighborSpec(dim=2, cutoff=0.1, lo=(0.0, 0.0), n_cells=(2, 3), cell_size=0.1,
                          cell_capacity=64, capacity=64)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.05, 0.3, 2.0]))
def test_small_grid_edges_and_clipping(seed, spread):
    """On a tiny 2x3 grid (edge neighbours not wrapped) with particles far outside it (clipped), results equal brute force without duplicates."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.1 - spread, 0.15 + spread, size=(64, 2))
    active = rng.uniform(size=64) < 0.9
    nl = build_jit(SMALL_SPEC, jnp.asarray(x), jnp.asarray(active))
    assert not bool(nl.overflow)  # capacities equal N: cannot overflow
    assert rows_as_sets(nl, 64) == brute_force(x, active, SMALL_SPEC.cutoff)


@pytest.mark.parametrize("dim", [2, 3])
def test_short_list_matches_brute_force(dim):
    """With a short list the first short_capacity slots of each row hold exactly the neighbours
    closer than short_cutoff (brute force), the others the rest of the cutoff's; a short section
    below the true count sets overflow and grow() sizes it from short_max."""
    from mpsjax.neighbors import short

    x, active = make_config(dim, seed=10 + dim)
    cut_s = 0.55 * CUTOFF[dim]
    spec = allocate(x, active, CUTOFF[dim], BOX[0][dim], BOX[1][dim], short_cutoff=cut_s)
    assert 0 < spec.short_capacity < spec.capacity and spec.short_cutoff == cut_s
    xj = jnp.asarray(x)
    nl = build_jit(spec, xj, jnp.asarray(active))
    assert not bool(nl.overflow)
    ref_s, ref = brute_force(x, active, cut_s), brute_force(x, active, CUTOFF[dim])
    assert rows_as_sets(NeighborList(short(spec, nl.idx), nl.near, None, None), N) == ref_s
    assert rows_as_sets(nl, N, spec.short_capacity) == ref  # both sections together: the whole list
    np.testing.assert_array_equal(np.asarray(nl.near), [len(s) for s in ref_s])
    assert sum(len(s) for s in ref_s) > N  # not vacuous
    small = spec._replace(short_capacity=2)
    nl2 = build_jit(small, xj, jnp.asarray(active))
    assert bool(nl2.overflow) and int(nl2.near.max()) > 2
    grown = grow(small, nl2, short_max=nl2.near, far_max=nl2.count - nl2.near)
    assert grown.short_capacity >= int(nl2.near.max())
    assert grown.capacity - grown.short_capacity >= int((nl2.count - nl2.near).max())
    assert not bool(build_jit(grown, xj, jnp.asarray(active)).overflow)


@pytest.mark.parametrize("dim", [2, 3])
def test_skin_list_is_kept_until_half_the_skin(dim):
    """A list built with a skin s stays valid (every pair closer than cutoff - s found, the short
    section every pair closer than short_cutoff) while no particle moved s/2, and update() keeps it
    exactly as long (Verlet 1967; the stale test of mpsjax.neighbors)."""
    from mpsjax.neighbors import short, stale, update

    x, active = make_config(dim, seed=20 + dim)
    skin = 0.2 * CUTOFF[dim]
    cut_s = 0.4 * CUTOFF[dim]
    spec = allocate(x, active, CUTOFF[dim] + skin, BOX[0][dim], BOX[1][dim], short_cutoff=cut_s, skin=skin)
    aj = jnp.asarray(active)
    nl = build_jit(spec, jnp.asarray(x), aj)
    rng = np.random.default_rng(5)
    step = rng.normal(size=x.shape)
    step *= 0.49 * skin / np.linalg.norm(step, axis=1, keepdims=True)  # every particle moves just under s/2
    y = x + step
    assert not bool(stale(spec, nl, jnp.asarray(y), aj))
    kept, rebuilt = jax.jit(lambda p: update(spec, nl, p, aj))(jnp.asarray(y))
    assert not bool(rebuilt) and np.array_equal(np.asarray(kept.idx), np.asarray(nl.idx))
    assert all(r <= g for r, g in zip(brute_force(y, active, CUTOFF[dim]), rows_as_sets(kept, N, spec.short_capacity)))
    assert all(r <= g for r, g in zip(brute_force(y, active, cut_s),
                                      rows_as_sets(NeighborList(short(spec, kept.idx), kept.near, None, None), N)))
    z = x.copy()
    z[np.flatnonzero(active)[0]] += 0.51 * skin  # one particle past s/2: rebuilt there
    new, rebuilt = jax.jit(lambda p: update(spec, nl, p, aj))(jnp.asarray(z))
    assert bool(rebuilt) and rows_as_sets(new, N, spec.short_capacity) == brute_force(z, active, CUTOFF[dim] + skin)