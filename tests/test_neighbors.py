"""Tests of the cell-sorted neighbour list (mpsjax.neighbors) against brute force."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402

from mpsjax.neighbors import (Demand, NeighborList, NeighborSpec, allocate, build, demand_of, grow,  # noqa: E402
                              overflows)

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
    assert bool(overflows(spec, demand_of(nl)))  # the list's flag is the one test of its demand
    spec2 = grow(spec, demand_of(nl))
    assert spec2.capacity >= spec.capacity and spec2.cell_capacity >= spec.cell_capacity
    assert spec2.capacity >= 1.5 * int(np.max(nl.count)) or spec2.capacity == 9 * spec2.cell_capacity
    assert spec2.cell_capacity >= 1.5 * int(nl.max_cell) or spec2.cell_capacity == spec.cell_capacity
    nl2 = build_jit(spec2, xj, aj)
    assert not bool(nl2.overflow)
    assert rows_as_sets(nl2, N) == ref
    assert not bool(overflows(spec2, demand_of(nl2)))
    assert grow(spec2, demand_of(nl2)) == spec2  # no overflow: unchanged


def test_grow_reads_only_counts():
    """grow works from a Demand's counts alone (no list), with any leading axes (maxima taken)."""
    spec = NeighborSpec(2, 0.1, (0.0, 0.0), (4, 4), 0.1, cell_capacity=10, capacity=20)
    z = np.zeros(2, int)
    g = grow(spec, Demand(np.array([[3, 25], [7, 1]]), np.array([4, 9]), z, z, z), factor=2.0)
    assert g.capacity >= 50 and g.cell_capacity >= 18  # both grown when either overflows
    g = grow(spec, Demand(np.array([5, 8]), np.array([2, 12]), z, z, z), factor=1.5)
    assert g.cell_capacity >= 18 and g.capacity == 20
    assert grow(spec, Demand(np.array([20]), np.array(10), 0, 0, 0)) == spec


# a spec with every buffer: a short section of 12 and a far one of 18 slots, cells of 10, 15
# compacted pressure-matrix columns; and one without a short list
FULL_SPEC = NeighborSpec(dim=2, cutoff=0.1, lo=(0.0, 0.0), n_cells=(4, 4), cell_size=0.1, cell_capacity=10,
                         capacity=30, short_cutoff=0.05, short_capacity=12, lap_capacity=15)
PLAIN_SPEC = FULL_SPEC._replace(short_cutoff=0.0, short_capacity=0)
# well within every buffer, also after grow's head-room (1.5 times what was seen)
LOW = Demand(neighbors=15, cell=5, short=6, far=9, lap=8)
# capacities of a spec, by the Demand field that is tested against each
def _sizes(spec):
    out = {"cell": spec.cell_capacity, "lap": spec.lap_capacity}
    if spec.short_capacity:
        out.update(short=spec.short_capacity, far=spec.capacity - spec.short_capacity)
    else:
        out.update(neighbors=spec.capacity)
    return out


@pytest.mark.parametrize("spec", [FULL_SPEC, PLAIN_SPEC], ids=["short", "plain"])
def test_overflows_each_capacity_alone(spec):
    """overflows is true as soon as one buffer is exceeded, whichever alone, and false while every
    count is within its capacity (equal to it included); elementwise over leading axes."""
    at_capacity = LOW._replace(**_sizes(spec))
    assert not bool(overflows(spec, LOW)) and not bool(overflows(spec, at_capacity))
    for field, cap in _sizes(spec).items():
        assert bool(overflows(spec, at_capacity._replace(**{field: cap + 1}))), field
        assert bool(overflows(spec, LOW._replace(**{field: cap + 1}))), field
    # not tested where the spec has no such buffer
    if spec.short_capacity:
        assert not bool(overflows(spec, LOW._replace(neighbors=10 * spec.capacity)))
    else:
        assert not bool(overflows(spec, LOW._replace(short=10 * spec.capacity, far=10 * spec.capacity)))
    assert not bool(overflows(spec._replace(lap_capacity=0), LOW._replace(lap=10**6)))
    # leading axes (steps, members): one flag per entry, numpy and jnp alike
    d = Demand(*(np.array([getattr(LOW, f), getattr(LOW, f), getattr(LOW, f)]) for f in Demand._fields))
    d = d._replace(cell=np.array([5, 11, 5]), lap=np.array([8, 8, 16]))
    np.testing.assert_array_equal(overflows(spec, d), [False, True, True])
    np.testing.assert_array_equal(np.asarray(overflows(spec, Demand(*map(jnp.asarray, d)))), [False, True, True])


