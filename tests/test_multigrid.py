"""The cell-aggregation multigrid preconditioner (mpsjax.multigrid).

References: the Galerkin products P^T A P of the dense matrix assembled column by column from the
matvec (numpy), numpy.linalg.solve of that matrix, and central finite differences; for a run, the
same scene solved with the Jacobi preconditioner (both converge to the same pressure).
"""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import config, multigrid, ppe, problem, simulate
from scenes import SMALL_TANK as SMALL, pressure_gradient_and_fd as gradient_and_fd, pressure_system as _system

COARSEST = 2  # force several grid levels on the small scene


def _hierarchy(theta=0.0):
    st, pr, unknown, fw = _system()
    off, diag = ppe.operator_weights(pr, unknown, fw, st.ref.lap_coef, 1e3 * theta**2)
    cfg = config.loads(SMALL)
    _, _, consts, _ = problem.split(cfg)
    h = multigrid.build(st.spec, consts.rest, pr, unknown, diag, off, coarsest=COARSEST)
    dims = multigrid.grid_dims(st.spec.n_cells, COARSEST)
    return st, ppe.matvec_of(pr.j, unknown, off, diag), unknown, h, dims


def _dense_stencil(st, dims):
    """(n, n) matrix of a (n, 3**D) stencil on a grid of dims (entries beyond the grid dropped)."""
    nbr, inside = multigrid._neighbour_index(dims)
    n = st.shape[0]
    a = np.zeros((n, n))
    for i in range(n):
        for k in range(st.shape[1]):
            if inside[i, k]:
                a[i, nbr[i, k]] += float(st[i, k])
    return a


def test_grid_dims_halve_to_the_coarsest():
    assert multigrid.grid_dims((29, 21), 64) == ((29, 21), (15, 11), (8, 6))
    assert multigrid.grid_dims((5, 4, 3), 64) == ((5, 4, 3),)
    assert multigrid.grid_dims((9, 9, 9), 8) == ((9, 9, 9), (5, 5, 5), (3, 3, 3), (2, 2, 2))


def test_levels_are_galerkin_products_of_the_dense_matrix():
    """Level 1 equals P^T A P (P: unknown particle -> its cell), every further level the Galerkin
    product of the one before under 2**D aggregation, and the coarsest factor L L^T that matrix
    (identity on empty cells), to 1e-10 relative."""
    st, matvec, unknown, h, dims = _hierarchy()
    assert len(dims) >= 3
    n = unknown.shape[0]
    a = np.asarray(ppe.dense_matrix(matvec, n))
    u = np.asarray(unknown)
    p = np.zeros((n, math.prod(dims[0])))
    p[np.arange(n)[u], np.asarray(h.cell)[u]] = 1.0
    coarse = p.T @ a @ p
    scale = np.abs(coarse).max()
    for lv in range(len(dims) - 1):
        np.testing.assert_allclose(_dense_stencil(np.asarray(h.stencils[lv]), dims[lv]), coarse, atol=1e-10 * scale)
        cmap, _ = multigrid._coarsen_maps(dims[lv], dims[lv + 1])
        q = np.zeros((len(cmap), math.prod(dims[lv + 1])))
        q[np.arange(len(cmap)), cmap] = 1.0
        coarse = q.T @ coarse @ q
    empty = np.diag(coarse) <= 0
    coarse[np.diag(empty)] = 1.0
    chol = np.asarray(h.chol)
    np.testing.assert_allclose(chol @ chol.T, coarse, atol=1e-10 * scale)


def test_preconditioner_is_symmetric_positive_definite():
    """M^-1 (assembled from apply on unit vectors) is symmetric and positive definite, as CG needs."""
    st, matvec, unknown, h, dims = _hierarchy()
    n = unknown.shape[0]
    m = np.asarray(jax.vmap(lambda e: multigrid.apply(h, e, dims), out_axes=1)(jnp.eye(n)))
    assert np.allclose(m, m.T, rtol=1e-10, atol=1e-12 * np.abs(m).max())
    assert np.linalg.eigvalsh(m).min() > 0


