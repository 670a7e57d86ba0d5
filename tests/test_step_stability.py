"""experiments/step_stability.py: the step Jacobian it takes its spectrum of is the step's
derivative (checked against central differences of mpsjax's own step), and the spectral summary
reads a known matrix right."""
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))
import step_stability  # noqa: E402

from mpsjax import config  # noqa: E402


def test_spectrum_row_reads_a_known_matrix():
    # 2 fluid particles in 2-D: z = (x0, z0, x1, z1, u0, w0, u1, w1); one growing mode (1.01) on x0
    jac = np.diag([1.01, 0.5, 0.9, 0.99, 0.2, 0.3, 0.4, 0.1])
    pos = np.array([[0.0, 0.0], [1.0, 1.0]])
    row = step_stability.spectrum_row(jac, pos, l0=0.1, dt=1e-3)
    assert row["spectral_radius"] == pytest.approx(1.01)
    assert row["above_1"] == 1
    assert row["efold_s"] == pytest.approx(1e-3 / np.log(1.01), abs=1e-3)  # rounded to ms
    assert row["mode_rms_depth_m"] == pytest.approx(1.0)  # the mode sits on particle 0, 1 m below the top
    assert row["mode_wall_share"] == pytest.approx(1.0)


def test_attribution_splits_a_known_growth():
    """attribution: lambda - 1 of the largest eigenvalue split by path, w^H (J - J_s) v / w^H v.
    A 2 x 2 step whose growth 0.01 is 0.004 from one path and 0.006 from another (J = I + A + B,
    A, B upper triangular so the largest eigenvalue is 1.01 on the first axis): each path's share
    is read back, and 'rest' is what the pressure force's path leaves."""
    a = np.array([[0.004, 0.3], [0.0, -0.5]])
    b = np.array([[0.006, 0.1], [0.0, 0.0]])
    jac = np.eye(2) + a + b
    out = step_stability.attribution(jac, {"gradient": jac - a, "shifting": jac - b})
    assert out["via_gradient"] == pytest.approx(0.004, abs=1e-6)
    assert out["via_shifting"] == pytest.approx(0.006, abs=1e-6)
    assert out["rest"] == pytest.approx(0.006, abs=1e-6)


def test_step_jacobian_matches_central_differences():
    """A column of the jvp Jacobian against (step(z + h e) - step(z - h e)) / 2h, float64, coarse
    still water: through the pressure solve's adjoint, not CG unrolled, so they agree closely."""
    import jax
    import jax.numpy as jnp

    cfg = config.load(os.path.join(ROOT, "configs", "hydrostatic.toml"), {"l0": 0.08, "solver.precision": "float64", "solver.cg_tol": 1e-12,
                                                   "run.settle_time": 0.05, "run.snapshot_times": []})
    f, z0 = step_stability.still_state(cfg, before=0.05)
    jac = step_stability.jacobian(f, z0, batch=16)
    nf = z0.size // 4
    assert jac.shape == (4 * nf, 4 * nf)
    f = jax.jit(f)
    for k, h in ((nf + 1, 1e-7), (3 * nf, 1e-6)):  # a vertical position; a velocity
        e = jnp.zeros_like(z0).at[k].set(h)
        fd = np.asarray(f(z0 + e) - f(z0 - e)) / (2 * h)
        assert np.max(np.abs(fd - jac[:, k])) < 1e-4 * max(1.0, np.max(np.abs(fd)))