@pytest.mark.parametrize("spec", [FULL_SPEC, PLAIN_SPEC], ids=["short", "plain"])
def test_grow_grows_the_exceeded_capacities(spec):
    """grow(spec, demand) enlarges exactly the buffers the demand exceeds (to factor times the
    count seen), leaves the others as they are, and the grown spec no longer overflows for that
    demand; a cell overflow also grows the sections (their counts from overflowed cells are
    underestimates, scaled by cell / cell_capacity); without overflow the spec is returned as is."""
    assert grow(spec, LOW) == spec
    before = _sizes(spec)
    for field, cap in before.items():
        d = LOW._replace(**{field: 2 * cap})
        g = grow(spec, d)
        after = _sizes(g)
        assert not bool(overflows(g, d)), (field, g)
        assert after[field] >= 1.5 * 2 * cap, (field, after)
        others = {k: v for k, v in after.items() if k != field}
        if field == "cell":  # the sections grow too (never shrink), the matrix columns do not
            assert all(after[k] >= before[k] for k in others) and after["lap"] == before["lap"]
            assert any(after[k] > before[k] for k in others if k != "lap")
        else:
            assert others == {k: v for k, v in before.items() if k != field}, (field, before, after)
        assert g.short_cutoff == spec.short_cutoff and g.n_cells == spec.n_cells
    # several exceeded at once: each of them grown, the rest kept
    d = LOW._replace(lap=40, **({"far": 30} if spec.short_capacity else {"neighbors": 45}))
    g = grow(spec, d, factor=2.0)
    assert not bool(overflows(g, d)) and g.lap_capacity >= 80 and g.cell_capacity == spec.cell_capacity
    if spec.short_capacity:
        assert g.short_capacity == spec.short_capacity and g.capacity - g.short_capacity >= 60
    else:
        assert g.capacity >= 90


@pytest.mark.parametrize("short_cutoff", [0.0, 0.055])
def test_demand_of_is_the_lists_maxima(short_cutoff):
    """demand_of(nl, lap) holds the list's largest count, cell occupancy, short and far section
    counts (short 0 and far the whole count without a short list) and the given lap; overflows of
    it is the list's own overflow flag, for a list that fits and one that does not."""
    x, active = make_config(2, seed=30)
    xj, aj = jnp.asarray(x), jnp.asarray(active)
    spec = allocate(x, active, CUTOFF[2], BOX[0][2], BOX[1][2], short_cutoff=short_cutoff)
    assert bool(spec.short_capacity) == (short_cutoff > 0)
    ref, ref_s = brute_force(x, active, CUTOFF[2]), brute_force(x, active, short_cutoff)
    count = np.array([len(r) for r in ref])
    near = np.array([len(r) for r in ref_s]) if short_cutoff else np.zeros_like(count)
    nl = build_jit(spec, xj, aj)
    d = demand_of(nl, lap=7)
    assert isinstance(d, Demand)
    assert int(d.neighbors) == count.max() and int(d.cell) == int(nl.max_cell) > 1
    assert int(d.short) == near.max() and int(d.far) == (count - near).max() and int(d.lap) == 7
    assert int(demand_of(nl).lap) == 0
    assert not bool(nl.overflow) and not bool(overflows(spec, demand_of(nl)))
    small = spec._replace(capacity=spec.short_capacity + 2) if short_cutoff else spec._replace(capacity=2)
    nl2 = build_jit(small, xj, aj)
    assert bool(nl2.overflow) and bool(overflows(small, demand_of(nl2)))
    np.testing.assert_array_equal(np.asarray(nl2.count), count)  # counts stay exact past the capacity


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
    assert bool(np.all(overflows(big._replace(capacity=2), demand_of(small))))
    assert grow(big._replace(capacity=2), demand_of(small)).capacity >= 1.5 * int(np.max(small.count))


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
    below the true count sets overflow and grow() sizes it from the list's demand (demand_of)."""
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
    grown = grow(small, demand_of(nl2))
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