"""Operators on a perfect lattice (docs/method.md, "Operators").

Reference: exact derivatives of polynomial fields.  On a lattice with full support the MPS
gradient of a linear field and the MPS Laplacian of a quadratic field are exact by symmetry
(the Laplacian because lambda is defined from the same lattice), so the tolerance is round-off:
1e-9 relative.  The corrected gradient is exact for a linear field with *any* neighbourhood, so it
is checked on the boundary rows too.
"""
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import kernels, neighbors, operators as ops


def lattice(dim, n, l0):
    g = np.meshgrid(*[(np.arange(n) + 0.5) * l0] * dim, indexing="ij")
    return np.stack([x.ravel() for x in g], axis=1)


def lattice_pairs(dim, n, l0):
    """Positions (M, dim) of an n^dim lattice, its reference constants and pair geometry."""
    pos = lattice(dim, n, l0)
    ref = kernels.reference(dim, l0, 2.1, 4.0)
    active = np.ones(len(pos), bool)
    spec = neighbors.allocate(pos, active, 4.0 * l0, pos.min(0) - l0, pos.max(0) + l0)
    nl = neighbors.build(spec, jnp.asarray(pos), jnp.asarray(active))
    return pos, ref, ops.pairs(jnp.asarray(pos), nl.idx, 2.1 * l0, 4.0 * l0)


@pytest.mark.parametrize("dim,n", [(2, 16), (3, 10)])
def test_gradient_linear_and_laplacian_quadratic(dim, n):
    """grad(a . r) = a and lap(|r|^2) = 2D in the interior, to 1e-9 relative."""
    l0 = 0.01
    pos, ref, pr = lattice_pairs(dim, n, l0)
    a = np.arange(1, dim + 1, dtype=float) * 1000.0
    p = jnp.asarray(pos @ a)
    ones = jnp.ones_like(pr.w_nd)
    g = np.asarray(ops.pressure_gradient(pr, p, ones, dim, ref.n0_nd, "diff"))
    g_sum = np.asarray(ops.pressure_gradient(pr, p, ones, dim, ref.n0_nd, "sum"))
    cm = ops.correction_matrix(pr, ones, dim, ref.n0_nd, 0.01)
    g_corr = np.asarray(ops.pressure_gradient(pr, p, ones, dim, ref.n0_nd, "diff", cm))
    lap = np.asarray(ops.laplacian(pr, jnp.asarray((pos**2).sum(1)), ref.lap_coef))
    lo, hi = pos.min(0) + 4 * l0, pos.max(0) - 4 * l0
    inner = np.all((pos >= lo - 1e-12) & (pos <= hi + 1e-12), axis=1)
    assert inner.sum() > 0
    np.testing.assert_allclose(g[inner], np.broadcast_to(a, g[inner].shape), rtol=1e-9)
    np.testing.assert_allclose(g_sum[inner], np.broadcast_to(a, g[inner].shape), rtol=1e-9)
    np.testing.assert_allclose(lap[inner], 2 * dim, rtol=1e-9)
    # corrected gradient: exact everywhere, boundary rows included
    np.testing.assert_allclose(g_corr, np.broadcast_to(a, g.shape), rtol=1e-9)
    # uncorrected is not exact at the boundary (a one-sided neighbourhood)
    assert np.abs(g[~inner] - a).max() > 1e-3 * np.abs(a).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_correction_matrix_falls_back_to_the_plain_operator(dim):
    """Two particles alone: each sees one neighbour, so M_i is rank one (det 0) and the corrective
    matrix is D * I exactly, the uncorrected operator (Khayyer & Gotoh 2011's guard), not an
    inverse of a singular matrix."""
    l0 = 0.01
    pos = np.zeros((2, dim)); pos[1, 0] = l0
    active = np.ones(2, bool)
    spec = neighbors.allocate(pos, active, 4.0 * l0, pos.min(0) - l0, pos.max(0) + l0)
    nl = neighbors.build(spec, jnp.asarray(pos), jnp.asarray(active))
    pr = ops.pairs(jnp.asarray(pos), nl.idx, 2.1 * l0, 4.0 * l0)
    cm = np.asarray(ops.correction_matrix(pr, jnp.ones_like(pr.w_nd), dim, 10.0, 0.01))
    np.testing.assert_array_equal(cm, np.broadcast_to(dim * np.eye(dim), cm.shape))


