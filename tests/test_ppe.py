"""Pressure equation: PCG against a dense solve, and derivatives through custom_linear_solve.

Reference: numpy.linalg.solve of the same matrix (assembled column by column from the matvec),
and central finite differences of the solved pressure.
"""
import jax
import jax.numpy as jnp
import numpy as np

from mpsjax import config, ppe, problem, scene
from scenes import SMALL_TANK as SMALL, pressure_gradient_and_fd as gradient_and_fd, pressure_system as _system


def test_pcg_matches_dense_solve():
    """Jacobi-PCG to 1e-12 equals the dense solve of the same SPD matrix to 1e-8 relative."""
    st, pr, unknown, fw = _system()
    matvec, diag = ppe.make_operator(pr, unknown, fw, st.ref.lap_coef, 0.0)
    n = unknown.shape[0]
    rng = np.random.default_rng(0)
    b = jnp.where(unknown, jnp.asarray(rng.normal(size=n)) * 1e6, 0.0)
    A = np.asarray(ppe.dense_matrix(matvec, n))
    assert np.allclose(A, A.T, rtol=1e-12, atol=1e-9 * np.abs(A).max())
    assert np.linalg.eigvalsh(A).min() > 0
    x_dense = np.linalg.solve(A, np.asarray(b))
    x, info = ppe.solve(matvec, b, jnp.zeros(n), diag, 1e-12, 5000)
    assert 0 < int(info.iterations) < 5000 and float(info.residual) <= 1e-12
    np.testing.assert_allclose(np.asarray(x), x_dense, rtol=1e-8, atol=1e-8 * np.abs(x_dense).max())
    # warm start from the answer: converges at once
    _, info2 = ppe.solve(matvec, b, jnp.asarray(x_dense), diag, 1e-10, 5000)
    assert int(info2.iterations) <= 2


def test_zero_right_hand_side_from_a_warm_start():
    """b = 0 (the tangent of a parameter that does not reach the step) from a nonzero warm start:
    x = 0 exactly with no iteration, and a jvp through the solve in a zero direction is 0, not the
    0/0 NaN that chasing ||r|| <= tol * 0 from the warm start ended in."""
    st, pr, unknown, fw = _system()
    matvec, diag = ppe.make_operator(pr, unknown, fw, st.ref.lap_coef, 0.0)
    n = unknown.shape[0]
    x0 = jnp.where(unknown, jnp.asarray(np.random.default_rng(1).normal(size=n)) * 1e3, 0.0)
    x, info = ppe.solve(matvec, jnp.zeros(n), x0, diag, 1e-8, 1000)
    assert int(info.iterations) == 0 and float(info.residual) == 0.0
    assert np.all(np.asarray(x) == 0.0)
    b = jnp.where(unknown, 1e4, 0.0)
    _, dx = jax.jvp(lambda s: ppe.solve(matvec, s * b, x0, diag, 1e-8, 1000)[0], (1.0,), (0.0,))
    assert np.all(np.isfinite(np.asarray(dx))) and np.all(np.asarray(dx) == 0.0)


def test_gradient_through_solve_matches_finite_differences():
    """d/dtheta of sum(c * P(theta)), with theta in the source, the diagonal and the particle
    positions (through the kernel weights), from the adjoint solve equals central differences."""
    g, loss, fd = gradient_and_fd()
    assert abs(g - fd) <= 1e-5 * max(abs(fd), 1e-12), (g, fd)
    gj = float(jax.jvp(loss, (0.3,), (1.0,))[1])
    assert abs(gj - fd) <= 1e-5 * abs(fd)


