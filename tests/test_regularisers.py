"""mpsjax.regularisers on hand-made particle pairs: dynamic particle collision (Jandaghian, Krimi,
Zarrati & Shakibaeinia 2021, J. Comput. Phys.), its momentum balance, wall case and tangents;
dynamic stabilization (Tsuruta, Khayyer & Gotoh 2013, Computers & Fluids 82)."""
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import operators as ops
from mpsjax.regularisers import dynamic_collision, dynamic_stabilization

L0, DT, RHO = 0.01, 5e-4, 1000.0

def _pair(d, v, solid=False, p=(1000.0, 1000.0)):
    """Two particles on the x axis, d apart (m), the second moving at v (m/s) along x; the first is
    fluid, the second fluid or solid.  Returns the stage's (u, r) and its inputs."""
    r = jnp.array([[0.0, 0.0], [d, 0.0]])
    u = jnp.array([[0.0, 0.0], [v, 0.0]])
    idx = jnp.array([[1], [0]])
    pr = ops.pairs(r, idx, 2.1 * L0, 2.1 * L0)
    fluid = jnp.array([True, not solid])
    solid_j = jnp.array([[solid], [False]])
    return dynamic_collision(pr, u, r, jnp.asarray(p), fluid, solid_j, L0, 0.2, 0.0, RHO, DT), (r, u)


def test_dpc_conserves_momentum_and_separates():
    """Dynamic particle collision (Jandaghian et al. 2021): an approaching fluid pair at 0.7 l0 loses
    min(chi, 1) of its normal relative velocity (chi = sqrt(l0/d - 1) = 0.655), shared equally, so
    the total momentum is unchanged (Newton's third law); a separating pair at 0.8 l0 at 1 kPa each
    is pushed apart by dt/rho chi min(0.2 (P_i + P_j), 0.2 max P) / d (chi = 0.5; the cap, 200 Pa,
    acts): 0.00625 m/s each; pairs at l0 or
    beyond feel nothing (the lattice at rest stays at rest)."""
    (u, r), (r0, u0) = _pair(0.7 * L0, -0.1)
    chi = np.sqrt(1 / 0.7 - 1)
    np.testing.assert_allclose(np.sum(u, axis=0), np.sum(u0, axis=0), atol=1e-15)
    np.testing.assert_allclose(u[0, 0], -0.5 * chi * 0.1, rtol=1e-12)
    np.testing.assert_allclose(r - r0, DT * (u - u0), atol=1e-15)
    (u, _), _ = _pair(0.8 * L0, +0.01)
    kick = DT / RHO * 0.5 * min(0.2 * 2000.0, 0.2 * 1000.0) / (0.8 * L0)
    np.testing.assert_allclose(u[:, 0], [-kick, 0.01 + kick], rtol=1e-12)
    (u, _), (_, u0) = _pair(1.0 * L0, -0.1)
    np.testing.assert_allclose(u, u0, atol=1e-15)


def test_dpc_wall_takes_nothing():
    """A fluid particle approaching a wall particle (infinitely heavy) at 0.5 l0 (chi = 1) loses all
    of its normal approach velocity, and the background pressure then pushes it off."""
    (u, _), _ = _pair(0.5 * L0, -0.2, solid=True, p=(0.0, 0.0))
    # the wall moves at -0.2 towards the fluid particle at rest: the particle takes the wall's speed
    assert u[0, 0] == pytest.approx(-0.2, rel=1e-12)
    assert u[1, 0] == pytest.approx(-0.2)  # solids are not changed by the stage


def test_dpc_tangents_finite():
    """Forward-mode tangents through the DPC stage are finite for pairs inside and beyond its reach
    (the kernel's square root is guarded: sqrt'(0) would give 0 * inf = NaN beyond l0)."""
    import jax

    for d in (0.7 * L0, 1.5 * L0):
        def f(x):
            r = jnp.array([[0.0, 0.0], [x, 0.0]])
            u = jnp.array([[0.0, 0.0], [-0.1, 0.0]])
            pr = ops.pairs(r, jnp.array([[1], [0]]), 2.1 * L0, 2.1 * L0)
            out = dynamic_collision(pr, u, r, jnp.array([1000.0, 1000.0]), jnp.array([True, True]),
                                    jnp.array([[False], [False]]), L0, 0.2, 0.0, RHO, DT)
            return out[0]
        _, tan = jax.jvp(f, (jnp.asarray(d),), (jnp.asarray(1.0),))
        assert np.all(np.isfinite(tan)), (d, tan)