def test_number_density_and_surface_vector():
    """n = n0 and F = 0 in the interior; |F| = |F|0 on a flat free surface row."""
    l0, dim = 0.01, 2
    pos, ref, pr = lattice_pairs(dim, 16, l0)
    n = np.asarray(ops.number_density(pr))
    f = np.linalg.norm(np.asarray(ops.surface_vector(pr, dim, ref.n0_nd)), axis=1)
    inner = np.all((pos > 3 * l0) & (pos < 13 * l0), axis=1)
    np.testing.assert_allclose(n[inner], ref.n0_nd, rtol=1e-12)
    assert f[inner].max() < 1e-12
    top = (pos[:, 1] > 15 * l0) & (pos[:, 0] > 3 * l0) & (pos[:, 0] < 13 * l0)
    np.testing.assert_allclose(f[top], ref.f0, rtol=1e-9)


def test_divergence_of_linear_velocity():
    """div(A r) = trace(A) in the interior (isotropic lattice sum)."""
    l0, dim = 0.01, 2
    pos, ref, pr = lattice_pairs(dim, 16, l0)
    A = np.array([[0.3, -0.2], [0.5, 0.7]])
    u = jnp.asarray(pos @ A.T)
    d = np.asarray(ops.divergence(pr, u, dim, ref.n0_nd))
    inner = np.all((pos > 3 * l0) & (pos < 13 * l0), axis=1)
    np.testing.assert_allclose(d[inner], np.trace(A), rtol=1e-9)


def test_density_rate_is_the_time_derivative_of_number_density():
    """ops.density_rate (Khayyer & Gotoh 2009's higher-order source) is the exact derivative of
    ops.number_density along the velocity field: on a jittered lattice with a random velocity,
    (n(r + h u) - n(r - h u)) / 2h matches it to 1e-5 (reference: the
    chain rule, dn_i/dt = sum_j W'(r_ij) r_ij . u_ij / r_ij).  A wrong sign or a missing 1/r
    factor misses by O(1)."""
    l0, dim = 0.01, 2
    rng = np.random.default_rng(3)
    # jitter 0.03 l0: no pair comes within reach of re = 2.1 l0, where W' jumps (the lattice's
    # distances are 1, 1.41, 2, 2.24 l0)
    pos = lattice(dim, 12, l0) + rng.uniform(-0.03, 0.03, (144, 2)) * l0
    u = rng.normal(size=pos.shape)
    active = np.ones(len(pos), bool)
    spec = neighbors.allocate(pos, active, 4.0 * l0, pos.min(0) - l0, pos.max(0) + l0)
    nl = neighbors.build(spec, jnp.asarray(pos), jnp.asarray(active))

    def n_at(x):
        return np.asarray(ops.number_density(ops.pairs(jnp.asarray(x), nl.idx, 2.1 * l0, 4.0 * l0)))

    h = 1e-6
    fd = (n_at(pos + h * u) - n_at(pos - h * u)) / (2 * h)
    rate = np.asarray(ops.density_rate(ops.pairs(jnp.asarray(pos), nl.idx, 2.1 * l0, 4.0 * l0), jnp.asarray(u),
                                       2.1 * l0))
    assert np.abs(rate).max() > 100.0  # the field is not trivially zero (1/s, n0 ~ 6.5 over l0 = 1 cm)
    np.testing.assert_allclose(rate, fd, rtol=1e-5, atol=1e-6 * np.abs(rate).max())