def test_restricted_rows_solve_the_same_system():
    """CG over the rows that may be unknown (ppe.restrict: fluid and wall particles, the dummies
    left out) gives the full system's solution (reference: the dense solve of the full matrix)."""
    st, pr, unknown, fw = _system()
    cfg = config.loads(SMALL)
    consts = problem.split(cfg)[2]
    rows = consts.rows
    kind = np.asarray(consts.kind)
    assert set(kind[np.asarray(rows)]) <= {scene.FLUID, scene.WALL}
    assert np.all(~np.asarray(unknown)[np.setdiff1d(np.arange(kind.size), np.asarray(rows))])  # no unknown left out
    assert int(rows.shape[0]) < kind.size  # dummies exist: a real restriction
    off, diag = ppe.operator_weights(pr, unknown, fw, st.ref.lap_coef, 0.0)
    n = unknown.shape[0]
    b = jnp.where(unknown, jnp.asarray(np.random.default_rng(2).normal(size=n)) * 1e5, 0.0)
    x_dense = np.linalg.solve(np.asarray(ppe.dense_matrix(ppe.matvec_of(pr.j, unknown, off, diag), n)), np.asarray(b))
    count = ppe.restrict(rows, pr.j, unknown, off, diag)[4]
    kc = int(count.max())
    assert kc < pr.j.shape[1]  # columns compacted: fewer slots than the list's
    for cap in (0, kc):  # rows only, then rows and nonzero columns
        j_r, unk_r, off_r, diag_r, cnt = ppe.restrict(rows, pr.j, unknown, off, diag, cap)
        assert off_r.shape[1] == (cap or pr.j.shape[1]) and int(cnt.max()) == kc
        x_r, info = ppe.solve(ppe.matvec_of(j_r, unk_r, off_r, diag_r), b[rows], jnp.zeros(rows.shape[0]), diag_r, 1e-12, 5000)
        x = np.zeros(n)
        x[np.asarray(rows)] = np.asarray(x_r)
        np.testing.assert_allclose(x, x_dense, rtol=1e-8, atol=1e-8 * np.abs(x_dense).max())
    # too few column slots: the count says so (the step flags an overflow and the driver regrows)
    assert int(ppe.restrict(rows, pr.j, unknown, off, diag, kc - 1)[4].max()) > kc - 1


def test_projection_operator_is_the_gram_matrix_of_the_density_constraint():
    """solver.laplacian = 'projection': ppe.projection_operator is c J J^T with J = dC/dx of the
    number-density constraint C = n/n0 - 1 over the fluid positions.  Reference: J assembled by
    jax.jacfwd of operators.number_density on SMALL_TANK's lattice (jittered): the matvec equals
    J J^T on the unknown rows to round-off, is symmetric positive definite there, its diagonal is
    the Jacobi one, walls and dummies are identity rows (one constraint per interior fluid
    particle: with the wall rows J J^T was singular), and P -> J^T P is the adjoint of the rate."""
    from mpsjax import operators as ops

    st, pr0, unknown, _ = _system()
    _st, _params, consts, _sc = problem.split(config.loads(SMALL))
    kind = np.asarray(consts.kind)
    fluid = jnp.asarray(kind == scene.FLUID)
    rng = np.random.default_rng(3)
    pos = consts.rest + jnp.where(fluid[:, None], jnp.asarray(rng.normal(scale=0.05 * st.l0, size=consts.rest.shape)), 0.0)
    state = problem.init_state(st, consts)
    pr = ops.pairs(pos, state.nbr.idx, st.re_nd, st.re_lap)
    e = ops.constraint_weights(pr, st.re_nd, st.ref.n0_nd)
    c = st.ref.proj_coef
    matvec, diag, unk = ppe.projection_operator(pr, e, unknown, fluid, c, 0.0)
    unk = np.asarray(unk)
    assert unk.any() and not (unk & (kind != scene.FLUID)).any()
    fi = np.flatnonzero(kind == scene.FLUID)

    def c_of(xf):
        p2 = ops.pairs(pos.at[fi].set(xf), state.nbr.idx, st.re_nd, st.re_lap)
        return ops.number_density(p2) / st.ref.n0_nd - 1.0

    jac = np.asarray(jax.jacfwd(c_of)(pos[fi])).reshape(len(kind), -1)  # (N, 2 N_f)
    n = len(kind)
    a = np.asarray(ppe.dense_matrix(matvec, n))
    iu = np.flatnonzero(unk)
    ref = c * jac[iu] @ jac[iu].T
    np.testing.assert_allclose(a[np.ix_(iu, iu)], ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    assert np.linalg.eigvalsh(a[np.ix_(iu, iu)]).min() > 0
    np.testing.assert_allclose(np.asarray(diag)[iu], np.diag(ref), rtol=1e-10)
    rest = np.setdiff1d(np.arange(n), iu)
    np.testing.assert_array_equal(a[np.ix_(rest, rest)], np.eye(rest.size))
    p = jnp.asarray(rng.normal(size=n))
    np.testing.assert_allclose(np.asarray(ops.constraint_gradient(pr, e, p))[fi].ravel(), jac.T @ np.asarray(p),
                               rtol=1e-10, atol=1e-10 * np.abs(jac.T @ np.asarray(p)).max())
