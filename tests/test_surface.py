"""mpsjax.surface: the free-surface flags and the Dirichlet value the free surface is given
(docs/method.md, "Free surface"), on hand-made surface vectors."""
import jax.numpy as jnp
import numpy as np

from mpsjax import config, problem, surface

L0, RHO = 0.01, 1000.0


def test_surface_value_hydrostatic_half_spacing():
    """solver.surface_pressure = 'hydrostatic': a free-surface fluid particle under a level surface
    (outward normal up) gets rho g l0/2, the hydrostatic pressure of the half spacing between its
    centre and the surface of the volume it stands for (Pa); a tilted surface n_z of that, a
    downward-facing one and a splash (n* < 0.5 n0) 0; 'zero' gives None (P = 0 on the centres)."""
    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n[solver]\nsurface_pressure = 'hydrostatic'\n",
                       {"l0": L0})
    st = problem.build(cfg).static
    n0 = st.ref.n0_nd
    fvec = jnp.array([[0.0, 1.0], [0.6, 0.8], [0.0, -1.0], [0.0, 1.0], [0.0, 1.0]])
    n_star = jnp.array([0.9, 0.9, 0.9, 0.4, 0.9]) * n0
    surf = jnp.array([True, True, True, True, False])
    assert st.surface.pressure == "hydrostatic"
    v = surface.value(fvec, n_star, surf, RHO, 9.81, st.surface, st.ref, st.l0)
    np.testing.assert_allclose(v, [RHO * 9.81 * L0 / 2, 0.8 * RHO * 9.81 * L0 / 2, 0.0, 0.0, 0.0], rtol=1e-12)
    assert surface.value(fvec, n_star, surf, RHO, 9.81, st.surface._replace(pressure="zero"), st.ref, st.l0) is None


def test_flags_rules():
    """The fluid rules: 'F' the surface-vector test alone, 'F_and_nd' both tests, 'F_or_nd' either;
    walls 'F_or_nd'; n* < 0.5 n0 always surface (isolated); a particle of neither class never."""
    st = problem.build(config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n", {"l0": L0})).static
    ref, o = st.ref, st.surface
    big, small = 2.0 * o.threshold * ref.f0, 0.0
    # (|F| test, n* test): (T, F), (F, T), (T, T), (F, F), isolated
    fvec = jnp.array([[0.0, big], [0.0, small], [0.0, big], [0.0, small], [0.0, small]])
    low = 0.5 * (0.5 + o.nd_beta)  # below nd_beta, above the isolated 0.5
    n_star = jnp.array([1.0, low, low, 1.0, 0.4]) * ref.n0_nd
    fluid, wall = jnp.ones(5, bool), jnp.zeros(5, bool)
    want = {"F": [1, 0, 1, 0, 1], "F_and_nd": [0, 0, 1, 0, 1], "F_or_nd": [1, 1, 1, 0, 1]}
    for rule, w in want.items():
        got = surface.flags(fvec, n_star, fluid, wall, o._replace(fluid=rule), ref)
        np.testing.assert_array_equal(np.asarray(got), np.array(w, bool), err_msg=rule)
    got = surface.flags(fvec, n_star, ~fluid, ~wall, o._replace(wall="F_or_nd"), ref)
    np.testing.assert_array_equal(np.asarray(got), np.array([1, 1, 1, 0, 1], bool))
    got = surface.flags(fvec, n_star, ~fluid, wall, o, ref)  # neither fluid nor wall: only the isolated
    np.testing.assert_array_equal(np.asarray(got), np.array([0, 0, 0, 0, 1], bool))