def test_density_rate_of_linear_velocity():
    """For an expanding linear field u = a r, n falls: Dn/Dt = a sum_j W'(r_ij) r_ij < 0 in the
    interior (u_ij . r_ij / r_ij = a r_ij), with W' from kernels.weight_derivative; and that
    derivative is the kernel's own (central differences of kernels.weight, 1e-7 relative)."""
    l0, dim = 0.01, 2
    pos, ref, pr = lattice_pairs(dim, 16, l0)
    a = 0.4
    rate = np.asarray(ops.density_rate(pr, jnp.asarray(a * pos), 2.1 * l0))
    inner = np.all((pos > 3 * l0) & (pos < 13 * l0), axis=1)
    r = np.sqrt(np.asarray(pr.r2))
    dw = np.asarray(kernels.weight_derivative(jnp.asarray(r), 2.1 * l0)) * np.asarray(pr.valid)
    expected = a * np.sum(dw * r, axis=1)
    np.testing.assert_allclose(rate[inner], expected[inner], rtol=1e-9)
    assert np.all(rate[inner] < 0)
    x = np.linspace(0.3, 2.0, 9) * l0
    h = 1e-9
    fd = (kernels.weight_np(x + h, 2.1 * l0) - kernels.weight_np(x - h, 2.1 * l0)) / (2 * h)
    np.testing.assert_allclose(np.asarray(kernels.weight_derivative(jnp.asarray(x), 2.1 * l0)), fd, rtol=1e-6)


def test_mixed_pairs_keep_float64_positions_differences():
    """Pairs of float64 positions in a float32 table (solver.precision = 'mixed') carry r_j - r_i
    to float32's precision of the difference (relative 1e-7 of l0), where a float32 position 10 m
    from the origin is rounded to 1e-6 m, 1e-4 of l0: the number density of a lattice 10 m out
    is n0 within 1e-6 in the mixed table (measured 1.2e-7) and off by more than a hundred times
    that in float32 (measured 5.3e-5).
    Reference: the lattice's own n0 (kernels.reference)."""
    l0, dim = 0.01, 2
    pos, ref, _ = lattice_pairs(dim, 16, l0)
    far = pos + np.array([10.0 + 1.234567e-3, 10.0 + 7.654321e-4])
    active = np.ones(len(far), bool)
    spec = neighbors.allocate(far, active, 4.0 * l0, far.min(0) - l0, far.max(0) + l0)
    nl = neighbors.build(spec, jnp.asarray(far), jnp.asarray(active))
    mixed = ops.pairs(jnp.asarray(far, jnp.float64), nl.idx, 2.1 * l0, 4.0 * l0, jnp.float32)
    single = ops.pairs(jnp.asarray(far, jnp.float32), nl.idx, 2.1 * l0, 4.0 * l0)
    assert all(a.dtype == jnp.float32 for a in (*mixed.rij, mixed.r2, mixed.w_nd, mixed.w_lap))
    # the operators cast their field to the table's dtype
    assert ops.divergence(mixed, jnp.asarray(far), dim, ref.n0_nd).dtype == jnp.float32
    inner = np.all((pos > 3 * l0) & (pos < 13 * l0), axis=1)
    err_mixed = np.abs(np.asarray(ops.number_density(mixed))[inner] / ref.n0_nd - 1).max()
    err_single = np.abs(np.asarray(ops.number_density(single))[inner] / ref.n0_nd - 1).max()
    assert err_mixed < 1e-6, err_mixed
    assert err_single > 100 * err_mixed and err_single > 1e-5, (err_single, err_mixed)


def test_constraint_rate_and_gradient():
    """operators.constraint_rate with operators.constraint_weights is Dn/Dt / n0
    (operators.density_rate) for any velocity field, to round-off; and Reference.proj_coef times
    constraint_gradient, the (P_j + P_i) gradient with the kernel's derivative, is exact for a
    linear field in the lattice's interior (reference: grad(a . r) = a, to 1e-9 relative)."""
    l0 = 0.01
    pos, ref, pr = lattice_pairs(2, 12, l0)
    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.normal(size=pos.shape))
    e = ops.constraint_weights(pr, 2.1 * l0, ref.n0_nd)
    np.testing.assert_allclose(np.asarray(ops.constraint_rate(pr, e, u)),
                               np.asarray(ops.density_rate(pr, u, 2.1 * l0)) / ref.n0_nd, rtol=1e-12, atol=1e-9)
    a = np.array([3000.0, -2000.0])
    g = ref.proj_coef * np.asarray(ops.constraint_gradient(pr, e, jnp.asarray(pos @ a)))
    interior = np.all((pos > 3 * l0) & (pos < 9 * l0), axis=1)
    assert interior.sum() > 10
    np.testing.assert_allclose(g[interior], np.broadcast_to(a, g[interior].shape), rtol=1e-9)