def _ds_pair(d, v, solid=False, reach=0.9 * L0):
    r = jnp.array([[0.0, 0.0], [d, 0.0]])
    u = jnp.array([[0.0, 0.0], [v, 0.0]])
    pr = ops.pairs(r, jnp.array([[1], [0]]), 2.1 * L0, 2.1 * L0)
    fluid = jnp.array([True, not solid])
    return dynamic_stabilization(pr, u, r, fluid, jnp.array([[solid], [False]]), reach, DT), (r, u)


def test_ds_restores_the_pair_distance_and_conserves_momentum():
    """DS (Tsuruta et al. 2013): a fluid pair at 0.7 l0 with reach 0.9 l0 is back at 0.9 l0 after
    the stage (each moves 0.1 l0), with equal and opposite velocity changes of 0.1 l0 / dt (the
    total momentum is unchanged, whether the pair approaches or separates); a pair at or beyond the
    reach, or the lattice at rest, feels nothing.  A fluid particle 0.6 l0 from a wall particle
    takes the whole correction (0.3 l0) and the wall is not moved."""
    for v in (-0.1, 0.05):
        (u, r), (r0, u0) = _ds_pair(0.7 * L0, v)
        assert float(r[1, 0] - r[0, 0]) == pytest.approx(0.9 * L0, rel=1e-12)
        np.testing.assert_allclose(np.sum(u, axis=0), np.sum(u0, axis=0), atol=1e-12)
        np.testing.assert_allclose(u[0, 0], -0.1 * L0 / DT, rtol=1e-12)
        np.testing.assert_allclose(r - r0, DT * (u - u0), atol=1e-15)
    for d in (0.9 * L0, 1.0 * L0):
        (u, r), (r0, u0) = _ds_pair(d, -0.1)
        np.testing.assert_allclose(u, u0, atol=1e-15)
        np.testing.assert_allclose(r, r0, atol=1e-15)
    (u, r), (r0, u0) = _ds_pair(0.6 * L0, 0.0, solid=True)
    assert float(r[0, 0]) == pytest.approx(-0.3 * L0, rel=1e-12)
    np.testing.assert_allclose(r[1], r0[1], atol=1e-15)
    np.testing.assert_allclose(u[1], u0[1], atol=1e-15)


def test_shifting_diff_form_is_zero_for_a_uniform_density():
    """shift(form='diff'), the gradient of the number density field (solver.shifting_form), is 0
    wherever n is uniform, at a truncated edge too, where the default 'sum' form (the gradient of a
    constant concentration, sum_j r_ij W / r^2) pushes the edge rows inwards-out; reference: the
    pair differences n_j - n_i vanish."""
    l0 = 0.01
    g = np.meshgrid(*[(np.arange(8) + 0.5) * l0] * 2, indexing="ij")
    pos = jnp.asarray(np.stack([x.ravel() for x in g], 1))
    from mpsjax import kernels, neighbors
    ref = kernels.reference(2, l0, 2.1, 4.0)
    active = np.ones(pos.shape[0], bool)
    spec = neighbors.allocate(np.asarray(pos), active, 4 * l0, np.asarray(pos).min(0) - l0, np.asarray(pos).max(0) + l0)
    pr = ops.pairs(pos, neighbors.build(spec, pos, jnp.asarray(active)).idx, 2.1 * l0, 4 * l0)
    from mpsjax.regularisers import shift
    no_surface = jnp.zeros(pos.shape[0], bool)
    fluid = jnp.ones(pos.shape[0], bool)
    fvec = jnp.zeros_like(pos)
    n = jnp.full(pos.shape[0], ref.n0_nd)
    d_sum = np.asarray(shift(pr, fvec, no_surface, fluid, 0.01, 0.1 * l0, l0, 2, ref.n0_nd))
    d_diff = np.asarray(shift(pr, fvec, no_surface, fluid, 0.01, 0.1 * l0, l0, 2, ref.n0_nd, "diff", n))
    assert np.abs(d_sum).max() > 1e-6 * l0
    np.testing.assert_allclose(d_diff, 0.0, atol=1e-15)