def test_multigrid_pcg_matches_dense_solve_in_fewer_iterations():
    """Multigrid-PCG to 1e-12 equals the dense solve to 1e-8, in fewer iterations than Jacobi-PCG."""
    st, matvec, unknown, h, dims = _hierarchy()
    n = unknown.shape[0]
    rng = np.random.default_rng(0)
    b = jnp.where(unknown, jnp.asarray(1.0 + 0.1 * rng.normal(size=n)) * 1e6, 0.0)
    x_dense = np.linalg.solve(np.asarray(ppe.dense_matrix(matvec, n)), np.asarray(b))
    x, info = ppe.solve(matvec, b, jnp.zeros(n), lambda r: multigrid.apply(h, r, dims), 1e-12, 5000)
    np.testing.assert_allclose(np.asarray(x), x_dense, rtol=1e-8, atol=1e-8 * np.abs(x_dense).max())
    diag = jax.vmap(lambda e: jnp.vdot(e, matvec(e)))(jnp.eye(n))
    _, info_j = ppe.solve(matvec, b, jnp.zeros(n), diag, 1e-12, 5000)
    assert 0 < int(info.iterations) < int(info_j.iterations), (int(info.iterations), int(info_j.iterations))


def test_gradient_through_multigrid_solve_matches_finite_differences():
    """d/dtheta of sum(c * P(theta)) with the multigrid preconditioner (rebuilt at each theta, held
    out of differentiation) equals central differences: the preconditioner changes how CG gets
    there, not the derivative of where it gets. Under vmap each member gets its own hierarchy."""

    def precond_of(st, pos, pr, unknown, diag, off):
        h = multigrid.build(st.spec, pos, pr, unknown, diag, off, coarsest=COARSEST)
        dims = multigrid.grid_dims(st.spec.n_cells, COARSEST)
        return lambda r: multigrid.apply(h, r, dims)

    g, loss, fd = gradient_and_fd(precond_of)
    assert abs(g - fd) <= 1e-5 * max(abs(fd), 1e-12), (g, fd)
    both = np.asarray(jax.vmap(loss)(jnp.asarray([0.3, 0.31])))
    np.testing.assert_allclose(both, [float(loss(0.3)), float(loss(0.31))], rtol=1e-9)


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])  # 3-D: slow (the 10-minute budget)
def test_run_with_multigrid_matches_jacobi(tmp_path, dim):
    """A short still-water run (the small tank, 2-D and a 3-D slab) with solver.cg_preconditioner =
    "multigrid" gives the Jacobi run's probe pressures to 1e-6 relative (both solve to 1e-10), in
    fewer CG iterations per step."""
    extra = "" if dim == 2 else "width = 0.16\n"
    text = SMALL.replace("[tank]\n", "[tank]\n" + extra).replace("dim = 2", f"dim = {dim}") + \
        "cg_tol = 1e-10\n[[probes]]\nname = \"P\"\nposition = " + ("[0.0, 0.04]" if dim == 2 else "[0.0, 0.08, 0.04]") + \
        "\n[run]\nend_time = 0.02\nsettle_time = 0.0\nprogress = false\n"
    res = {}
    for pc in ("jacobi", "multigrid"):
        cfg = config.loads(text, {"solver.cg_preconditioner": pc, "solver.precision": "float64"})
        s = simulate.run(cfg, str(tmp_path / pc))
        assert s["status"] == "ok", s["message"]
        from mpsjax import io
        res[pc] = (np.asarray(io.read_series(str(tmp_path / pc / "series.csv"))["P"]), s["cg_iterations"]["mean"])
    np.testing.assert_allclose(res["multigrid"][0], res["jacobi"][0], rtol=1e-6)
    assert res["multigrid"][1] < res["jacobi"][1], res


def test_coarsest_factor_never_nan():
    """A coarsest matrix Cholesky cannot factor (here: the operator's sign flipped) falls back to
    its diagonal, so the preconditioner stays finite (a NaN one would stop CG as if converged)."""
    st, pr, unknown, fw = _system()
    off, diag = ppe.operator_weights(pr, unknown, fw, st.ref.lap_coef, 0.0)
    _, _, consts, _ = problem.split(config.loads(SMALL))
    h = multigrid.build(st.spec, consts.rest, pr, unknown, -diag, -off, coarsest=COARSEST)
    assert np.isfinite(np.asarray(h.chol)).all()
    z = multigrid.apply(h, jnp.where(unknown, 1.0, 0.0), multigrid.grid_dims(st.spec.n_cells, COARSEST))
    assert np.isfinite(np.asarray(z)).all()
