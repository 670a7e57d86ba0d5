"""Kernel and reference constants (docs/method.md, "Kernel and reference constants")."""
import numpy as np
import pytest

from mpsjax import kernels


def test_weight_values():
    """W(0) = 17/3, W(re) = 0, decreasing in between (Zhang & Wan kernel)."""
    re = 2.1
    r = np.linspace(0, re, 50)
    w = np.asarray(kernels.weight(r, re))
    assert np.isclose(w[0], 17 / 3) and w[-1] == 0 and np.all(np.diff(w) < 0)


def test_reference_constants_2d():
    """n0 at 2.1 l0 in 2-D sums 4 W(l0) + 4 W(sqrt2 l0) + 4 W(2 l0); lambda and |F|0 are positive."""
    l0 = 0.01
    ref = kernels.reference(2, l0, 2.1, 4.0)
    w = lambda r: 2.1 / (0.85 * r + 0.15 * 2.1) - 1
    assert np.isclose(ref.n0_nd, 4 * w(1) + 4 * w(np.sqrt(2)) + 4 * w(2))
    assert 1.0 * l0**2 < ref.lam < 16 * l0**2
    assert ref.f0 > 0 and np.isclose(ref.lap_coef, 4 / (ref.n0_lap * ref.lam))


def test_layers_needed():
    """re_lap = 4.0 l0 reaches 3 solid layers from the first fluid row; re_nd = 2.1 l0 reaches 2."""
    assert kernels.layers_needed(4.0) == 3 and kernels.layers_needed(2.1) == 2 and kernels.layers_needed(3.1) == 3


@pytest.mark.parametrize("dim", [2, 3])
def test_hl_weight_is_the_kernels_derivatives(dim):
    """Khayyer & Gotoh (2010; 3-D 2012): the higher-order Laplacian's weight is W'' + (D - 3) W'/r;
    checked against jax's derivatives of kernels.weight, and, for their kernel W = re/r - 1, the
    paper's (5 - D) re / r^3."""
    import jax
    import jax.numpy as jnp
    re = 0.04
    r = jnp.linspace(0.004, 0.039, 9)
    w1 = jax.vmap(jax.grad(lambda x: kernels.weight(x, re)))(r)
    w2 = jax.vmap(jax.grad(jax.grad(lambda x: kernels.weight(x, re))))(r)
    np.testing.assert_allclose(kernels.hl_weight(r, re, dim), w2 + (dim - 3) * w1 / r, rtol=1e-10)
    np.testing.assert_allclose(kernels.hl_weight_np(np.asarray(r), re, dim), kernels.hl_weight(r, re, dim), rtol=1e-12)
    # the paper's kernel: d2 = 2 re / r^3, d1 = -re / r^2
    np.testing.assert_allclose(2 * re / r**3 + (dim - 3) * (-re / r**2) / r, (5 - dim) * re / r**3, rtol=1e-12)
    assert float(kernels.hl_weight(jnp.asarray(0.041), re, dim)) == 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_hl_reference_exact_for_quadratics_on_the_lattice(dim):
    """hl_coef makes c sum_j (phi_j - phi_i) W_hl exact for x^2 (2) and |x|^2 (2D) on the lattice,
    as lap_coef makes the standard Laplacian; a linear field gives 0 by symmetry."""
    l0 = 0.01
    ref = kernels.reference(dim, l0, 2.1, 4.0)
    off = kernels._offsets(dim, 5) * l0
    r = np.linalg.norm(off, axis=1)
    w = kernels.hl_weight_np(r, 4.0 * l0, dim)
    assert ref.n0_hl == pytest.approx(w.sum())
    assert ref.hl_coef * np.sum(w * off[:, 0] ** 2) == pytest.approx(2.0)
    assert ref.hl_coef * np.sum(w * r**2) == pytest.approx(2.0 * dim)
    assert abs(ref.hl_coef * np.sum(w * (3.0 * off[:, 0] - off[:, -1]))) < 1e-9
